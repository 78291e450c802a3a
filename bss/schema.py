"""How params are read: schema nodes that record the keys a stage reads, `param(...)` fields with their checks,
and the parser that builds a schema class from a mapping, naming the first problem's dotted key.

bss.config holds the schema itself (its dataclasses) and reads params.yaml with these.
"""
from __future__ import annotations

import atexit
import functools
import json
import math
import os
import sys
import typing
from dataclasses import MISSING, Field, field, fields
from pathlib import Path
from types import NoneType
from typing import Any, Callable, Iterator, Mapping

from bss.errors import ConfigError

# Which params a stage really reads, so a test can hold it to what dvc.yaml declares (DVC reruns a stage only
# when a declared param changes). Off unless BSS_RECORD_PARAMS names a folder.
_READ_KEYS: set[str] | None = None


def record(key: str) -> None:
    if _READ_KEYS is not None:
        _READ_KEYS.add(key)


def start_recording(folder: str) -> None:
    global _READ_KEYS
    if _READ_KEYS is not None:
        return
    _READ_KEYS = set()

    def dump():
        Path(folder).mkdir(parents=True, exist_ok=True)
        out = Path(folder) / f"{os.getpid()}.json"
        out.write_text(json.dumps({"argv": sys.argv, "keys": sorted(_READ_KEYS)}))

    atexit.register(dump)


class Node:
    """Base of the params dataclasses: reading a leaf field records its dotted key."""

    _key = None  # dotted prefix once parsed from a params file; None for objects made at run time

    def __getattribute__(self, name):
        value = object.__getattribute__(self, name)
        if _READ_KEYS is not None and name in type(self).__dataclass_fields__ and name != "path":
            key = object.__getattribute__(self, "_key")
            if key is not None and not isinstance(value, (Node, KeyedDict)):
                record(f"{key}{name}")
        return value

    def problems(self) -> Iterator[tuple[str, str]]:
        """(key relative to this node, "" for the node itself; message) for each rule that spans fields."""
        return iter(())


class KeyedDict(dict):
    """A read-only-by-convention dict of params that records the keys read from it."""

    def __init__(self, key: str, items: Mapping):
        super().__init__(items)
        self._key = key

    def __getitem__(self, name):
        value = super().__getitem__(name)
        if not isinstance(value, (Node, KeyedDict)):
            record(f"{self._key}{name}")
        return value

    def get(self, name, default=None):
        return self[name] if name in self else default

    def items(self):
        return [(name, self[name]) for name in self]

    def values(self):
        return [self[name] for name in self]


def keyed(node, key: str):
    """Give a parsed params node its dotted key prefix (children first, so the whole tree is keyed)."""
    if isinstance(node, Node):
        for f in fields(node):
            child = object.__getattribute__(node, f.name)
            if isinstance(child, dict):
                child = KeyedDict(f"{key}{f.name}.", {k: keyed(v, f"{key}{f.name}.{k}.") for k, v in child.items()})
                object.__setattr__(node, f.name, child)
            else:
                keyed(child, f"{key}{f.name}.")
        object.__setattr__(node, "_key", key)
    return node


# --- the schema's building blocks ------------------------------------------------------------------------------

Check = Callable[[Any], "str | None"]  # a value -> what is wrong with it, or None


def param(doc: str, *checks: Check, default: Any = MISSING, keys: tuple[str, tuple[str, ...]] | None = None,
          nonempty: bool = False, overrides: type | None = None) -> Any:
    """A params field. `doc`: one line, quoted when the key is missing. `checks` run in order on the value, on
    each value of a dict field. `default` makes the key optional. Dict fields only: `keys` = (what a key is,
    the valid keys); `nonempty` refuses an empty mapping (otherwise an empty `options:` reads as {});
    `overrides`: a schema class whose fields the mapping may set, each key checked as that class checks it
    (an experiment's `bootstrap:` holds some of BootstrapConfig's keys)."""
    return field(default=default, metadata={"doc": doc, "checks": checks, "keys": keys, "nonempty": nonempty,
                                            "overrides": overrides})


def param_fields(cls: type) -> list[Field]:
    """The params of a schema class: its `param(...)` fields (`Params.path` is where they came from, not one)."""
    return [f for f in fields(cls) if "doc" in f.metadata]


def positive(value) -> str | None:
    return None if value > 0 else f"must be positive, got {value!r}"


def at_least(minimum: float) -> Check:
    return lambda value: None if value >= minimum else f"must be >= {minimum}, got {value!r}"


def one_of(choices: tuple[str, ...]) -> Check:
    return lambda value: None if value in choices else f"expected one of {list(choices)}, got {value!r}"


LAUNCHERS = ("python", "python3", "torchrun")  # what a training stage's command may start with


def launcher(value) -> str | None:
    """A command that runs `-m stages.<stage> ...`: python, or torchrun with its options."""
    program = value.split()[0].rsplit("/", 1)[-1] if value.strip() else ""
    return None if program in LAUNCHERS else (f"expected a command starting with one of {list(LAUNCHERS)} (e.g. "
                                               f"'torchrun --standalone --nproc_per_node=gpu'), got {value!r}")


def paths(value) -> str | None:
    """A path, or (a video's recordings) a non-empty list of paths."""
    if isinstance(value, str) and value or isinstance(value, list) and value and all(
            isinstance(v, str) and v for v in value):
        return None
    return f"expected a path or a list of paths, got {value!r}"


