"""The view-synthesis losses (eqs. 1-4) the plain way: Python loops over scales and the 4 directed pairs, each
scale's maps upsampled to the input resolution (bss.losses.upsampled) or the frames downsampled to the scale,
each pair one
:func:`bss.geometry.inverse_warp` (eq. 1, re-doing its own back-projection) and one call of each
per-equation loss of bss.losses, :func:`photometric_loss` (eq. 2), :func:`ssim_loss` (eq. 3) and
:func:`semantic_consistency_loss` (eq. 4); a general matrix inverse for the reversed poses.

It is the definition that the fused training path :func:`bss.losses.view_synthesis_terms` (one batched
projection and warp for all scales, shared SSIM statistics) is held to: tests/test_view_synthesis_reference.py
checks that both agree in value and gradient in float64, and the benchmark times one against the other.
Beyond the per-equation functions, the upsampling and the geometry, nothing is shared with the fused path, so a change to it
cannot move the reference.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from bss.geometry import inverse_warp, pose_vec2mat, scale_intrinsics
from bss.losses import SnippetTerms, photometric_loss, semantic_consistency_loss, ssim_loss, upsampled

# (target, source) frame indices of the directed pairs, and which pose-net output gives T_{target->source}:
# (index, inverted?) with poses[:, 0] = T_{t2->t1}, poses[:, 1] = T_{t2->t3}.
PAIRS = (((0, 1), (0, True)), ((1, 0), (0, False)), ((1, 2), (1, False)), ((2, 1), (1, True)))


def reference_view_synthesis(batch: SnippetTerms, at_input_resolution: bool = True) -> dict[str, torch.Tensor]:
    """Consistency terms summed over depth scales and directed pairs, like view_synthesis_terms.

    Returns:
        {"photometric", "ssim"[, "semantic_consistency"]} -> scalar.
    """
    full = tuple(batch.images.shape[-2:])
    poses = [pose_vec2mat(batch.poses[:, i]) for i in range(2)]
    totals: dict[str, torch.Tensor] = {}

    def add(name: str, value: torch.Tensor) -> None:
        totals[name] = totals[name] + value if name in totals else value

    for disp, mask in zip(batch.disp, batch.mask):
        probs = None
        for p in batch.probs or []:
            if p.shape[-2:] == disp.shape[-2:]:
                probs = upsampled(p, full) if at_input_resolution else p
        if at_input_resolution:
            disp, mask, images, K = upsampled(disp, full), upsampled(mask, full), batch.images, batch.K
        else:
            hs, ws = disp.shape[-2:]
            K = scale_intrinsics(batch.K, ws / full[1], hs / full[0])
            images = F.interpolate(batch.images.flatten(0, 1), size=(hs, ws), mode="area").unflatten(0, (-1, 3))
        for (t, src), (pose_index, inverted) in PAIRS:
            T = torch.linalg.inv(poses[pose_index]) if inverted else poses[pose_index]
            depth = 1.0 / disp[:, t]
            warped, valid = inverse_warp(images[:, src], depth, T, K)
            add("photometric", photometric_loss(images[:, t], warped, valid, mask[:, t]))
            add("ssim", ssim_loss(images[:, t], warped, valid, mask[:, t]))
            if probs is not None:  # eq. 4 detaches depth, pose and mask itself
                add("semantic_consistency", semantic_consistency_loss(probs[:, t], probs[:, src], depth, T, K,
                                                                      mask[:, t]))
    return totals
