"""Typed parameters: params.yaml -> validated dataclasses, read by walking the dataclasses themselves.

The dataclasses below are the whole schema. A field's type says what its key holds, its `param(...)` its
one-line doc, its checks and (for the networks' options) its default, so adding a param is adding one field
(and its documented line in params.yaml and profiles/, which tests/test_params_schema.py holds to the fields).
Validation happens before any work starts: an unknown or missing key names itself and the valid keys, a bad
value names its key and what was expected, each in one `ConfigError` that starts with the file's name.
Experiments inherit the top-level `weights`, `bootstrap` and `selfsup` and override only the keys that
`experiments.<exp>.weights`, `.bootstrap` and `.selfsup` set (paper §III-D uses one set of weights per
experiment; the schedules differ per experiment where the measurements say so, docs/training.md).

Files are read with YAML 1.2 numbers, as DVC reads and writes them (`lr: 1e-4` is a float; bss.params_yaml);
non-finite numbers and a key written twice in one mapping are errors.
"""
from __future__ import annotations

import atexit
import dataclasses
import functools
import json
import math
import os
import re
import sys
import typing
from dataclasses import MISSING, Field, dataclass, field, fields
from pathlib import Path
from types import NoneType
from typing import Any, Callable, Iterator, Mapping

from bss.errors import ConfigError
from bss.params_yaml import read_yaml

NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*")  # a dataset's or experiment's name, as it appears in stage names
SOURCES = ("synthetic", "kitti_raw", "cityscapes", "scannet", "sunrgbd", "video")
# datasets.<ds>.source `none`: the user does not have this dataset; its stages, and those of every experiment
# that needs it, write "not run" placeholders (bss.not_run) and tabulate marks their rows "not run".
NOT_AVAILABLE = "none"
STORAGES = ("raw", "png", "jpeg")  # datasets.<ds>.storage: how prepared shards hold their fields (bss.data.snippets)
# supervise.segmentation.<ds> `train`: stage 1 trains AdapNet++; otherwise the value names a checkpoint to use.
TRAIN_SEGMENTATION = "train"
DEVICES = ("auto", "cpu", "cuda")
PRECISIONS = ("auto", "fp32", "bf16")  # of the training steps; evaluation is always fp32
BATCHNORM_MODES = ("frozen", "batch", "reestimate")  # the bootstrapped student's BatchNorm (bss.train.bootstrap)
ADAPNET_VARIANTS = ("torchvision", "public")  # models.adapnet.variant (bss.nets.ADAPNET_CLASSES)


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

    def problems(self) -> Iterator[tuple[str, str]]:
        """(key relative to this node, "" for the node itself; message) for each rule that spans fields."""
        return iter(())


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


# --- the schema ------------------------------------------------------------------------------------------------

@dataclass(frozen=True, kw_only=True)
class LossWeights(_Node):
    """Weights of the seven losses, in the paper's order (eqs. 2-8); 0 switches a loss off."""

    photometric: float = param("L_pho: outlier-weighted L1 between target and warped source", at_least(0.0))
    ssim: float = param("L_SSIM: outlier-weighted 1 - SSIM between target and warped source", at_least(0.0))
    semantic_consistency: float = param("L_sc: L1 between target and warped source segmentation",
                                        at_least(0.0))
    smoothness: float = param("L_sm: edge-aware smoothness of the mean-normalised inverse depth",
                                at_least(0.0))
    outlier: float = param("L_om: -log of the outlier mask, pulling it towards all-inliers", at_least(0.0))
    depth_prior: float = param("L_D: L1 from the frozen stage-1 inverse depth (the teacher)", at_least(0.0))
    semantic_prior: float = param("L_S: L1 from the frozen stage-1 segmentation (the teacher)", at_least(0.0))

    def as_dict(self) -> dict[str, float]:
        return {name: getattr(self, name) for name in LOSS_NAMES}


