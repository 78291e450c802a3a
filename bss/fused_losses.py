"""The fused CPU kernels of L_pho, L_SSIM (eqs. 2-3) and L_sc (eq. 4) over the warps of a snippet batch:
bss/csrc/pixel_losses.cpp, built on first use with torch's C++ extension loader, each behind a
torch.autograd.Function.

:func:`photometric_ssim` and :func:`semantic_consistency` are what bss.losses calls; each falls back to the torch
equations (the same maths, passed in by the caller) on CUDA, where the extension cannot be built (no C++ compiler:
one warning line says so), or when BSS_FUSED_LOSSES=0.
:func:`pixel_loss_path` names the path a run used, for its config.json.
"""
from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import sys
import warnings
from pathlib import Path
from typing import Callable

import torch

SOURCE = Path(__file__).parent / "csrc" / "pixel_losses.cpp"
ENV_SWITCH = "BSS_FUSED_LOSSES"  # "0" turns the kernel off (timing against the torch path, debugging)
# No -march and no FMA contraction: the same bits on every x86-64 CPU (docs/training.md, "What is the same on every
# CPU"; -O3's vectorisation reorders no addition); OpenMP for ATen's parallel_for.
_CFLAGS = ["-O3", "-ffp-contract=off", "-fopenmp"]
_state: dict[str, object] = {}


def _extension():
    """The built module, or None (and one warning) if it cannot be built here; built once per machine.

    The build lives in torch's extension cache (TORCH_EXTENSIONS_DIR, else ~/.cache/torch_extensions) under a
    name made of the digest of the source, the flags and the torch it compiles against, from a copy of the
    source there: a project in another folder (a clone, `dvc exp run --temp`, the end-to-end test) finds the
    same build instead of rebuilding it (torch rebuilds when a source's path or its own include paths change,
    so alternating between two folders or two virtual environments rebuilt it every time). The build runs the
    environment's own ninja (:func:`_ninja_folder`), whichever a caller's PATH finds first.
    """
    if "module" not in _state:
        try:
            from torch.utils.cpp_extension import get_default_build_root, load

            code = SOURCE.read_bytes()
            ninja = _ninja_folder()
            # the torch it compiles against is part of the build: each virtual environment keeps its own
            key = code + " ".join([*_CFLAGS, torch.__version__, str(Path(torch.__file__).parent), ninja]).encode()
            name = f"bss_pixel_losses_{hashlib.sha256(key).hexdigest()[:16]}"
            build = Path(os.environ.get("TORCH_EXTENSIONS_DIR") or get_default_build_root()) / name  # as torch
            build.mkdir(parents=True, exist_ok=True)
            source = build / SOURCE.name
            if not source.is_file() or source.read_bytes() != code:  # atomic: DDP ranks may load at once
                partial = source.with_name(f"{source.name}.{os.getpid()}.partial")
                partial.write_bytes(code)
                os.replace(partial, source)
            with _first_on_path(ninja):
                _state["module"] = load(name=name, sources=[str(source)], extra_cflags=_CFLAGS,
                                        extra_ldflags=["-fopenmp"], build_directory=str(build), verbose=False)
        except Exception as error:  # no compiler, no ninja, a read-only cache: the torch path still trains
            _state["module"] = None
            warnings.warn(f"bss: the fused loss kernel {SOURCE.name} could not be built ({type(error).__name__}: "
                          f"{str(error).splitlines()[0] if str(error) else ''}); using the torch path", stacklevel=3)
    return _state["module"]


def _ninja_folder() -> str:
    """The folder of the ninja that builds the kernel: the one installed beside this interpreter (requirements.txt
    pins it), else the first on PATH. Ninja versions hash a build's commands differently (1.11 and 1.13 do), so
    processes started with and without the environment's bin/ on PATH rebuilt the same build in turn."""
    beside = Path(sys.executable).parent
    if (beside / "ninja").is_file():
        return str(beside)
    found = shutil.which("ninja")
    return str(Path(found).parent) if found else ""


@contextlib.contextmanager
def _first_on_path(folder: str):
    """PATH with `folder` first while the block runs (torch's loader calls `ninja` by name)."""
    saved = os.environ.get("PATH")
    if folder:
        os.environ["PATH"] = os.pathsep.join([folder, saved] if saved else [folder])
    try:
        yield
    finally:
        if saved is None:
            os.environ.pop("PATH", None)
        else:
            os.environ["PATH"] = saved


def enabled(device: torch.device) -> bool:
    """Whether the fused kernel runs for tensors on `device` (CPU, not switched off, built)."""
    return device.type == "cpu" and os.environ.get(ENV_SWITCH, "1") != "0" and _extension() is not None


def pixel_loss_path(device: torch.device | str) -> str:
    """'fused C++ kernel' or 'torch', as :func:`photometric_ssim` will run on `device`."""
    return "fused C++ kernel (bss/csrc/pixel_losses.cpp)" if enabled(torch.device(device)) else "torch"


