"""The three networks of paper §III-A, built, saved and loaded by name.

arch "dispnet" -> DispNet(width), "posenet" -> PoseNet(width, num_source, output_scale), "adapnet" ->
AdapNetPP(num_classes, width, dropout) or, with variant "public", AdapNetPPPublic (the public TensorFlow code's
topology, bss.nets.adapnet_public); the params among these default as bss.config's DispNetConfig, PoseNetConfig
and AdapNetConfig say. Width rule for every layer: channels = max(4, floor(c * width + 0.5)); the 1- and C-channel
output heads are never scaled. Checkpoints are {"arch", "cfg", "state_dict", "extra"} files read with
`torch.load(weights_only=True)`. Every network returns float32, also under bf16 autocast (the training's
`precision`, bss.train.runtime.autocast), for the losses: DispNet's output heads run in float32, AdapNet++'s
logits and the pose net's output are cast to it.
"""
from __future__ import annotations

import hashlib
import inspect
import os
from pathlib import Path
from typing import Any, Callable, Iterable

import torch
from torch import nn

from bss.config import ADAPNET_VARIANTS, AdapNetConfig, DispNetConfig, PoseNetConfig, param_fields
from bss.io import atomic_write
from bss.nets.adapnet import AdapNetPP
from bss.nets.adapnet_public import AdapNetPPPublic
from bss.nets.dispnet import DepthOutput, DispNet
from bss.nets.posenet import PoseNet

__all__ = ["AdapNetPP", "AdapNetPPPublic", "CheckpointError", "DepthOutput", "DispNet", "PoseNet", "build_model",
           "init_from_resnet", "load_model", "preferred_memory_format", "reestimate_batchnorm", "save_model",
           "to_device"]

ADAPNET_CLASSES: dict[str, type[nn.Module]] = {"torchvision": AdapNetPP, "public": AdapNetPPPublic}
assert tuple(ADAPNET_CLASSES) == ADAPNET_VARIANTS, "bss.config.ADAPNET_VARIANTS names the AdapNet++ classes"


def build_adapnet(num_classes: int, width: float = AdapNetConfig.width, dropout: float = AdapNetConfig.dropout,
                  variant: str = AdapNetConfig.variant) -> nn.Module:
    """AdapNet++ of `variant` (ADAPNET_CLASSES) with the other arguments."""
    if variant not in ADAPNET_CLASSES:
        raise ValueError(f"variant: expected one of {list(ADAPNET_CLASSES)}, got {variant!r}")
    return ADAPNET_CLASSES[variant](num_classes, width, dropout)


# What builds each arch from its config keys, and the classes it builds.
ARCHS: dict[str, Callable[..., nn.Module]] = {"dispnet": DispNet, "posenet": PoseNet, "adapnet": build_adapnet}
MODEL_TYPES: dict[str, tuple[type[nn.Module], ...]] = {"dispnet": (DispNet,), "posenet": (PoseNet,),
                                                       "adapnet": tuple(ADAPNET_CLASSES.values())}
# Each network's params (models.<arch> in params.yaml); its constructor takes its defaults from there.
CONFIGS = {"dispnet": DispNetConfig, "posenet": PoseNetConfig, "adapnet": AdapNetConfig}
# Constructor keys that change the tensors' shapes (or, for output_scale, their meaning): a checkpoint must
# agree with the caller on these.
STRUCTURAL = {"dispnet": ("width",), "posenet": ("width", "num_source", "output_scale"),
              "adapnet": ("num_classes", "width", "variant")}
# Constructor keys and defaults, read off the constructors: the params (but init, which is not the network's)
# and the keys the data fixes (adapnet's num_classes, posenet's num_source).
OPTIONS = {arch: tuple(inspect.signature(cls).parameters) for arch, cls in ARCHS.items()}
DEFAULTS = {arch: {name: p.default for name, p in inspect.signature(cls).parameters.items() if p.default is not p.empty}
            for arch, cls in ARCHS.items()}
RESNET_PREFIXES = ("conv1.", "bn1.", "layer1.", "layer2.", "layer3.", "layer4.")


class CheckpointError(ValueError):
    """A checkpoint or weights file that cannot be used; the message names the file and what was expected."""


def preferred_memory_format(device: torch.device | str) -> torch.memory_format:
    """The layout the networks run in on `device`: channels-last on CPU, where oneDNN's convolutions ran 1.2-2x
    faster forward and backward at the default sizes (bench/train_steps.py); PyTorch's default on CUDA, where
    it was not measured. The networks return contiguous outputs in either layout."""
    return torch.channels_last if torch.device(device).type == "cpu" else torch.contiguous_format


