"""The variables of DeepSceneSeg/AdapNet-pp's TensorFlow checkpoints, and how they load onto AdapNetPPPublic.

Names: the public train.py and evaluate.py build the network inside one variable_scope (`TF_SCOPES`):
'resnet_v1_50' until 2019-03-04, 'resnet_v2_50' since (DeepSceneSeg/AdapNet-pp commit 7e02714; HEAD's evaluate.py
restores the released checkpoints under it). The names below the scope are the same in both, so either loads; a
checkpoint holds one (`checkpoint_scope`). Below it, network_base creates each kernel as get_variable('') inside
variable_scope 'weights', which TF names '<layer>/weights' (the empty name leaves the scope's own), and each
BatchNorm's four as '<layer>/BatchNorm/gamma', 'beta', 'moving_mean', 'moving_variance'. No layer has a bias: only
network_base's fc and conv_bias create 'biases', and AdapNet_pp calls neither. A unit's scope is 'block<b>/unit_<u>/bottleneck_v1'; its
'conv3/BatchNorm' is the one that normalises the unit's sum (bss.nets.adapnet_public: `bn3`).

Kernels: TF conv2d's (h, w, in, out) -> torch Conv2d's (out, in, h, w), and TF conv2d_transpose's (h, w, out, in)
-> torch ConvTranspose2d's (in, out, h, w): the same axis permutation (3, 2, 0, 1) and no flip (both frameworks
correlate, and in both a transposed conv is that correlation's gradient). A split conv keeps its one kernel.

Ignored (`IGNORED`): what a training checkpoint holds besides the network, optimizer slots ('<variable>/Adam',
'<variable>/Adam_1' of the public train.py's Adam, '<variable>/Momentum') and bookkeeping ('beta1_power',
'beta2_power', 'global_step', train.py's 'Global_Step'). The BatchNorms' num_batches_tracked counters are torch's
own (used only without a momentum) and keep their values.
"""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import torch

from bss.nets import CheckpointError
from bss.nets.adapnet_public import AdapNetPPPublic

TF_SCOPES = ("resnet_v1_50", "resnet_v2_50")  # the public code's scope until 2019-03-04, and since
IGNORED = frozenset({"Adam", "Adam_1", "Momentum", "beta1_power", "beta2_power", "global_step", "Global_Step"})
BATCHNORM = {"gamma": "weight", "beta": "bias", "moving_mean": "running_mean", "moving_variance": "running_var"}
TRAINABLE = ("weights", "gamma", "beta")  # the last name parts of the public trainable variables
KERNEL_TO_TORCH = (3, 2, 0, 1)  # TF kernel axes -> torch's, conv2d and conv2d_transpose alike
KERNEL_TO_TF = (2, 3, 1, 0)
# The public _setup's scope of each eASPP and decoder layer (each a conv + BatchNorm) -> the module it loads into.
DECODER_SCOPES = {
    "conv256": "aspp.branch1x1",
    "conv70": "aspp.cascades.0.0", "conv7": "aspp.cascades.0.1", "conv247": "aspp.cascades.0.2",
    "conv71": "aspp.cascades.0.3",
    "conv80": "aspp.cascades.1.0", "conv8": "aspp.cascades.1.1", "conv248": "aspp.cascades.1.2",
    "conv81": "aspp.cascades.1.3",
    "conv90": "aspp.cascades.2.0", "conv9": "aspp.cascades.2.1", "conv249": "aspp.cascades.2.2",
    "conv91": "aspp.cascades.2.3",
    "conv57": "aspp.pool", "conv10": "aspp.fuse",
    "conv174": "skip_res3", "conv32": "skip_res2",
    "conv41": "up1", "conv89": "refine1.0", "conv96": "refine1.1",
    "conv16": "up2", "conv88": "refine2.0", "conv95": "refine2.1", "conv78": "refine2.2",
    "conv5": "up3", "conv911": "aux_quarter", "conv912": "aux_eighth",
}
CLASS_SCOPES = ("conv78", "conv5", "conv911", "conv912")  # the layers with void + C channels


