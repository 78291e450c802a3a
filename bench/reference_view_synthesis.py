"""A deliberately plain reference of the view-synthesis losses (eqs. 1-4): Python loops over scales and the
4 directed pairs, one :func:`bss.geometry.inverse_warp` per pair (each re-doing its own back-projection), and a
general matrix inverse for the reversed poses. The benchmark times it against
:func:`bss.losses.view_synthesis_terms`, and tests/test_view_synthesis_reference.py checks both agree.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from bss.geometry import inverse_warp, pose_vec2mat, scale_intrinsics
from bss.losses import SnippetTerms, photometric_loss, semantic_consistency_loss, ssim_loss

# (target, source) frame indices of the directed pairs, and which pose-net output gives T_{target->source}:
# (index, inverted?) with poses[:, 0] = T_{t2->t1}, poses[:, 1] = T_{t2->t3}.
PAIRS = (((0, 1), (0, True)), ((1, 0), (0, False)), ((1, 2), (1, False)), ((2, 1), (1, True)))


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
            add("photometric", photometric_loss(images[:, t], warped, valid, mask[:, t]))
            add("ssim", ssim_loss(images[:, t], warped, valid, mask[:, t]))
            if probs is not None:
                add("semantic_consistency",
                    semantic_consistency_loss(probs[:, t], probs[:, src], depth, T, K, mask[:, t]))
    return totals
