"""params.yaml, bss.config and bss.nets cannot disagree: every committed profile round-trips through the schema,
every schema field is documented in params.yaml, and the networks' defaults are their config classes'."""
import re
import typing
from dataclasses import MISSING
from pathlib import Path

import pytest
import yaml

from bss import nets
from bss.config import ModelsConfig, Params, load_params, param_fields, read_yaml
from bss.schema import as_mapping

ROOT = Path(__file__).resolve().parents[1]
PROFILES = ["params.yaml", *sorted(f"profiles/{p.name}" for p in (ROOT / "profiles").glob("*.yaml"))]


@pytest.mark.parametrize("profile", PROFILES)
def test_every_profile_round_trips_through_the_schema(profile):
    """parse -> back to a mapping gives the file's data: nothing in it is ignored, defaulted or reinterpreted."""
    assert as_mapping(load_params(ROOT / profile)) == read_yaml(ROOT / profile)


def _schema_class(kind):
    """The schema class a field holds (itself, or as a dict's values), or None for a leaf."""
    if typing.get_origin(kind) is dict:
        kind = typing.get_args(kind)[1]
    return kind if hasattr(kind, "__dataclass_fields__") else None


def _owner(cls, name):
    """The name of the class that declares field `name` (a BootstrapConfig field may be ScheduleConfig's)."""
    return next(c for c in cls.__mro__ if name in c.__dict__.get("__annotations__", {})).__name__


def _schema_fields(cls=Params) -> set[tuple[str, str]]:
    """(declaring class, field) for every field of the schema under `cls`."""
    found = set()
    for f in param_fields(cls):
        found.add((_owner(cls, f.name), f.name))
        child = _schema_class(typing.get_type_hints(cls)[f.name])
        if child is not None:
            found |= _schema_fields(child)
    return found


def _documented(text: str) -> set[tuple[str, str]]:
    """(declaring class, field) for each field that params.yaml documents at one or more of its keys.

    A key is documented by a comment on its own line or right above it when it starts its line, or by an
    ancestor key's comments naming it (`# init: ...` above `dispnet: {width: 0.25, init: null}`).
    """
    lines = text.splitlines()

    def trailing(i):
        code, _, comment = lines[i].partition(" #")
        return comment if not code.lstrip().startswith("#") else ""

    def above(i):
        block = []
        while i > 0 and lines[i - 1].lstrip().startswith("#"):
            i -= 1
            block.append(lines[i])
        return " ".join(block)

    found = set()

    def walk(cls, node, context):
        hints = typing.get_type_hints(cls)
        for key_node, value_node in node.value:
            name, line = key_node.value, key_node.start_mark.line
            starts_line = not lines[line][:key_node.start_mark.column].strip()
            own = trailing(line) or above(line)
            if (starts_line and own) or re.search(rf"\b{re.escape(name)}\b", context):
                found.add((_owner(cls, name), name))
            child = _schema_class(hints[name])
            here = f"{context} {own}"
            if child is not None and typing.get_origin(hints[name]) is dict:
                for entry_key, entry in value_node.value:
                    entry_line = entry_key.start_mark.line
                    walk(child, entry, f"{here} {trailing(entry_line)} {above(entry_line)}")
            elif child is not None:
                walk(child, value_node, here)

    walk(Params, yaml.compose(text, Loader=yaml.SafeLoader), "")
    return found


def test_every_schema_field_is_documented_in_params_yaml():
    undocumented = _schema_fields() - _documented((ROOT / "params.yaml").read_text())
    assert not undocumented, f"params.yaml has no comment for {sorted(undocumented)}"


def test_the_documentation_check_sees_a_missing_comment():
    text = (ROOT / "params.yaml").read_text()
    assert ("ScheduleConfig", "steps") in _documented(text)
    bare = re.sub(r"(?m)^(  steps: \d+) +#.*$", r"\1", text)
    assert ("ScheduleConfig", "steps") not in _documented(bare)


def test_each_network_takes_its_defaults_and_options_from_its_config_class():
    assert set(nets.CONFIGS) == {f.name for f in param_fields(ModelsConfig)} == set(nets.ARCHS)
    for arch, cfg in nets.CONFIGS.items():
        network_params = {f.name: f.default for f in param_fields(cfg) if f.name != "init"}
        assert MISSING not in network_params.values(), f"{arch}: the network needs a default for each of its params"
        assert set(network_params) <= set(nets.OPTIONS[arch]), arch
        assert {k: v for k, v in nets.DEFAULTS[arch].items() if k in network_params} == network_params, arch
    assert nets.DEFAULTS["adapnet"]["dropout"] == 0.5  # was 0.0 in the parser, 0.5 in AdapNetPP


def test_the_params_build_the_networks_they_describe():
    models = load_params(ROOT / "params.yaml").models
    data_keys = {"dispnet": {}, "posenet": {"num_source": 2}, "adapnet": {"num_classes": 3}}
    for arch in nets.ARCHS:
        cfg = as_mapping(getattr(models, arch))
        model = nets.build_model(arch, **cfg, **data_keys[arch])
        assert all(getattr(model, k) == v for k, v in cfg.items() if k != "init"), arch