@dataclass(frozen=True)
class PublicVariable:
    """Where one TF variable goes: `key` of the model's state dict; `shape`, its shape in TF."""

    key: str
    shape: tuple[int, ...]


def _kernel(scope: str, module: str) -> dict[str, str]:
    return {f"{scope}/weights": f"{module}.weight"}


def _batchnorm(scope: str, module: str) -> dict[str, str]:
    return {f"{scope}/BatchNorm/{tf}": f"{module}.{torch_name}" for tf, torch_name in BATCHNORM.items()}


def _unit_names(scope: str, module: str, has_shortcut: bool) -> dict[str, str]:
    names = {**_kernel(f"{scope}/conv1", f"{module}.conv1"), **_batchnorm(f"{scope}/conv1", f"{module}.bn1"),
             **_kernel(f"{scope}/conv2", f"{module}.conv2"), **_batchnorm(f"{scope}/conv2", f"{module}.bn2"),
             **_kernel(f"{scope}/conv3", f"{module}.conv3"), **_batchnorm(f"{scope}/conv3", f"{module}.bn3")}
    if has_shortcut:
        names |= _kernel(f"{scope}/shortcut", f"{module}.shortcut")
    return names


def _names(model: AdapNetPPPublic, top: str) -> dict[str, str]:
    """TF variable name (under the scope `top`) -> the model's state-dict key, for every public variable."""
    names = {**_batchnorm("conv0", "input_bn"), **_kernel("conv1", "conv1"), **_batchnorm("conv1", "bn1")}
    for b, block in enumerate(model.blocks(), start=1):
        for u, unit in enumerate(block, start=1):
            names |= _unit_names(f"block{b}/unit_{u}/bottleneck_v1", f"block{b}.{u - 1}", unit.shortcut is not None)
    for scope, module in DECODER_SCOPES.items():
        names |= {**_kernel(scope, f"{module}.0"), **_batchnorm(scope, f"{module}.1")}
    return {f"{top}/{name}": key for name, key in names.items()}


def _tf_shape(tensor: torch.Tensor) -> tuple[int, ...]:
    return tuple(tensor.permute(KERNEL_TO_TF).shape) if tensor.dim() == 4 else tuple(tensor.shape)


def _check_scope(scope: str) -> None:
    if scope not in TF_SCOPES:
        raise ValueError(f"scope: expected one of {list(TF_SCOPES)}, got {scope!r}")


def public_variables(model: AdapNetPPPublic, scope: str = TF_SCOPES[-1]) -> dict[str, PublicVariable]:
    """Every variable of the public checkpoint `model` takes, named under `scope` (one of TF_SCOPES; default the
    public code's since 2019-03-04): TF name -> (state-dict key, TF shape)."""
    _check_scope(scope)
    state = model.state_dict()
    return {name: PublicVariable(key, _tf_shape(state[key])) for name, key in _names(model, scope).items()}


def public_variable_shapes(model: AdapNetPPPublic, scope: str = TF_SCOPES[-1]) -> dict[str, tuple[int, ...]]:
    """TF name -> TF shape of every variable of the public checkpoint `model` takes, named under `scope`."""
    return {name: var.shape for name, var in public_variables(model, scope).items()}


def is_trainable(name: str) -> bool:
    """Whether the public code trains TF variable `name` (kernels, gamma, beta; not the moving statistics)."""
    return name.rsplit("/", 1)[-1] in TRAINABLE


def is_ignored(name: str) -> bool:
    """Whether `name` is an optimizer slot or bookkeeping (`IGNORED`), not a network variable."""
    return name.rsplit("/", 1)[-1] in IGNORED


