"""The seven losses of the bootstrapped self-supervised stage (paper §III-C, eqs. 2-8), one small function each:
the definition that the snippet total of bss.losses applies (and re-exports, so `from bss.losses import ...`
is the usual import): :func:`photometric_loss` eq. 2, :func:`ssim_loss` eq. 3 (its SSIM map :func:`ssim`),
:func:`semantic_consistency_loss` eq. 4, :func:`smoothness_loss` eq. 5, :func:`outlier_loss` eq. 6,
:func:`depth_prior_loss` eq. 7, :func:`semantic_prior_loss` eq. 8.

Conventions:
- Means, not sums: every loss averages over pixels (and over colour channels for L_pho / L_SSIM), so a weight
  means the same at every resolution. The consistency losses divide by |V| as in eqs. 2-4:
  ``sum_p V(p) O(p) err(p) / max(|V|, 1)`` per image, then the mean over the batch.
- Softmax vectors are compared with the L1 norm: L_sc and L_S sum |.| over classes, then average over pixels.
- SSIM: 3x3 box window (average pooling), c1 = 0.01^2, c2 = 0.03^2, reflection padding (as monodepth2) so the
  map has the image's size and lines up pixel for pixel with V; the loss is 1 - SSIM (eq. 3, no /2, no clip).
- L_sm acts on mean-normalised *inverse* depth, disp / mean(disp) per image: §III-D says inverse depth is used
  throughout, and the normalisation keeps it scale invariant as eq. 5 intends; image gradients are averaged
  over colour channels.
- L_D compares inverse depth with the teacher's; teacher outputs are always detached.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from bss.geometry import _check, inverse_warp

SSIM_C1 = 0.01**2
SSIM_C2 = 0.03**2
# Floor of O inside log: keeps L_om finite when the mask network saturates at 0.
_MIN_MASK = 1e-6


def _check_like(name: str, t: torch.Tensor, ref: torch.Tensor, ref_name: str) -> None:
    if not isinstance(t, torch.Tensor) or t.shape != ref.shape:
        got = tuple(t.shape) if isinstance(t, torch.Tensor) else type(t).__name__
        raise ValueError(f"{name}: expected the shape of {ref_name} {tuple(ref.shape)}, got {got}")


def _check_pixel_maps(target, warped, valid, mask) -> None:
    _check("target", target, (None, None, None, None), "(B, C, H, W)")
    _check_like("warped", warped, target, "target")
    b, _, h, w = target.shape
    _check("valid", valid, (b, 1, h, w), f"({b}, 1, {h}, {w})")
    if mask is not None:
        _check("mask", mask, (b, 1, h, w), f"({b}, 1, {h}, {w})")


def _masked_mean(err: torch.Tensor, valid: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """``1/|V| sum_{p in V} O(p) err(p)`` per image, then the batch mean; err, valid, mask: (B, 1, H, W)."""
    weighted = err * valid if mask is None else err * valid * mask
    count = valid.sum(dim=(1, 2, 3)).clamp_min(1.0)  # an image with no valid pixel contributes 0
    return (weighted.sum(dim=(1, 2, 3)) / count).mean()


def photometric_loss(
    target: torch.Tensor, warped: torch.Tensor, valid: torch.Tensor, mask: torch.Tensor | None = None
) -> torch.Tensor:
    """L_pho (eq. 2): O-weighted L1 between I_t and the synthesised I_t'(p'), mean over channels and V.

    Args:
        target: (B, C, H, W) I_t.
        warped: (B, C, H, W) I_t' sampled at p' (:func:`bss.geometry.inverse_warp`).
        valid: (B, 1, H, W) V.
        mask: (B, 1, H, W) outlier mask O_t in [0, 1], or None for O = 1.
    Returns:
        scalar.
    """
    _check_pixel_maps(target, warped, valid, mask)
    return _masked_mean((warped - target).abs().mean(dim=1, keepdim=True), valid, mask)


def ssim(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """SSIM map over 3x3 patches (eq. 3's SSIM(p', p)), reflection padding, c1 = 0.01^2, c2 = 0.03^2.

    The paper's formula as written, with the local means, variances and covariance of five 3x3 box filters
    (monodepth2's SSIM with the paper's window); the fused training path computes the same from statistics
    shared between pairs and is tested against this.

    Args:
        x, y: (B, C, H, W) with H, W >= 2, values in [0, 1].
    Returns:
        (B, C, H, W) SSIM per pixel and channel.
    """
    _check("x", x, (None, None, None, None), "(B, C, H, W)")
    _check_like("y", y, x, "x")
    if x.shape[2] < 2 or x.shape[3] < 2:
        raise ValueError(f"x: SSIM's reflection padding needs H, W >= 2, got {tuple(x.shape)}")
    # Hand-written: kornia.metrics.ssim uses an 11x11 Gaussian window; the paper uses a 3x3 box.
    def local_mean(t):
        return F.avg_pool2d(F.pad(t, (1, 1, 1, 1), mode="reflect"), 3, stride=1)

    mu_x, mu_y = local_mean(x), local_mean(y)
    var_x = local_mean(x * x) - mu_x * mu_x
    var_y = local_mean(y * y) - mu_y * mu_y
    cov_xy = local_mean(x * y) - mu_x * mu_y
    return ((2 * mu_x * mu_y + SSIM_C1) * (2 * cov_xy + SSIM_C2)
            / ((mu_x * mu_x + mu_y * mu_y + SSIM_C1) * (var_x + var_y + SSIM_C2)))


def ssim_loss(
    target: torch.Tensor, warped: torch.Tensor, valid: torch.Tensor, mask: torch.Tensor | None = None
) -> torch.Tensor:
    """L_SSIM (eq. 3): O-weighted 1 - SSIM(p', p), mean over channels and V.

    Args:
        target: (B, C, H, W) I_t.
        warped: (B, C, H, W) I_t' sampled at p'.
        valid: (B, 1, H, W) V.
        mask: (B, 1, H, W) O_t, or None for O = 1.
    Returns:
        scalar.
    """
    _check_pixel_maps(target, warped, valid, mask)
    return _masked_mean((1.0 - ssim(target, warped)).mean(dim=1, keepdim=True), valid, mask)


def _semantic_l1(probs_t, warped, valid, mask) -> torch.Tensor:
    return _masked_mean((warped - probs_t).abs().sum(dim=1, keepdim=True), valid, mask)


def semantic_consistency_loss(
    probs_t: torch.Tensor,
    probs_src: torch.Tensor,
    depth_t: torch.Tensor,
    T_t2s: torch.Tensor,
    K: torch.Tensor,
    mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """L_sc (eq. 4): O-weighted L1 between S_t(p) and S_t'(p'), summed over classes, mean over V.

    Depth, pose, intrinsics and mask are detached here, so this loss trains only the segmentation network
    (paper: no gradient from L_sc into the depth and ego-motion networks).

    Args:
        probs_t: (B, C, H, W) softmax of frame t.
        probs_src: (B, C, H, W) softmax of frame t'.
        depth_t: (B, 1, H, W) depth of frame t.
        T_t2s: (B, 4, 4) T_{t->t'}.
        K: (B, 3, 3) intrinsics at this resolution.
        mask: (B, 1, H, W) O_t, or None for O = 1.
    Returns:
        scalar.
    """
    _check("probs_t", probs_t, (None, None, None, None), "(B, C, H, W)")
    _check_like("probs_src", probs_src, probs_t, "probs_t")
    warped, valid = inverse_warp(probs_src, depth_t.detach(), T_t2s.detach(), K.detach())
    mask = None if mask is None else mask.detach()
    _check_pixel_maps(probs_t, warped, valid, mask)
    return _semantic_l1(probs_t, warped, valid, mask)


def smoothness_loss(disp: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """L_sm (eq. 5): edge-aware first-order smoothness of mean-normalised inverse depth, mean over pixels.

    Args:
        disp: (B, 1, H, W) inverse depth (positive).
        image: (B, C, H, W) the frame at the same resolution.
    Returns:
        scalar: mean |dx d| e^{-|dx I|} + mean |dy d| e^{-|dy I|}, d = disp / mean(disp) per image.
    """
    _check("disp", disp, (None, 1, None, None), "(B, 1, H, W)")
    b, _, h, w = disp.shape
    _check("image", image, (b, None, h, w), f"({b}, C, {h}, {w})")
    d = disp / disp.mean(dim=(2, 3), keepdim=True)
    d_dx = (d[..., :, 1:] - d[..., :, :-1]).abs()
    d_dy = (d[..., 1:, :] - d[..., :-1, :]).abs()
    i_dx = (image[..., :, 1:] - image[..., :, :-1]).abs().mean(dim=1, keepdim=True)
    i_dy = (image[..., 1:, :] - image[..., :-1, :]).abs().mean(dim=1, keepdim=True)
    return (d_dx * torch.exp(-i_dx)).mean() + (d_dy * torch.exp(-i_dy)).mean()


def outlier_loss(mask: torch.Tensor) -> torch.Tensor:
    """L_om (eq. 6): -mean log O, cross-entropy of the outlier mask with all-inliers (O floored at 1e-6).

    Args:
        mask: (B, 1, H, W) O in [0, 1].
    Returns:
        scalar.
    """
    _check("mask", mask, (None, 1, None, None), "(B, 1, H, W)")
    return -mask.clamp_min(_MIN_MASK).log().mean()


def depth_prior_loss(disp: torch.Tensor, teacher_disp: torch.Tensor) -> torch.Tensor:
    """L_D (eq. 7): mean |disp - disp_pre| on inverse depth; the teacher is detached.

    Args:
        disp: (B, 1, H, W) inverse depth.
        teacher_disp: (B, 1, H, W) the frozen teacher's inverse depth.
    Returns:
        scalar.
    """
    _check("disp", disp, (None, 1, None, None), "(B, 1, H, W)")
    _check_like("teacher_disp", teacher_disp, disp, "disp")
    return (disp - teacher_disp.detach()).abs().mean()


def semantic_prior_loss(probs: torch.Tensor, teacher_probs: torch.Tensor) -> torch.Tensor:
    """L_S (eq. 8): L1 over the softmax vector (sum over classes), mean over pixels; the teacher is detached.

    Args:
        probs: (B, C, H, W) softmax.
        teacher_probs: (B, C, H, W) the frozen teacher's softmax.
    Returns:
        scalar.
    """
    _check("probs", probs, (None, None, None, None), "(B, C, H, W)")
    _check_like("teacher_probs", teacher_probs, probs, "probs")
    return (probs - teacher_probs.detach()).abs().sum(dim=1).mean()
