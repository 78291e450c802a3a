"""Typed parameters: params.yaml -> validated dataclasses.

Validation happens before any work starts: an unknown or missing key names itself and the valid keys, a
negative weight, an unknown dataset source or an experiment that points at a dataset that does not exist
each raise one `ConfigError` naming the key. Experiments inherit the top-level `weights` and override only
what `experiments.<exp>.weights` sets (paper §III-D uses one set per experiment).
"""
from __future__ import annotations

import atexit
import dataclasses
import json
import os
import sys
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Mapping

import yaml

DATASETS = ("cs", "k", "sn", "sun")
SOURCES = ("synthetic", "kitti_raw", "cityscapes", "scannet", "sunrgbd")
DEVICES = ("auto", "cpu", "cuda")


class ConfigError(ValueError):
    """A params file that cannot be used; the message names the file and the key."""


# Which params a stage really reads, so a test can hold it to what dvc.yaml declares (DVC reruns a stage only
# when a declared param changes). Off unless BSS_RECORD_PARAMS names a folder.
_READ_KEYS: set[str] | None = None


def _record(key: str) -> None:
    if _READ_KEYS is not None:
        _READ_KEYS.add(key)


def _start_recording(folder: str) -> None:
    global _READ_KEYS
    if _READ_KEYS is not None:
        return
    _READ_KEYS = set()

    def dump():
        Path(folder).mkdir(parents=True, exist_ok=True)
        out = Path(folder) / f"{os.getpid()}.json"
        out.write_text(json.dumps({"argv": sys.argv, "keys": sorted(_READ_KEYS)}))

    atexit.register(dump)


class _Node:
    """Base of the params dataclasses: reading a leaf field records its dotted key."""

    _key = None  # dotted prefix once parsed from a params file; None for objects made at run time

    def __getattribute__(self, name):
        value = object.__getattribute__(self, name)
        if _READ_KEYS is not None and name in type(self).__dataclass_fields__ and name != "path":
            key = object.__getattribute__(self, "_key")
            if key is not None and not isinstance(value, (_Node, _KeyedDict)):
                _record(f"{key}{name}")
        return value


class _KeyedDict(dict):
    """A read-only-by-convention dict of params that records the keys read from it."""

    def __init__(self, key: str, items: Mapping):
        super().__init__(items)
        self._key = key

    def __getitem__(self, name):
        value = super().__getitem__(name)
        if not isinstance(value, (_Node, _KeyedDict)):
            _record(f"{self._key}{name}")
        return value

    def get(self, name, default=None):
        return self[name] if name in self else default

    def items(self):
        return [(name, self[name]) for name in self]

    def values(self):
        return [self[name] for name in self]


def _keyed(node, key: str):
    """Give a parsed params node its dotted key prefix (children first, so the whole tree is keyed)."""
    if isinstance(node, _Node):
        for f in fields(node):
            child = object.__getattribute__(node, f.name)
            if isinstance(child, dict):
                child = _KeyedDict(f"{key}{f.name}.", {k: _keyed(v, f"{key}{f.name}.{k}.") for k, v in child.items()})
                object.__setattr__(node, f.name, child)
            else:
                _keyed(child, f"{key}{f.name}.")
        object.__setattr__(node, "_key", key)
    return node


@dataclass(frozen=True)
class LossWeights(_Node):
    """Weights of the seven losses, in the paper's order (eqs. 2-8)."""

    photometric: float
    ssim: float
    semantic_consistency: float
    smoothness: float
    outlier: float
    depth_prior: float
    semantic_prior: float

    def as_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class DatasetConfig(_Node):
    source: str  # synthetic or a real adapter (bss.data.sources)
    root: str | None  # the real dataset's folder; unused by synthetic
    height: int
    width: int
    seed: int
    splits: dict[str, int]  # split name -> number of items
    options: dict[str, Any]  # source-specific settings, validated by the source itself


