"""A deliberately plain reference of the view-synthesis losses (eqs. 1-4), written the way the public code does
it: Python loops over scales and the 4 directed pairs, one :func:`bss.geometry.inverse_warp` per pair (each
re-doing its own back-projection), a general matrix inverse for the reversed poses, and SSIM from five
``avg_pool2d`` calls on a reflection-padded image (monodepth2's SSIM module with the paper's 3x3 box).

The benchmark times it against :func:`bss.losses.view_synthesis_terms`, and
tests/test_view_synthesis_reference.py checks that both agree in value and gradient. Nothing here is shared
with bss.losses beyond the geometry, so a change to the fast path cannot move the reference.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from bss.geometry import inverse_warp, pose_vec2mat, scale_intrinsics
from bss.losses import SSIM_C1, SSIM_C2, SnippetTerms

# (target, source) frame indices of the directed pairs, and which pose-net output gives T_{target->source}:
# (index, inverted?) with poses[:, 0] = T_{t2->t1}, poses[:, 1] = T_{t2->t3}.
PAIRS = (((0, 1), (0, True)), ((1, 0), (0, False)), ((1, 2), (1, False)), ((2, 1), (1, True)))


def _masked_mean(err: torch.Tensor, valid: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """(B, 1, H, W) error -> the batch mean of sum_p V O err / max(|V|, 1)."""
    weight = valid if mask is None else valid * mask
    return ((err * weight).sum(dim=(1, 2, 3)) / valid.sum(dim=(1, 2, 3)).clamp_min(1.0)).mean()


def _ssim(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    pool = lambda t: F.avg_pool2d(F.pad(t, (1, 1, 1, 1), mode="reflect"), 3, 1)  # noqa: E731
    mu_x, mu_y = pool(x), pool(y)
    sigma_x = pool(x * x) - mu_x * mu_x
    sigma_y = pool(y * y) - mu_y * mu_y
    sigma_xy = pool(x * y) - mu_x * mu_y
    num = (2 * mu_x * mu_y + SSIM_C1) * (2 * sigma_xy + SSIM_C2)
    den = (mu_x * mu_x + mu_y * mu_y + SSIM_C1) * (sigma_x + sigma_y + SSIM_C2)
    return num / den


def reference_view_synthesis(batch: SnippetTerms) -> dict[str, torch.Tensor]:
    """Consistency terms summed over depth scales and directed pairs, like view_synthesis_terms.

    Returns:
        {"photometric", "ssim"[, "semantic_consistency"]} -> scalar.
    """
    h, w = batch.images.shape[-2:]
    poses = [pose_vec2mat(batch.poses[:, i]) for i in range(2)]
    totals: dict[str, torch.Tensor] = {}

    def add(name: str, value: torch.Tensor) -> None:
        totals[name] = totals[name] + value if name in totals else value

    for disp, mask in zip(batch.disp, batch.mask):
        hs, ws = disp.shape[-2:]
        K = scale_intrinsics(batch.K, ws / w, hs / h)
        images = F.interpolate(batch.images.flatten(0, 1), size=(hs, ws), mode="area").unflatten(0, (-1, 3))
        probs = None
        for p in batch.probs or []:
            if p.shape[-2:] == (hs, ws):
                probs = p
        for (t, src), (pose_index, inverted) in PAIRS:
            T = torch.linalg.inv(poses[pose_index]) if inverted else poses[pose_index]
            depth = 1.0 / disp[:, t]
            warped, valid = inverse_warp(images[:, src], depth, T, K)
            target = images[:, t]
            add("photometric", _masked_mean((warped - target).abs().mean(dim=1, keepdim=True), valid, mask[:, t]))
            add("ssim", _masked_mean((1 - _ssim(target, warped)).mean(dim=1, keepdim=True), valid, mask[:, t]))
            if probs is not None:
                # Detached geometry and mask: L_sc trains the segmentation network only.
                warped_probs, valid = inverse_warp(probs[:, src], depth.detach(), T.detach(), K)
                error = (warped_probs - probs[:, t]).abs().sum(dim=1, keepdim=True)
                add("semantic_consistency", _masked_mean(error, valid, mask[:, t].detach()))
    return totals
