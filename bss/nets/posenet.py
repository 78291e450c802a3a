"""Ego-motion network: SfMLearner's pose net without its explainability branch (paper §III-A).

SfMLearner (Zhou et al. 2017): the target frame and the source frames stacked on channels (target first),
7 stride-2 conv + ReLU layers (kernels 7, 5, 3, 3, 3, 3, 3; 16, 32, 64, 128, 256, 256, 256 channels), a 1x1
conv to 6 values per source frame, a global spatial mean, and a 0.01 scale on the result. The paper moves
the outlier mask into the depth network, so no mask decoder here.

Initialisation (ours; SfMLearner uses Xavier everywhere): He initialisation for the ReLU encoder and zeros for
the 1x1 prediction conv, so the net starts at exactly zero motion with its features at their full scale. With
Xavier the encoder halves the activations' variance at every ReLU (0.009 rms after conv7 at 64x192, width
0.25), Adam's first steps at the default rate drove every conv7 unit below zero for every input, and each pose
net of the default run then output one constant motion (docs/training.md, "What the pose net learns").
"""
from __future__ import annotations

import torch
from torch import nn

from bss.config import PoseNetConfig
from bss.nets.dispnet import check_image, scale_channels

CHANNELS = (16, 32, 64, 128, 256, 256, 256)
KERNELS = (7, 5, 3, 3, 3, 3, 3)


class PoseNet(nn.Module):
    """6-DoF poses T_{centre->source} from a snippet of T = num_source + 1 frames (paper §III-A, eq. 1's T).

    Args:
        width: channel multiplier (1.0 = SfMLearner's pose net without the mask branch, 1.59M parameters).
        num_source: source frames per snippet; the centre frame (index T // 2) is the target.
        output_scale: factor on the raw outputs (SfMLearner's 0.01 keeps them small at initialisation).

    forward(frames): frames (B, T, 3, H, W) in [0, 1] -> (B, T - 1, 6) = (tx, ty, tz, rx, ry, rz) of
    T_{centre->source} for the sources in snippet order (SfMLearner's Euler convention, see bss.geometry).
    """

    def __init__(self, width: float = PoseNetConfig.width, num_source: int = 2,
                 output_scale: float = PoseNetConfig.output_scale):
        super().__init__()
        if output_scale <= 0:
            raise ValueError(f"output_scale: expected a positive factor, got {output_scale}")
        self.output_scale = output_scale
        if width <= 0:
            raise ValueError(f"width: expected a positive multiplier, got {width}")
        if num_source < 1:
            raise ValueError(f"num_source: expected >= 1, got {num_source}")
        self.width, self.num_source = width, num_source
        layers, cin = [], 3 * (num_source + 1)
        for c, k in zip(CHANNELS, KERNELS):
            cout = scale_channels(c, width)
            layers += [nn.Conv2d(cin, cout, k, stride=2, padding=(k - 1) // 2), nn.ReLU(inplace=True)]
            cin = cout
        self.encoder = nn.Sequential(*layers)
        self.pose_pred = nn.Conv2d(cin, 6 * num_source, 1)
        for m in self.encoder:
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, nonlinearity="relu")
                nn.init.zeros_(m.bias)
        nn.init.zeros_(self.pose_pred.weight)
        nn.init.zeros_(self.pose_pred.bias)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        """Poses of the sources relative to the centre frame; frames (B, T, 3, H, W) -> (B, T - 1, 6)."""
        t = self.num_source + 1
        if frames.dim() != 5 or frames.shape[1] != t or frames.shape[2] != 3:
            raise ValueError(f"frames: expected shape (B, {t}, 3, H, W), got {tuple(frames.shape)}")
        check_image(frames[:, 0], "frames")
        centre = t // 2
        order = [centre] + [i for i in range(t) if i != centre]  # target first, as SfMLearner stacks them
        x = (frames[:, order] - 0.5) / 0.5  # SfMLearner's input normalisation
        x = x.flatten(1, 2)  # (B, 3T, H, W)
        pose = self.pose_pred(self.encoder(x)).float().mean(dim=(2, 3))  # (B, 6 (T-1)), float32 under autocast
        return self.output_scale * pose.view(-1, self.num_source, 6)
