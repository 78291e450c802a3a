"""Overfit one snippet: the self-supervised signal (eqs. 1-3 through BootstrapLoss) must train depth and
ego-motion from scratch on a single rendered driving snippet, or nothing learned downstream can be trusted.

Monocular training fixes translation only up to the depth's scale, so the test checks what a single snippet
determines: the reconstruction error falls well below not warping at all, and the translation of each
neighbour points the true way (forward for the next frame, backward for the previous one) with equal length.
"""
from __future__ import annotations

import numpy as np
import torch

from bss.config import LossWeights
from bss.data.snippets import PreparedSplit, SnippetDataset
from bss.geometry import mat2pose_vec
from bss.nets import build_model
from bss.train.bootstrap import BootstrapLoss

STEPS = 200  # the pose net starts at zero motion (bss.nets.posenet): after 100 steps recon was 0.72x identity's
# 64x192 as the default k profile: at 32x64 a frame moves ~1 px and training collapses to zero motion.
HEIGHT, WIDTH = 64, 192


def test_one_snippet_trains_depth_and_motion_from_scratch(tiny_data, bound):
    data_dir = tiny_data("k", splits={"snippets": 1}, height=HEIGHT, width=WIDTH)
    item = SnippetDataset(data_dir, "snippets")[0]
    batch = {"images": item["images"][None], "K": item["K"][None]}
    poses = PreparedSplit(data_dir, "snippets")[0].poses.astype(np.float64)  # camera-to-world
    true = mat2pose_vec(torch.tensor(np.stack([np.linalg.inv(poses[i]) @ poses[1] for i in (0, 2)]),
                                     dtype=torch.float32))[:, :3]  # T_{c->c-1}, T_{c->c+1} translations
    torch.manual_seed(0)
    nets = {"depth": build_model("dispnet", width=0.125), "pose": build_model("posenet", width=0.125,
                                                                               output_scale=5.0)}
    weights = LossWeights(photometric=1.0, ssim=0.15, semantic_consistency=0.0, smoothness=0.01, outlier=0.5,
                          depth_prior=0.0, semantic_prior=0.0)
    loss = BootstrapLoss(weights, at_input_resolution=False)  # from scratch, as the selfsup stage trains
    optimizer = torch.optim.Adam([p for net in nets.values() for p in net.parameters()], lr=1e-3)
    for _ in range(STEPS):
        total, terms = loss(nets, batch)
        optimizer.zero_grad()
        total.backward()
        optimizer.step()
    with torch.no_grad():
        _, terms = loss(nets, batch)
        learned = nets["pose"](batch["images"])[0, :, :3]
    bound("recon_error", terms["recon_error"], 0.75 * terms["recon_identity"], terms)
    cosine = torch.nn.functional.cosine_similarity(learned, true, dim=1)
    bound("1 - direction cosine", (1 - cosine).max(), 0.05, (learned, true))
    lengths = learned.norm(dim=1)
    # the two neighbours are one step away each
    bound("0.8 x longest / shortest step", 0.8 * lengths.max() / lengths.min(), 1.0, lengths)