def to_device(model: nn.Module, device: torch.device | str) -> nn.Module:
    """Move `model` to `device` in place, in that device's preferred memory format; returns the model."""
    return model.to(device=device, memory_format=preferred_memory_format(device))


def _check_arch(arch: str) -> None:
    if arch not in ARCHS:
        raise ValueError(f"arch: expected one of {sorted(ARCHS)}, got {arch!r}")


def build_model(arch: str, **cfg: Any) -> nn.Module:
    """A fresh network of `arch` from its config keys (see OPTIONS); None values count as unset.

    `init` (dispnet, adapnet): path of a local torchvision ResNet-50 state dict to start from (init_from_resnet).
    """
    _check_arch(arch)
    cfg = {k: v for k, v in cfg.items() if v is not None}
    takes_init = "init" in {f.name for f in param_fields(CONFIGS[arch])}
    init = cfg.pop("init", None) if takes_init else None
    unknown = sorted(set(cfg) - set(OPTIONS[arch]))
    if unknown:
        raise ValueError(f"{arch}: unknown config keys {unknown}; valid keys: {list(OPTIONS[arch])}"
                         + (" and init" if takes_init else ""))
    model = ARCHS[arch](**cfg)
    if init is not None:
        init_from_resnet(model, init)
    return model


def _full_cfg(arch: str, cfg: dict) -> dict:
    """cfg with the constructor defaults filled in and `init` dropped (a checkpoint already holds the weights)."""
    return {**DEFAULTS[arch], **{k: v for k, v in cfg.items() if k != "init" and v is not None}}


def save_model(path: str | os.PathLike, model: nn.Module, arch: str, cfg: dict, extra: dict | None = None) -> None:
    """Write {"arch", "cfg", "state_dict", "extra"} to `path` atomically (bss.io.atomic_write: a full disk
    raises DiskFullError naming `path` and keeps the old file).

    `cfg` must describe `model` (checked on STRUCTURAL keys); `extra` may hold tensors, numbers, strings, lists
    and dicts only (what `torch.load(weights_only=True)` reads back), e.g. an optimizer state dict and the step.
    """
    _check_arch(arch)
    model = getattr(model, "module", model)  # a DistributedDataParallel wrapper saves its inner model
    if not isinstance(model, MODEL_TYPES[arch]):
        expected = " or ".join(t.__name__ for t in MODEL_TYPES[arch])
        raise ValueError(f"save_model: arch {arch!r} expects a {expected}, got {type(model).__name__}")
    cfg = _full_cfg(arch, dict(cfg))
    diff = [f"{k}={cfg.get(k)} (model: {getattr(model, k)})" for k in STRUCTURAL[arch]
            if cfg.get(k) != getattr(model, k)]
    if diff:
        raise ValueError(f"save_model: cfg does not describe the model: {', '.join(diff)}")
    blob = {"arch": arch, "cfg": cfg, "state_dict": model.state_dict(),
            "extra": extra if extra is not None else {}}

    def write(tmp: Path) -> None:
        # Through a Python file object: a full disk surfaces as OSError(ENOSPC) rather than torch's "unexpected
        # pos", and the archive's record names do not depend on the temporary file's name.
        with open(tmp, "wb") as f:
            torch.save(blob, f)

    atomic_write(path, write)


def _read(path: Path, map_location: Any, what: str) -> Any:
    if not path.is_file():
        raise CheckpointError(f"{path}: no such {what} file")
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises several types for truncated or non-torch files
        raise CheckpointError(f"{path}: cannot be read as a {what} file ({type(exc).__name__}: {exc})") from exc