LOSS_NAMES = tuple(f.name for f in param_fields(LossWeights))
# The losses of the self-supervised-only ablation (Table III: SfMLearner's terms, no teacher, no segmentation).
SELFSUP_TERMS = ("photometric", "ssim", "smoothness", "outlier")


@dataclass(frozen=True, kw_only=True)
class DatasetConfig(_Node):
    source: str = param("synthetic, the real adapter that reads `root` (bss.data.sources), or none (not available: "
                        "its experiments are not run)", one_of(SOURCES + (NOT_AVAILABLE,)))
    root: Any = param("the real dataset's folder (video: a file, a frames folder or a list of them); null for synthetic",
                      paths)
    height: int = param("image height the networks see", positive, multiple_of_32)
    width: int = param("image width the networks see", positive, multiple_of_32)
    seed: int = param("seed of the synthetic world (real sources do not use it)", at_least(0))
    splits: dict[str, int] = param("split name -> number of items", positive, nonempty=True)
    options: dict[str, Any] = param("source-specific settings, checked by the source itself")
    # raw keeps the stand-ins' small frames decode-free; png and jpeg shrink the paper's (reports/scale.md).
    storage: str = param("prepared shards: raw (gzip arrays), png (images and labels PNG, depth float32 shuffled: "
                         "lossless) or jpeg (images JPEG q95, labels PNG, depth float16)", one_of(STORAGES),
                         default="raw")

    def problems(self):
        if self.source not in ("synthetic", NOT_AVAILABLE) and self.root is None:
            yield "root", f"source {self.source!r} reads a real dataset: set root to its folder"


# The networks' options. Their defaults are the networks' own (bss.nets takes them from here); every profile
# sets them all, so the defaults only matter to a network built in code without them.

@dataclass(frozen=True, kw_only=True)
class DispNetConfig(_Node):
    width: float = param("channel multiplier; 1.0 = SfMLearner's DispNet", positive, default=1.0)
    init: str | None = param("torchvision-format ResNet-50 to start the first conv from: a local state dict, "
                             "torchvision (its ImageNet weights, downloaded once), or null",
                             default=None)


@dataclass(frozen=True, kw_only=True)
class PoseNetConfig(_Node):
    width: float = param("channel multiplier; 1.0 = SfMLearner's pose net", positive, default=1.0)
    # SfMLearner's 0.01 keeps the raw outputs small at initialisation.
    output_scale: float = param("factor on the raw pose outputs", positive, default=0.01)


@dataclass(frozen=True, kw_only=True)
class AdapNetConfig(_Node):
    width: float = param("channel multiplier; 1.0 = the published AdapNet++", positive, default=1.0)
    # public: DeepSceneSeg/AdapNet-pp's topology, onto which its TensorFlow checkpoints map; width 1.0 only.
    variant: str = param("torchvision or public: which AdapNet++ topology (bss.nets.adapnet, adapnet_public)",
                         one_of(ADAPNET_VARIANTS), default="torchvision")
    # The public AdapNet++ code uses 0.7.
    dropout: float = param("drop probability on res5c's residual branch in stage 1", probability, default=0.5)
    init: str | None = param("torchvision-format ResNet-50 to start the backbone from: a local state dict, "
                             "torchvision (its ImageNet weights, downloaded once), or null",
                             default=None)


NetConfig = DispNetConfig | PoseNetConfig | AdapNetConfig  # any one network's config (bss.train's annotations)


@dataclass(frozen=True, kw_only=True)
class ModelsConfig(_Node):
    dispnet: DispNetConfig = param("depth and outlier-mask network")
    posenet: PoseNetConfig = param("ego-motion network")
    adapnet: AdapNetConfig = param("segmentation network")