@dataclass(frozen=True)
class NetConfig(_Node):
    width: float  # channel multiplier; 1.0 = the published architecture
    dropout: float | None = None  # AdapNet++ only
    init: str | None = None  # local torchvision-format ResNet-50 state dict, or None
    output_scale: float | None = None  # pose net only: factor on its raw outputs (SfMLearner: 0.01)


@dataclass(frozen=True)
class ModelsConfig(_Node):
    dispnet: NetConfig
    posenet: NetConfig
    adapnet: NetConfig


@dataclass(frozen=True)
class ScheduleConfig(_Node):
    steps: int
    batch_size: int
    lr: float
    scale_max: float  # augmentation zoom in [1, scale_max]
    checkpoint_every: int
    log_every: int
    workers: int  # DataLoader worker processes


@dataclass(frozen=True)
class ExperimentConfig(_Node):
    supervised: str  # dataset of the supervised stage (and of the teacher)
    selfsup: str  # dataset of the unlabeled snippets
    test: str  # dataset whose test split is evaluated
    weights: dict[str, float]  # only the weights this experiment changes


@dataclass(frozen=True)
class DepthCaps(_Node):
    min: float
    max: float


@dataclass(frozen=True)
class EvalConfig(_Node):
    outdoor_depth: DepthCaps
    indoor_depth: DepthCaps
    ate_snippet: int
    figure_samples: int


@dataclass(frozen=True)
class Params(_Node):
    seed: int
    device: str
    datasets: dict[str, DatasetConfig]
    models: ModelsConfig
    supervise: ScheduleConfig
    bootstrap: ScheduleConfig
    weights: LossWeights
    experiments: dict[str, ExperimentConfig]
    evaluate: EvalConfig
    path: str = "params.yaml"

    def resolved_weights(self, exp: str, only: tuple[str, ...] | None = None) -> LossWeights:
        """The experiment's weights: its own overrides on top of the top-level defaults.

        `only` keeps just those losses (the others weigh 0) and reads just their params, e.g. the
        self-supervised-only ablation's photometric, ssim, smoothness and outlier.
        """
        overrides = self.experiment(exp).weights
        names = [f.name for f in fields(LossWeights)]
        return LossWeights(**{
            name: (overrides[name] if name in overrides else getattr(self.weights, name))
            if only is None or name in only else 0.0
            for name in names
        })

    def experiment(self, exp: str) -> ExperimentConfig:
        if exp not in self.experiments:
            raise ConfigError(f"{self.path}: unknown experiment {exp!r}; expected one of {sorted(self.experiments)}")
        return self.experiments[exp]


