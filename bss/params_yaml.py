"""Reading a params file as DVC reads it: YAML 1.2 numbers (`lr: 1e-4` is a float, as ruamel.yaml reads it;
PyYAML's YAML 1.1 makes it a string) and no key written twice in one mapping (PyYAML keeps the last one).

bss.config validates what :func:`read_yaml` returns.
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml

from bss.errors import ConfigError

_INT, _FLOAT = "tag:yaml.org,2002:int", "tag:yaml.org,2002:float"


class _ParamsLoader(yaml.SafeLoader):
    """PyYAML's safe loader with DVC's numbers (YAML 1.2, as ruamel.yaml reads them) and no repeated keys."""

    def __init__(self, text: str, origin: str):
        super().__init__(text)
        self.origin = origin

    def compose_document(self):
        # PyYAML keeps the last of two equal keys without a word, so a value edited in the wrong copy is lost.
        node = super().compose_document()
        self._refuse_repeated_keys(node, "", set())
        return node

    def _refuse_repeated_keys(self, node: yaml.Node, key: str, seen: set[int]) -> None:
        if id(node) in seen:  # an alias repeats a node, possibly inside itself
            return
        seen.add(id(node))
        if isinstance(node, yaml.MappingNode):
            lines = {}
            for key_node, value_node in node.value:
                child = f"{key}.{key_node.value}" if key else str(key_node.value)
                line = key_node.start_mark.line + 1
                if isinstance(key_node, yaml.ScalarNode):
                    if (key_node.tag, key_node.value) in lines:
                        raise ConfigError(f"{self.origin}: {child}: written twice in one mapping, on lines "
                                          f"{lines[key_node.tag, key_node.value]} and {line}; keep one")
                    lines[key_node.tag, key_node.value] = line
                self._refuse_repeated_keys(value_node, child, seen)
        elif isinstance(node, yaml.SequenceNode):
            for i, item in enumerate(node.value):
                self._refuse_repeated_keys(item, f"{key}[{i}]", seen)


def _construct_int(loader: _ParamsLoader, node: yaml.ScalarNode) -> int:
    # YAML 1.2 has 0o/0x/0b prefixes and no octal by leading zero: `012` is 12 to DVC (YAML 1.1 made it 10).
    text = loader.construct_scalar(node).replace("_", "")
    return int(text, 0) if text.lstrip("+-")[:2] in ("0b", "0o", "0x") else int(text, 10)


# Every implicit type of PyYAML's safe loader but its YAML 1.1 numbers, which are replaced below.
_ParamsLoader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers if tag not in (_INT, _FLOAT)]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()}
# Integers as ruamel.yaml (DVC) reads them: decimal, 0o, 0x, 0b, `_` separators; no YAML 1.1 `1:30` (= 90).
# Added before the floats, whose pattern also matches a plain integer.
_ParamsLoader.add_implicit_resolver(
    _INT, re.compile(r"^[-+]?(?:0b[01][01_]*|0o[0-7][0-7_]*|0x[0-9a-fA-F][0-9a-fA-F_]*|[0-9][0-9_]*)$"),
    list("-+0123456789"))
# YAML 1.2 floats: the exponent needs neither a dot nor a sign (`1e-4`, `2e-05` as `dvc exp run -S` writes it,
# `1E3`; strings to YAML 1.1), `.5` and `1.` are floats; .inf and .nan are read so that the parser can name them.
_ParamsLoader.add_implicit_resolver(
    _FLOAT, re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)?
                            |[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$""", re.X),
    list("-+.0123456789"))
# PyYAML's own int constructor would read `012` as octal; its float constructor already reads every form above.
_ParamsLoader.add_constructor(_INT, _construct_int)


def read_yaml(path: str | Path) -> Any:
    """A params file's data, read as DVC reads it (YAML 1.2 numbers); ConfigError on bad YAML or a repeated key."""
    path = Path(path)
    loader = _ParamsLoader(path.read_text(), str(path))
    try:
        return loader.get_single_data()
    except yaml.YAMLError as error:
        raise ConfigError(f"{path}: not valid YAML ({error})") from None
    finally:
        loader.dispose()