class _PhotometricSSIM(torch.autograd.Function):
    """(warped, target, weight, inv_count, scale) -> (L_pho, L_SSIM); the kernel returns each loss's gradients with
    the losses, and backward combines them with the incoming gradients (both losses are linear in their weights)."""

    @staticmethod
    def forward(ctx, warped, target, weight, inv_count, scale):
        need_grad = ctx.needs_input_grad[0] or ctx.needs_input_grad[2]
        out = _extension().photometric_ssim(warped.contiguous(), target.contiguous(), weight.contiguous(),
                                            inv_count.contiguous(), float(scale), bool(need_grad))
        ctx.save_for_backward(*out[1:])
        return out[0][0], out[0][1]

    @staticmethod
    def backward(ctx, grad_pho, grad_ssim):
        pho_y, ssim_y, pho_w, ssim_w = ctx.saved_tensors
        grad_warped = torch.add(pho_y * grad_pho, ssim_y, alpha=float(grad_ssim)) if ctx.needs_input_grad[0] else None
        grad_weight = torch.add(pho_w * grad_pho, ssim_w, alpha=float(grad_ssim)) if ctx.needs_input_grad[2] else None
        return grad_warped, None, grad_weight, None, None


def photometric_ssim(warped: torch.Tensor, target: torch.Tensor, weight: torch.Tensor, inv_count: torch.Tensor,
                     scale: float, torch_path: Callable[..., tuple[torch.Tensor, torch.Tensor]]
                     ) -> tuple[torch.Tensor, torch.Tensor]:
    """sum over pairs p, scales s and pixels of weight * inv_count * scale * (mean over channels of |y - x|, and
    of 1 - SSIM(x, y)), y the warps and x their target.

    Args:
        warped: (P, C, S, H, W) S warps of each pair's source frame.
        target: (P, C, H, W) each pair's target frame (no gradient).
        weight: (P, S, H, W) O * V.
        inv_count: (P, S) 1 / max(|V|, 1) (no gradient).
        scale: factor on both sums (1 / batch size).
        torch_path: the same computation in torch ops, called with the same arguments where the kernel does not run.
    Returns:
        (L_pho, L_SSIM) scalars.
    """
    if not enabled(warped.device) or target.requires_grad or inv_count.requires_grad:
        return torch_path(warped, target, weight, inv_count, scale)
    return _PhotometricSSIM.apply(warped, target, weight, inv_count, scale)


class _SemanticConsistency(torch.autograd.Function):
    """(coords, weight, inv_count, scale, target_frames, source_frames, *probs) -> L_sc; the kernel returns the
    gradient in the probs with the loss, and backward scales it."""

    @staticmethod
    def forward(ctx, coords, weight, inv_count, scale, target_frames, source_frames, *probs):
        need_grad = any(ctx.needs_input_grad[6:])
        out = _extension().semantic_consistency([p.contiguous() for p in probs], coords.contiguous(),
                                                weight.contiguous(), inv_count.contiguous(), float(scale),
                                                list(target_frames), list(source_frames), bool(need_grad))
        ctx.save_for_backward(*out[1:])
        return out[0]

    @staticmethod
    def backward(ctx, grad_loss):
        return (None,) * 6 + tuple(g * grad_loss for g in ctx.saved_tensors)


def semantic_consistency(probs: list[torch.Tensor], coords: torch.Tensor, weight: torch.Tensor,
                         inv_count: torch.Tensor, scale: float, target_frames: tuple[int, ...],
                         source_frames: tuple[int, ...], torch_path: Callable[..., torch.Tensor]) -> torch.Tensor:
    """sum over pairs q, scales s and pixels of weight * inv_count * scale * sum over classes of
    |P_source(p') - P_target(p)|, P_source sampled bilinearly at `coords` (zeros outside the frame), each P first
    upsampled bilinearly to the coordinates' (H, W) where it is smaller (bss.losses.upsampled).

    Args:
        probs: S tensors (B, F, C, Hs, Ws), Hs <= H and Ws <= W, the softmax of every frame at each scale (the only
            inputs with a gradient).
        coords: (B*Q, S, H, W, 2) pixel coordinates (x, y) in each pair's source frame (no gradient).
        weight: (B*Q, S, H, W) O * V (no gradient); inv_count: (B*Q, S) 1 / max(|V|, 1).
        scale: factor on the sum (1 / batch size).
        target_frames, source_frames: the frame of each of the Q pairs.
        torch_path: the same computation in torch ops, called with the same arguments where the kernel does not run.
    Returns:
        scalar L_sc.
    """
    if not enabled(coords.device) or any(t.requires_grad for t in (coords, weight, inv_count)):
        return torch_path(probs, coords, weight, inv_count, scale, target_frames, source_frames)
    return _SemanticConsistency.apply(coords, weight, inv_count, scale, tuple(target_frames), tuple(source_frames),
                                      *probs)