def load_model(path: str | os.PathLike, arch: str | None = None, cfg: dict | None = None,
               map_location: Any = "cpu") -> tuple[nn.Module, dict]:
    """Rebuild the network saved at `path`; meta = {"arch", "cfg", "extra"}.

    If `arch` or `cfg` is given, the file must hold that arch with the same structural keys (STRUCTURAL);
    other keys of `cfg` (dropout) override the saved ones: a saved dropout is a record, the one the network was
    built with when the file was written (an imported public checkpoint's: the public code's 0.7, the one its
    weights trained with), and every stage that builds a network from a file passes its own,
    models.adapnet.dropout. Anything else raises CheckpointError.
    """
    path = Path(path)
    blob = _read(path, map_location, "checkpoint")
    if not isinstance(blob, dict) or not {"arch", "cfg", "state_dict"} <= set(blob):
        found = sorted(blob) if isinstance(blob, dict) else type(blob).__name__
        raise CheckpointError(f"{path}: not a bss checkpoint (expected keys arch, cfg, state_dict; found {found})")
    saved_arch = blob["arch"]
    if saved_arch not in ARCHS:
        raise CheckpointError(f"{path}: holds unknown arch {saved_arch!r}")
    saved_cfg = _full_cfg(saved_arch, dict(blob["cfg"]))  # a key it predates holds its default (adapnet's variant)
    if arch is not None and arch != saved_arch:
        raise CheckpointError(f"{path}: holds arch {saved_arch!r} (cfg {saved_cfg}), expected arch {arch!r}"
                              + (f" (cfg {cfg})" if cfg else ""))
    wanted = dict(saved_cfg)
    if cfg is not None:
        want = _full_cfg(saved_arch, cfg)
        diff = [k for k in STRUCTURAL[saved_arch] if want.get(k) != saved_cfg.get(k)]
        if diff:
            raise CheckpointError(
                f"{path}: holds {saved_arch} with {', '.join(f'{k}={saved_cfg.get(k)}' for k in diff)}, "
                f"expected {', '.join(f'{k}={want.get(k)}' for k in diff)} (saved cfg {saved_cfg}, "
                f"expected cfg {want})")
        wanted.update(want)
    try:
        model = build_model(saved_arch, **wanted)
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: cannot build arch {saved_arch!r} from cfg {wanted}: {exc}") from exc
    try:
        model.load_state_dict(blob["state_dict"])
    except (RuntimeError, TypeError) as exc:
        raise CheckpointError(f"{path}: weights do not fit arch {saved_arch!r} with cfg {wanted}: {exc}") from exc
    return model, {"arch": saved_arch, "cfg": wanted, "extra": blob.get("extra", {})}


# `init: torchvision`: torchvision's ResNet50_Weights.IMAGENET1K_V1, whose file name carries its sha256's first
# 8 hex digits (torchvision's convention, checked by torch.hub).
TORCHVISION_INIT = "torchvision"
TORCHVISION_RESNET50_URL = "https://download.pytorch.org/models/resnet50-0676ba61.pth"


def torchvision_resnet50() -> Path:
    """torchvision's ImageNet ResNet-50 file in torch.hub's cache (<torch.hub.get_dir()>/checkpoints/), downloaded
    there once with its hash check when missing. CheckpointError, naming the file to place there, when the
    download fails (an offline machine) or a file found there is not that file."""
    name = TORCHVISION_RESNET50_URL.rsplit("/", 1)[1]
    prefix = name.rsplit("-", 1)[1].split(".")[0]
    target = Path(torch.hub.get_dir()) / "checkpoints" / name
    if not target.is_file():
        target.parent.mkdir(parents=True, exist_ok=True)
        try:
            torch.hub.download_url_to_file(TORCHVISION_RESNET50_URL, str(target), hash_prefix=prefix, progress=False)
        except Exception as exc:  # URLError offline, RuntimeError on a hash mismatch
            raise CheckpointError(f"init: {TORCHVISION_INIT}: could not download {TORCHVISION_RESNET50_URL} "
                                  f"({type(exc).__name__}: {exc}); on an offline machine place that file at "
                                  f"{target}, or set init to a local ResNet-50 .pth") from exc
    digest = hashlib.sha256(target.read_bytes()).hexdigest()
    if not digest.startswith(prefix):
        raise CheckpointError(f"{target}: sha256 {digest[:8]}..., expected {prefix}... (torchvision's {name}); "
                              f"delete it to download it again")
    return target


def _read_resnet(path: Path) -> dict[str, torch.Tensor]:
    state = _read(path, "cpu", "ResNet-50 state dict")
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()) \
            or "conv1.weight" not in state or "layer4.2.conv3.weight" not in state:
        found = sorted(state)[:6] if isinstance(state, dict) else type(state).__name__
        raise CheckpointError(f"{path}: not a torchvision-format ResNet-50 state dict (expected tensors named "
                              f"conv1.weight, bn1.*, layer1..layer4.*; found {found})")
    return state


def _init_adapnet(model: AdapNetPP, state: dict[str, torch.Tensor], path: Path) -> list[str]:
    own = model.state_dict()
    # Files saved before torch 0.4 (e.g. torchvision's original resnet50 weights) have no BN step counters.
    keys = [k for k in own if k.startswith(RESNET_PREFIXES)
            and (k in state or not k.endswith(".num_batches_tracked"))]
    missing = [k for k in keys if k not in state]
    wrong = [f"{k} {tuple(state[k].shape)} vs {tuple(own[k].shape)}" for k in keys
             if k in state and state[k].shape != own[k].shape]
    if missing or wrong:
        raise CheckpointError(
            f"{path}: does not fit the AdapNet++ backbone at width {model.width} (a torchvision ResNet-50 fits "
            f"width 1.0); missing {missing[:3]}{'...' if len(missing) > 3 else ''}, file vs model shapes "
            f"{wrong[:3]}{'...' if len(wrong) > 3 else ''}")
    # The multiscale units keep one conv2 kernel (split by output channel at run time), so every tensor maps 1:1.
    model.load_state_dict({k: state[k] for k in keys}, strict=False)
    return keys


