"""Trivial predictors evaluated beside every learned model, so that a reader sees whether a network learned.

They stand in for the networks in the same evaluation code (same call signatures as DispNet and the pose
net), so their numbers go through exactly the protocol the learned ones do:
- ConstantDepth: the same depth at every pixel. Under the Eigen protocol's per-image median scaling this is
  the prediction "every pixel at the image's median ground-truth depth" (Table III's floor).
- ZeroMotion: the camera never moves (Table IV: the ATE of the ground-truth motion itself).
- ConstantVelocity: the camera moves straight ahead by the same step every frame. ATE aligns one scale per
  snippet, so the step's length does not matter, only that it is constant and forward (+z, the optical axis).
"""
from __future__ import annotations

from typing import NamedTuple

import torch
from torch import nn


class _Disparities(NamedTuple):
    disps: list[torch.Tensor]


class ConstantDepth(nn.Module):
    """images (B, 3, H, W) -> .disps = [(B, 1, H, W) ones]: inverse depth 1 everywhere, as DispNet's output."""

    def forward(self, images: torch.Tensor) -> _Disparities:
        return _Disparities([images.new_ones(images.shape[0], 1, *images.shape[-2:])])


class ZeroMotion(nn.Module):
    """frames (B, 3, 3, H, W) -> (B, 2, 6) zeros: T_{c->c-1} = T_{c->c+1} = identity."""

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return frames.new_zeros(frames.shape[0], 2, 6)


class ConstantVelocity(nn.Module):
    """frames (B, 3, 3, H, W) -> (B, 2, 6): one unit step along the optical axis per frame.

    A point p in the centre camera's frame is p - (0, 0, 1) in the next camera's frame (moved 1 ahead) and
    p + (0, 0, 1) in the previous one's: T_{c->c-1} translates by +z, T_{c->c+1} by -z, no rotation.
    """

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        poses = frames.new_zeros(frames.shape[0], 2, 6)
        poses[:, 0, 2], poses[:, 1, 2] = 1.0, -1.0
        return poses