def checkpoint_scope(names: Iterable[str]) -> str:
    """The one scope of TF_SCOPES that the network variables among `names` (all but `IGNORED`) sit under.

    CheckpointError when they sit under both (a checkpoint mixing the public code's old and new names), or when
    none sits under either (not a public AdapNet++ checkpoint); a name outside the one scope found is left for
    load_public_variables to name.
    """
    network = sorted(name for name in names if not is_ignored(name))
    found = {scope: [n for n in network if n.startswith(f"{scope}/")] for scope in TF_SCOPES}
    present = [scope for scope in TF_SCOPES if found[scope]]
    if len(present) > 1:
        counts = "; ".join(f"{len(found[s])} under {s}/, e.g. {found[s][0]}" for s in present)
        raise CheckpointError(f"the checkpoint mixes the public AdapNet++'s two scope names ({counts}); expected "
                              f"every network variable under one of them (the public code's {TF_SCOPES[0]} until "
                              f"2019-03-04, {TF_SCOPES[1]} since)")
    if not present:
        shown = f"e.g. {network[0]} ({len(network)} network variables)" if network else "no network variable"
        raise CheckpointError(f"the checkpoint has no variable under {TF_SCOPES[0]}/ or {TF_SCOPES[1]}/, the public "
                              f"AdapNet++'s scope names (e.g. {TF_SCOPES[1]}/conv1/weights); it has {shown}")
    return present[0]


def _to_torch(array: np.ndarray) -> torch.Tensor:
    """A TF variable's value (4-D kernel or 1-D BatchNorm vector) in torch's layout."""
    if array.ndim == 4:
        array = array.transpose(KERNEL_TO_TORCH)
    return torch.from_numpy(np.ascontiguousarray(array, dtype=np.float32))


def _shape_error(name: str, expected: tuple[int, ...], got: tuple[int, ...], model: AdapNetPPPublic) -> str:
    message = f"{name}: expected shape {expected}, got {got}"
    if name.split("/")[1] in CLASS_SCOPES and got:
        message += (f" (the checkpoint has {got[-1]} outputs, void + {got[-1] - 1} classes; the model has void + "
                    f"{model.num_classes}: build it with num_classes={got[-1] - 1})")
    return message


def load_public_variables(model: AdapNetPPPublic, tensors: dict[str, np.ndarray]) -> str:
    """Set every parameter and BatchNorm statistic of `model` from the public checkpoint's `tensors` (TF name ->
    array, e.g. bss.nets.tf_checkpoint.read_checkpoint's), in place; returns the scope they were under.

    Raises CheckpointError, before changing anything, when the names are under both or neither of TF_SCOPES
    (checkpoint_scope), or naming the first (in name order) TF variable that has no place in `model` (beyond
    `IGNORED`), the first of a wrong shape (expected and got; for the class layers, the class counts), or the
    first that `model` needs and `tensors` lacks.
    """
    if not isinstance(model, AdapNetPPPublic):
        raise TypeError(f"load_public_variables: expected an AdapNetPPPublic, got {type(model).__name__}")
    scope = checkpoint_scope(tensors)
    expected = public_variables(model, scope)
    state = {}
    for name in sorted(tensors):
        if is_ignored(name):
            continue
        if name not in expected:
            raise CheckpointError(f"{name}: no variable of the public AdapNet++ has this name (expected one of its "
                                  f"{len(expected)} variables, e.g. {scope}/conv1/weights; ignored: optimizer "
                                  f"slots and bookkeeping, {sorted(IGNORED)})")
        array = np.asarray(tensors[name])
        if tuple(array.shape) != expected[name].shape:
            raise CheckpointError(_shape_error(name, expected[name].shape, tuple(array.shape), model))
        state[expected[name].key] = _to_torch(array)
    missing = sorted(set(expected) - set(tensors))
    if missing:
        raise CheckpointError(f"{missing[0]}: missing from the checkpoint ({len(missing)} of the public AdapNet++'s "
                              f"{len(expected)} variables are)")
    unset = [k for k in model.state_dict() if k not in state and not k.endswith(".num_batches_tracked")]
    if unset:
        raise CheckpointError(f"{unset[0]}: no public variable sets this model tensor ({len(unset)} unset)")
    model.load_state_dict(state, strict=False)
    return scope