def _init_dispnet(model: DispNet, state: dict[str, torch.Tensor], path: Path) -> list[str]:
    """ResNet's conv1 + bn1 folded into DispNet's first conv (both 7x7, stride 2, 3 input channels, then ReLU)."""
    conv = model.conv1[0]
    n = conv.out_channels
    w = state["conv1.weight"]
    bn = {k: state.get(f"bn1.{k}") for k in ("weight", "bias", "running_mean", "running_var")}
    if w.shape[1:] != conv.weight.shape[1:] or w.shape[0] < n or any(v is None for v in bn.values()):
        raise CheckpointError(f"{path}: conv1.weight {tuple(w.shape)} with bn1.* cannot start DispNet's first conv "
                              f"{tuple(conv.weight.shape)} (needs 3x7x7 kernels, at least {n} filters)")
    mean = torch.tensor((0.485, 0.456, 0.406)).view(1, 3, 1, 1)
    std = torch.tensor((0.229, 0.224, 0.225)).view(1, 3, 1, 1)
    # ResNet sees (x - mean) / std, DispNet 2x - 1: x_resnet = x_disp / (2 std) + (0.5 - mean) / std, so the
    # folded layer matches ResNet's relu(bn1(conv1)) exactly away from the zero-padded border.
    w = w[:n].double()
    scale = bn["weight"][:n].double() / torch.sqrt(bn["running_var"][:n].double() + 1e-5)
    offset = (w * ((0.5 - mean) / std).double()).sum(dim=(1, 2, 3))
    with torch.no_grad():
        conv.weight.copy_((w / (2 * std.double()) * scale.view(-1, 1, 1, 1)).float())
        conv.bias.copy_((scale * (offset - bn["running_mean"][:n].double()) + bn["bias"][:n].double()).float())
    return ["conv1.0.weight", "conv1.0.bias"]


def init_from_resnet(model: nn.Module, path: str | os.PathLike) -> list[str]:
    """Start a network from a torchvision-format ResNet-50 state dict; returns the model keys loaded.

    AdapNetPP: the whole backbone (conv1, bn1, layer1..layer4; needs width 1); decoder and eASPP untouched.
    DispNet: only its first conv shares ResNet's kernel shape; it gets conv1 + bn1 folded (first filters).
    `path`: a local file, or TORCHVISION_INIT for torchvision's ImageNet weights (`torchvision_resnet50`, the
    only download, and only when asked for).
    """
    path = torchvision_resnet50() if str(path) == TORCHVISION_INIT else Path(path)
    model = getattr(model, "module", model)
    if isinstance(model, AdapNetPP):
        return _init_adapnet(model, _read_resnet(path), path)
    if isinstance(model, DispNet):
        return _init_dispnet(model, _read_resnet(path), path)
    if isinstance(model, AdapNetPPPublic):
        raise ValueError("init_from_resnet: the public AdapNet++ variant has pre-activation units that no "
                         "torchvision ResNet-50 maps onto; it loads the public TensorFlow checkpoints "
                         "(bss.nets.adapnet_public_variables.load_public_variables)")
    raise ValueError(f"init_from_resnet: no ResNet-50 tensor fits a {type(model).__name__} "
                     f"(only AdapNetPP and DispNet)")


def reestimate_batchnorm(net: nn.Module, batches: Iterable[torch.Tensor], device: torch.device | str) -> None:
    """AdaBN (Li et al. 2016): every BatchNorm layer's running mean and variance become the cumulative
    statistics of `net`'s activations over `batches` ((B, 3, H, W) images); no weight changes. Leaves the
    BatchNorm layers in eval mode with their momentum restored; the rest of `net` keeps its mode."""
    layers = [m for m in net.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    momenta = [m.momentum for m in layers]
    for m in layers:
        m.reset_running_stats()
        m.momentum = None  # torch's cumulative average
        m.train()
    with torch.no_grad():
        for images in batches:
            net(images.to(device))
    for m, momentum in zip(layers, momenta):
        m.momentum = momentum
        m.eval()