def load_params(path: str | Path = "params.yaml") -> Params:
    """Read and validate params.yaml; raise ConfigError naming the file and key on any problem."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"params file {path} does not exist")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise ConfigError(f"{path}: not valid YAML ({error})") from None
    return parse_params(raw, str(path))


def parse_params(raw: Any, origin: str = "params.yaml") -> Params:
    """Validate a params mapping (as read from YAML) into `Params`."""
    if os.environ.get("BSS_RECORD_PARAMS"):
        _start_recording(os.environ["BSS_RECORD_PARAMS"])
    return _keyed(_Parser(origin).params(raw), "")


class _Parser:
    def __init__(self, origin: str):
        self.origin = origin

    def fail(self, key: str, message: str):
        raise ConfigError(f"{self.origin}: {key}: {message}")

    def mapping(self, value: Any, key: str, required: tuple[str, ...], optional: tuple[str, ...] = ()) -> dict:
        if not isinstance(value, Mapping):
            self.fail(key, f"expected a mapping with keys {list(required + optional)}, got {value!r}")
        unknown = [k for k in value if k not in required + optional]
        if unknown:
            self.fail(f"{key}.{unknown[0]}", f"unknown key; valid keys are {list(required + optional)}")
        missing = [k for k in required if k not in value]
        if missing:
            self.fail(f"{key}.{missing[0]}", f"missing key; {key} needs {list(required)}")
        return dict(value)

    def number(self, value: Any, key: str, *, integer: bool = False, positive: bool = False,
               minimum: float | None = None) -> float | int:
        kinds = (int,) if integer else (int, float)
        if isinstance(value, bool) or not isinstance(value, kinds):
            self.fail(key, f"expected {'an integer' if integer else 'a number'}, got {value!r}")
        if positive and value <= 0:
            self.fail(key, f"must be positive, got {value!r}")
        if minimum is not None and value < minimum:
            self.fail(key, f"must be >= {minimum}, got {value!r}")
        return value if integer else float(value)

    def choice(self, value: Any, key: str, choices: tuple[str, ...]) -> str:
        if value not in choices:
            self.fail(key, f"expected one of {list(choices)}, got {value!r}")
        return value

    def params(self, raw: Any) -> Params:
        top = self.mapping(raw, "params", ("seed", "device", "datasets", "models", "supervise", "bootstrap",
                                           "weights", "experiments", "evaluate"))
        datasets_raw = top["datasets"]
        if not isinstance(datasets_raw, Mapping) or not datasets_raw:
            self.fail("datasets", f"expected a mapping of datasets among {list(DATASETS)}")
        datasets = {}
        for name, value in datasets_raw.items():
            if name not in DATASETS:
                self.fail(f"datasets.{name}", f"unknown dataset; valid datasets are {list(DATASETS)}")
            datasets[name] = self.dataset(value, f"datasets.{name}")
        weights = self.weights(top["weights"], "weights", partial=False)
        experiments_raw = top["experiments"]
        if not isinstance(experiments_raw, Mapping) or not experiments_raw:
            self.fail("experiments", "expected a mapping of experiments")
        experiments = {name: self.experiment(value, f"experiments.{name}", datasets)
                       for name, value in experiments_raw.items()}
        return Params(
            seed=self.number(top["seed"], "seed", integer=True, minimum=0),
            device=self.choice(top["device"], "device", DEVICES),
            datasets=datasets,
            models=self.models(top["models"]),
            supervise=self.schedule(top["supervise"], "supervise"),
            bootstrap=self.schedule(top["bootstrap"], "bootstrap"),
            weights=LossWeights(**weights),
            experiments=experiments,
            evaluate=self.evaluate(top["evaluate"]),
            path=self.origin,
        )

    def dataset(self, value: Any, key: str) -> DatasetConfig:
        d = self.mapping(value, key, ("source", "root", "height", "width", "seed", "splits", "options"))
        source = self.choice(d["source"], f"{key}.source", SOURCES)
        if d["root"] is not None and not isinstance(d["root"], str):
            self.fail(f"{key}.root", f"expected a path or null, got {d['root']!r}")
        if source != "synthetic" and d["root"] is None:
            self.fail(f"{key}.root", f"source {source!r} reads a real dataset: set root to its folder")
        height = self.number(d["height"], f"{key}.height", integer=True, positive=True)
        width = self.number(d["width"], f"{key}.width", integer=True, positive=True)
        for side, size in (("height", height), ("width", width)):
            if size % 32:
                self.fail(f"{key}.{side}", f"must be a multiple of 32 (the networks downsample 32x), got {size}")
        if not isinstance(d["splits"], Mapping) or not d["splits"]:
            self.fail(f"{key}.splits", "expected a mapping of split name -> number of items")
        splits = {str(name): self.number(count, f"{key}.splits.{name}", integer=True, positive=True)
                  for name, count in d["splits"].items()}
        options = d["options"] if d["options"] is not None else {}
        if not isinstance(options, Mapping):
            self.fail(f"{key}.options", f"expected a mapping, got {options!r}")
        return DatasetConfig(source=source, root=d["root"], height=height, width=width,
                             seed=self.number(d["seed"], f"{key}.seed", integer=True, minimum=0),
                             splits=splits, options=dict(options))

    def net(self, value: Any, key: str, optional: tuple[str, ...]) -> NetConfig:
        d = self.mapping(value, key, ("width",), optional)
        cfg = {"width": self.number(d["width"], f"{key}.width", positive=True)}
        if "dropout" in optional:
            dropout = self.number(d.get("dropout", 0.0), f"{key}.dropout", minimum=0.0)
            if dropout >= 1:
                self.fail(f"{key}.dropout", f"must be in [0, 1), got {dropout}")
            cfg["dropout"] = dropout
        if "output_scale" in optional:
            cfg["output_scale"] = self.number(d.get("output_scale", 0.01), f"{key}.output_scale", positive=True)
        init = d.get("init")
        if init is not None:
            if not isinstance(init, str):
                self.fail(f"{key}.init", f"expected a path or null, got {init!r}")
            cfg["init"] = init
        return NetConfig(**cfg)

    def models(self, value: Any) -> ModelsConfig:
        d = self.mapping(value, "models", ("dispnet", "posenet", "adapnet"))
        return ModelsConfig(dispnet=self.net(d["dispnet"], "models.dispnet", ("init",)),
                            posenet=self.net(d["posenet"], "models.posenet", ("output_scale",)),
                            adapnet=self.net(d["adapnet"], "models.adapnet", ("dropout", "init")))

    def schedule(self, value: Any, key: str) -> ScheduleConfig:
        names = tuple(f.name for f in fields(ScheduleConfig))
        d = self.mapping(value, key, names)
        scale_max = self.number(d["scale_max"], f"{key}.scale_max", minimum=1.0)
        return ScheduleConfig(
            steps=self.number(d["steps"], f"{key}.steps", integer=True, positive=True),
            batch_size=self.number(d["batch_size"], f"{key}.batch_size", integer=True, positive=True),
            lr=self.number(d["lr"], f"{key}.lr", positive=True),
            scale_max=scale_max,
            checkpoint_every=self.number(d["checkpoint_every"], f"{key}.checkpoint_every", integer=True,
                                         positive=True),
            log_every=self.number(d["log_every"], f"{key}.log_every", integer=True, positive=True),
            workers=self.number(d["workers"], f"{key}.workers", integer=True, minimum=0),
        )

    def weights(self, value: Any, key: str, partial: bool) -> dict[str, float]:
        names = tuple(f.name for f in fields(LossWeights))
        d = self.mapping(value if value is not None else {}, key, () if partial else names,
                         names if partial else ())
        return {name: self.number(w, f"{key}.{name}", minimum=0.0) for name, w in d.items()}

    def experiment(self, value: Any, key: str, datasets: dict[str, DatasetConfig]) -> ExperimentConfig:
        d = self.mapping(value, key, ("supervised", "selfsup", "test", "weights"))
        for role in ("supervised", "selfsup", "test"):
            if d[role] not in datasets:
                self.fail(f"{key}.{role}", f"names dataset {d[role]!r}, which is not under datasets "
                                           f"(defined: {sorted(datasets)})")
        return ExperimentConfig(supervised=d["supervised"], selfsup=d["selfsup"], test=d["test"],
                                weights=self.weights(d["weights"], f"{key}.weights", partial=True))

    def evaluate(self, value: Any) -> EvalConfig:
        d = self.mapping(value, "evaluate", ("outdoor_depth", "indoor_depth", "ate_snippet", "figure_samples"))
        caps = {}
        for name in ("outdoor_depth", "indoor_depth"):
            c = self.mapping(d[name], f"evaluate.{name}", ("min", "max"))
            lo = self.number(c["min"], f"evaluate.{name}.min", positive=True)
            hi = self.number(c["max"], f"evaluate.{name}.max", positive=True)
            if hi <= lo:
                self.fail(f"evaluate.{name}", f"max must exceed min, got {lo}..{hi}")
            caps[name] = DepthCaps(lo, hi)
        ate = self.number(d["ate_snippet"], "evaluate.ate_snippet", integer=True, minimum=3)
        if ate % 2 == 0:
            self.fail("evaluate.ate_snippet", f"must be odd (chained 3-frame windows), got {ate}")
        return EvalConfig(outdoor_depth=caps["outdoor_depth"], indoor_depth=caps["indoor_depth"],
                          ate_snippet=ate,
                          figure_samples=self.number(d["figure_samples"], "evaluate.figure_samples",
                                                     integer=True, positive=True))