@dataclass(frozen=True, kw_only=True)
class ScheduleConfig(_Node):
    """A training stage's schedule (stage 1's; stage 2's adds its own fields in BootstrapConfig)."""

    steps: int = param("optimiser steps", positive)
    batch_size: int = param("items per step, over all processes", positive)
    lr: float = param("Adam's learning rate", positive)
    scale_max: float = param("augmentation: zoom in [1, scale_max], then crop back", at_least(1.0))
    checkpoint_every: int = param("steps between resumable checkpoints", positive)
    log_every: int = param("steps between logged losses", positive)
    workers: int = param("DataLoader worker processes", at_least(0))


def segmentation_choice(value) -> str | None:
    return None if value.strip() else f"expected {TRAIN_SEGMENTATION!r} or a checkpoint path, got {value!r}"


@dataclass(frozen=True, kw_only=True)
class SuperviseConfig(ScheduleConfig):
    """Stage 1's schedule, and per dataset whether it trains the segmentation network or is given one."""

    segmentation: dict[str, str] = param("per dataset: train (stage 1 trains AdapNet++), or an AdapNet++ checkpoint "
                                         "inside models/imported/<dataset>/ that stage 1 takes as it is (the paper's "
                                         "public checkpoints: bss.nets.import_adapnet) while it trains depth alone",
                                         segmentation_choice)

    def segmentation_of(self, dataset: str) -> str:
        """`train`, or the checkpoint path given for `dataset` (a dataset not listed trains)."""
        return self.segmentation.get(dataset, TRAIN_SEGMENTATION)


@dataclass(frozen=True, kw_only=True)
class PoseScheduleConfig(ScheduleConfig):
    """The schedule of a stage that trains a fresh ego-motion net (`selfsup`; `bootstrap` adds a warm-up)."""

    # A fresh pose net beside fine-tuned (or fresh) depth nets: Adam moves each weight by about lr per step, so
    # its translation grows about linearly in lr x output_scale (docs/training.md has the measurements).
    pose_lr: float = param("Adam's learning rate of the ego-motion net (its own parameter group)", positive)
    # Mirroring doubles the variety of turns and makes the lateral motion zero-mean (the training drives turn
    # left and right about equally often: docs/training.md, "What the pose net learns"); monodepth2 flips its
    # training frames with probability 1/2.
    flip: float = param("augmentation: probability of mirroring a snippet left-right (images, K and poses)",
                        probability)
    lr_drop_at: float = param("fraction of each training phase's steps after which every rate is x0.1 "
                              "(monodepth2's step schedule; 1: never)", fraction)


@dataclass(frozen=True, kw_only=True)
class BootstrapConfig(PoseScheduleConfig):
    """Stage 2's schedule: a field added here is a `bootstrap.` param that `supervise` and `selfsup` do not have."""

    pose_warmup_steps: int = param("steps that train only the pose net, through the teacher's depth, before all "
                                   "three networks train together (0: none)", at_least(0))
    batchnorm: str = param("the student's BatchNorm: frozen (the supervised running statistics), batch (the batch's "
                           "statistics while training, running averages at momentum 0.01 for evaluation) or "
                           "reestimate (the video's statistics, re-estimated before the joint phase, then frozen)",
                           one_of(BATCHNORM_MODES))


@dataclass(frozen=True, kw_only=True)
class ExperimentConfig(_Node):
    supervised: str = param("dataset of the supervised stage (and of the teacher)")
    video: str = param("dataset of the unlabeled snippets (stage 2 and the self-supervised ablation)")
    test: str = param("dataset whose test split is evaluated")
    weights: dict[str, float] = param("only the loss weights this experiment changes", at_least(0.0),
                                      keys=("key", LOSS_NAMES))
    bootstrap: dict[str, Any] = param("only the `bootstrap` keys this experiment changes", overrides=BootstrapConfig)
    selfsup: dict[str, Any] = param("only the `selfsup` keys this experiment's ablation changes",
                                    overrides=PoseScheduleConfig)
    # Table III's ablation on the experiment's video: the stage selfsup_<video>, so one experiment per video has it.
    ablation: bool = param("train the self-supervised-only ablation (depth and ego-motion from scratch) beside it",
                           default=False)