def probability(value) -> str | None:
    return None if 0 <= value < 1 else f"must be in [0, 1), got {value!r}"


def fraction(value) -> str | None:
    return None if 0 < value <= 1 else f"must be in (0, 1], got {value!r}"


def multiple_of_32(value) -> str | None:
    return None if value % 32 == 0 else f"must be a multiple of 32 (the networks downsample 32x), got {value}"


def odd(value) -> str | None:
    return None if value % 2 else f"must be odd (chained 3-frame windows), got {value}"


def overridden(base: Node, overrides: Mapping[str, Any]) -> Any:
    """`base` with the keys `overrides` sets replaced, a new object of base's class.

    Reads (and so records, for the dvc.yaml test) the override mapping as a whole, since adding a key to it
    changes the result, and each inherited key of `base` by name, since only those reach the result.
    """
    if isinstance(overrides, KeyedDict):
        record(overrides._key.removesuffix("."))
    return type(base)(**{f.name: overrides[f.name] if f.name in overrides else getattr(base, f.name)
                         for f in param_fields(type(base))})


def as_mapping(node: Node) -> dict[str, Any]:
    """A parsed params node back as the plain mapping of params it holds (every key, defaulted ones included)."""
    def plain(value):
        if isinstance(value, Node):
            return {f.name: plain(getattr(value, f.name)) for f in param_fields(type(value))}
        if isinstance(value, dict):
            return {name: plain(item) for name, item in value.items()}
        return value

    return plain(node)


@functools.cache
def _types(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)  # the annotations are strings (`from __future__ import annotations`)


_EXPECTED = {int: "an integer", float: "a number", str: "a string", bool: "true or false"}


class Parser:
    """Builds a schema class from a mapping, field by field, naming the first problem's dotted key."""

    def __init__(self, origin: str):
        self.origin = origin

    def fail(self, key: str, message: str):
        raise ConfigError(f"{self.origin}: {key}: {message}" if key else f"{self.origin}: {message}")

    def node(self, cls: type, raw: Any, key: str) -> Node:
        params = param_fields(cls)
        names = [f.name for f in params]
        required = [f.name for f in params if f.default is MISSING]
        if not isinstance(raw, Mapping):
            self.fail(key, f"expected a mapping with keys {names}, got {raw!r}")
        for name in raw:
            if name not in names:
                self.fail(_join(key, name), f"unknown key; valid keys are {names}")
        for f in params:
            if f.name in required and f.name not in raw:
                self.fail(_join(key, f.name), f"missing key ({f.metadata['doc']}); "
                                              f"{key or 'the top level'} needs {required}")
        node = cls(**{f.name: self.value(_types(cls)[f.name], raw[f.name], _join(key, f.name), f)
                      for f in params if f.name in raw})
        for child, message in node.problems():
            self.fail(_join(key, child), message)
        return node

    def value(self, kind: Any, raw: Any, key: str, f: Field) -> Any:
        if isinstance(kind, type) and issubclass(kind, Node):
            return self.node(kind, raw, key)
        if typing.get_origin(kind) is dict:
            return self.mapping(typing.get_args(kind)[1], raw, key, f)
        value = self.scalar(kind, raw, key)
        if value is not None:
            for check in f.metadata["checks"]:
                problem = check(value)
                if problem:
                    self.fail(key, problem)
        return value

    def mapping(self, kind: Any, raw: Any, key: str, f: Field) -> dict[str, Any]:
        if raw is None and not f.metadata["nonempty"]:
            raw = {}
        if not isinstance(raw, Mapping) or (f.metadata["nonempty"] and not raw):
            self.fail(key, f"expected a {'non-empty ' if f.metadata['nonempty'] else ''}mapping "
                           f"({f.metadata['doc']}), got {raw!r}")
        if f.metadata["keys"]:
            what, valid = f.metadata["keys"]
            for name in raw:
                if name not in valid:
                    self.fail(_join(key, name), f"unknown {what}; valid {what}s are {list(valid)}")
        if f.metadata["overrides"]:
            schema = {g.name: g for g in param_fields(f.metadata["overrides"])}
            for name in raw:
                if name not in schema:
                    self.fail(_join(key, name), f"unknown key; valid keys are {list(schema)}")
            return {str(name): self.value(_types(f.metadata["overrides"])[name], item, _join(key, name), schema[name])
                    for name, item in raw.items()}
        return {str(name): self.value(kind, item, _join(key, name), f) for name, item in raw.items()}

    def scalar(self, kind: Any, raw: Any, key: str) -> Any:
        if kind is Any:
            return raw
        optional = typing.get_origin(kind) is not None  # `str | None`: null, or the other type
        if optional:
            if raw is None:
                return None
            (kind,) = [arg for arg in typing.get_args(kind) if arg is not NoneType]
        accepted = (int, float) if kind is float else (kind,)
        if isinstance(raw, bool) != (kind is bool) or not isinstance(raw, accepted):  # a bool is an int to Python
            self.fail(key, f"expected {_EXPECTED[kind]}{' or null' if optional else ''}, got {raw!r}")
        if kind is float:
            if not math.isfinite(raw):
                self.fail(key, f"expected a finite number, got {raw!r}")
            return float(raw)
        return raw


def _join(key: str, name: Any) -> str:
    """The dotted key of `name` under `key` ("" is the top level, or the node itself as a name)."""
    return f"{key}.{name}" if key and name != "" else str(key or name)
