"""Typed parameters: params.yaml -> validated dataclasses, read by walking the dataclasses themselves.

The dataclasses below are the whole schema (how they are read: bss.schema). A field's type says what its key holds, its `param(...)` its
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

import dataclasses
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bss.errors import ConfigError
from bss.params_yaml import read_yaml
from bss.schema import (KeyedDict, Node, Parser, at_least, fraction, keyed, launcher, multiple_of_32, odd, one_of,
                        overridden, param, param_fields, paths, positive, probability, record, start_recording)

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


# --- the schema ------------------------------------------------------------------------------------------------

@dataclass(frozen=True, kw_only=True)
class LossWeights(Node):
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
class DatasetConfig(Node):
    source: str = param("synthetic, the real adapter that reads `root` (bss.data.sources), or none (not available: "
                        "its experiments are not run)", one_of(SOURCES + (NOT_AVAILABLE,)))
    root: Any = param("the real dataset's folder (video: a file, a frames folder or a list of them); null for "
                      "synthetic",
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
class DispNetConfig(Node):
    width: float = param("channel multiplier; 1.0 = SfMLearner's DispNet", positive, default=1.0)
    init: str | None = param("torchvision-format ResNet-50 to start the first conv from: a local state dict, "
                             "torchvision (its ImageNet weights, downloaded once), or null",
                             default=None)


@dataclass(frozen=True, kw_only=True)
class PoseNetConfig(Node):
    width: float = param("channel multiplier; 1.0 = SfMLearner's pose net", positive, default=1.0)
    # SfMLearner's 0.01 keeps the raw outputs small at initialisation.
    output_scale: float = param("factor on the raw pose outputs", positive, default=0.01)


@dataclass(frozen=True, kw_only=True)
class AdapNetConfig(Node):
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
class ModelsConfig(Node):
    dispnet: DispNetConfig = param("depth and outlier-mask network")
    posenet: PoseNetConfig = param("ego-motion network")
    adapnet: AdapNetConfig = param("segmentation network")


@dataclass(frozen=True, kw_only=True)
class ScheduleConfig(Node):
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
class ExperimentConfig(Node):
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
class DepthCaps(Node):
    min: float = param("nearest depth evaluated, in metres", positive)
    max: float = param("farthest depth evaluated, in metres", positive)

    def problems(self):
        if self.max <= self.min:
            yield "", f"max must exceed min, got {self.min}..{self.max}"


@dataclass(frozen=True, kw_only=True)
class EvalConfig(Node):
    outdoor_depth: DepthCaps = param("depth caps outdoors (Eigen protocol)")
    indoor_depth: DepthCaps = param("depth caps indoors")
    ate_snippet: int = param("frames per ATE snippet", at_least(3), odd)
    figure_samples: int = param("rows of the qualitative figures", positive)


@dataclass(frozen=True, kw_only=True)
class Params(Node):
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
                held = sorted(self.datasets[cfg.supervised].splits)
                yield (f"experiments.{exp}.supervised", f"names dataset {cfg.supervised!r}, which has no train split "
                                                        f"(labeled frames) for stage 1: datasets.{cfg.supervised}."
                                                        f"splits holds {held}")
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
        if only is None and isinstance(overrides, KeyedDict):
            record(overrides._key.removesuffix("."))  # all seven: the result depends on the whole mapping
        return LossWeights(**{
            name: (overrides[name] if name in overrides else getattr(self.weights, name))
            if only is None or name in only else 0.0
            for name in LOSS_NAMES
        })

    def resolved_bootstrap(self, exp: str) -> BootstrapConfig:
        """Stage 2's schedule for `exp`: `experiments.<exp>.bootstrap` on top of the top-level `bootstrap`."""
        return overridden(self.bootstrap, self.experiment(exp).bootstrap)

    def resolved_selfsup(self, exp: str) -> PoseScheduleConfig:
        """The ablation's schedule for the experiment it mirrors: `experiments.<exp>.selfsup` on top of `selfsup`."""
        return overridden(self.selfsup, self.experiment(exp).selfsup)

    def experiment(self, exp: str) -> ExperimentConfig:
        if exp not in self.experiments:
            raise ConfigError(f"{self.path}: unknown experiment {exp!r}; expected one of {sorted(self.experiments)}")
        return self.experiments[exp]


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
        start_recording(os.environ["BSS_RECORD_PARAMS"])
    return keyed(dataclasses.replace(Parser(origin).node(Params, raw, ""), path=origin), "")