@dataclass(frozen=True, kw_only=True)
class DepthCaps(_Node):
    min: float = param("nearest depth evaluated, in metres", positive)
    max: float = param("farthest depth evaluated, in metres", positive)

    def problems(self):
        if self.max <= self.min:
            yield "", f"max must exceed min, got {self.min}..{self.max}"


@dataclass(frozen=True, kw_only=True)
class EvalConfig(_Node):
    outdoor_depth: DepthCaps = param("depth caps outdoors (Eigen protocol)")
    indoor_depth: DepthCaps = param("depth caps indoors")
    ate_snippet: int = param("frames per ATE snippet", at_least(3), odd)
    figure_samples: int = param("rows of the qualitative figures", positive)


@dataclass(frozen=True, kw_only=True)
class Params(_Node):
    seed: int = param("global seed: initialisation, data order, augmentation", at_least(0))
    device: str = param("auto = CUDA when present, else CPU", one_of(DEVICES))
    precision: str = param("training's autocast: auto = bf16 on a CUDA device with native bf16, else fp32; "
                           "bf16 on the CPU only when set", one_of(PRECISIONS))
    reproducible: bool = param("pin torch's CPU kernels to AVX2 and the threads to the cores (bss.cpu_pins)")
    launch: str = param("what dvc.yaml's training commands start with: python (one process) or torchrun with its "
                        "options (one process per GPU)", launcher)
    datasets: dict[str, DatasetConfig] = param("the datasets by name (each makes its stages: bss.graph)",
                                               nonempty=True)
    models: ModelsConfig = param("the three networks")
    supervise: SuperviseConfig = param("stage 1's schedule, and which segmentation networks it is given")
    bootstrap: BootstrapConfig = param("stage 2's schedule")
    selfsup: PoseScheduleConfig = param("the self-supervised-only ablation's schedule (Table III, from scratch)")
    weights: LossWeights = param("loss weights every experiment inherits")
    experiments: dict[str, ExperimentConfig] = param("the experiments by name (each makes its stages: bss.graph)",
                                                     nonempty=True)
    evaluate: EvalConfig = param("evaluation settings")
    path: str = "params.yaml"

    def problems(self):
        for group in ("datasets", "experiments"):
            for name in getattr(self, group):
                if not NAME.fullmatch(name):
                    yield (f"{group}.{name}", "expected a name of letters, digits and _ starting with a letter (it "
                                              "names stages, e.g. prepare_<dataset>, eval_<experiment>, and folders)")
        for name in sorted(set(self.datasets) & set(self.experiments)):
            yield (f"experiments.{name}", f"{name!r} names both a dataset and an experiment; stage and report names "
                                          "(supervise_<dataset>, bootstrap_<experiment>, reports/eval/<experiment>) "
                                          "need them distinct: rename one")
        for exp, cfg in self.experiments.items():
            for role in ("supervised", "video", "test"):
                name = getattr(cfg, role)
                if name not in self.datasets:
                    yield (f"experiments.{exp}.{role}", f"names dataset {name!r}, which is not under datasets "
                                                        f"(defined: {sorted(self.datasets)})")
        for exp, cfg in self.experiments.items():
            if cfg.supervised in self.datasets and "train" not in self.datasets[cfg.supervised].splits:
                yield (f"experiments.{exp}.supervised", f"names dataset {cfg.supervised!r}, which has no train split "
                                                        f"(labeled frames) for stage 1: datasets.{cfg.supervised}.splits "
                                                        f"holds {sorted(self.datasets[cfg.supervised].splits)}")
        for ds in self.supervise.segmentation:
            if ds not in self.datasets:
                yield (f"supervise.segmentation.{ds}", f"names dataset {ds!r}, which is not under datasets "
                                                       f"(defined: {sorted(self.datasets)})")

    def resolved_weights(self, exp: str, only: tuple[str, ...] | None = None) -> LossWeights:
        """The experiment's weights: its own overrides on top of the top-level defaults.

        `only` keeps just those losses (the others weigh 0) and reads just their params, e.g. the
        self-supervised-only ablation's photometric, ssim, smoothness and outlier.
        """
        overrides = self.experiment(exp).weights
        if only is None and isinstance(overrides, _KeyedDict):
            _record(overrides._key.removesuffix("."))  # all seven: the result depends on the whole mapping
        return LossWeights(**{
            name: (overrides[name] if name in overrides else getattr(self.weights, name))
            if only is None or name in only else 0.0
            for name in LOSS_NAMES
        })

    def resolved_bootstrap(self, exp: str) -> BootstrapConfig:
        """Stage 2's schedule for `exp`: `experiments.<exp>.bootstrap` on top of the top-level `bootstrap`."""
        return _overridden(self.bootstrap, self.experiment(exp).bootstrap)

    def resolved_selfsup(self, exp: str) -> PoseScheduleConfig:
        """The ablation's schedule for the experiment it mirrors: `experiments.<exp>.selfsup` on top of `selfsup`."""
        return _overridden(self.selfsup, self.experiment(exp).selfsup)

    def experiment(self, exp: str) -> ExperimentConfig:
        if exp not in self.experiments:
            raise ConfigError(f"{self.path}: unknown experiment {exp!r}; expected one of {sorted(self.experiments)}")
        return self.experiments[exp]


def _overridden(base: _Node, overrides: Mapping[str, Any]) -> Any:
    """`base` with the keys `overrides` sets replaced, a new object of base's class.

    Reads (and so records, for the dvc.yaml test) the override mapping as a whole, since adding a key to it
    changes the result, and each inherited key of `base` by name, since only those reach the result.
    """
    if isinstance(overrides, _KeyedDict):
        _record(overrides._key.removesuffix("."))
    return type(base)(**{f.name: overrides[f.name] if f.name in overrides else getattr(base, f.name)
                         for f in param_fields(type(base))})


# --- reading ---------------------------------------------------------------------------------------------------

def load_params(path: str | Path = "params.yaml") -> Params:
    """Read and validate params.yaml; raise ConfigError naming the file and key on any problem."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"params file {path} does not exist")
    return parse_params(read_yaml(path), str(path))


def parse_params(raw: Any, origin: str = "params.yaml") -> Params:
    """Validate a params mapping (as read from YAML) into `Params`."""
    if os.environ.get("BSS_RECORD_PARAMS"):
        _start_recording(os.environ["BSS_RECORD_PARAMS"])
    return _keyed(dataclasses.replace(_Parser(origin).node(Params, raw, ""), path=origin), "")


def as_mapping(node: _Node) -> dict[str, Any]:
    """A parsed params node back as the plain mapping of params it holds (every key, defaulted ones included)."""
    def plain(value):
        if isinstance(value, _Node):
            return {f.name: plain(getattr(value, f.name)) for f in param_fields(type(value))}
        if isinstance(value, dict):
            return {name: plain(item) for name, item in value.items()}
        return value

    return plain(node)


@functools.cache
def _types(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)  # the annotations are strings (`from __future__ import annotations`)


_EXPECTED = {int: "an integer", float: "a number", str: "a string", bool: "true or false"}


class _Parser:
    """Builds a schema class from a mapping, field by field, naming the first problem's dotted key."""

    def __init__(self, origin: str):
        self.origin = origin

    def fail(self, key: str, message: str):
        raise ConfigError(f"{self.origin}: {key}: {message}" if key else f"{self.origin}: {message}")

    def node(self, cls: type, raw: Any, key: str) -> _Node:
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
        if isinstance(kind, type) and issubclass(kind, _Node):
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
