"""Ego-motion: absolute trajectory error on short snippets, as SfMLearner's kitti_eval computes it (Table IV).

Per snippet of L frames (L = params evaluate.ate_snippet, 5 as SfMLearner): both trajectories are taken
relative to the snippet's first camera; the first predicted position is aligned to the ground truth's,
one least-squares scale s = sum(gt * pred) / sum(pred^2) is fitted, and the error is
sqrt(sum ||s * pred - gt||^2) / L (divided by L, not a true RMSE, as SfMLearner does). Mean and std over all
snippets (one starting at every frame) are reported.

Our PoseNet sees 3 frames: (B, 3, 3, H, W) -> (B, 2, 6) = T_{c->c-1}, T_{c->c+1} for the centre c. An
L-frame trajectory is built by CHAINING the windows (0,1,2), (2,3,4), ...: T_{c->0} = T_{c-1->0} T_{c->c-1}
and T_{c+1->0} = T_{c->0} T_{c->c+1}^-1. SfMLearner's own net sees all 5 frames at once, so our numbers
include the drift of the chain; the comparison in Table IV is stated with this caveat.

Relative pose errors (a diagnostic, not in the paper) score each 3-frame window's two outputs T_{c->c-1},
T_{c->c+1} against the truth on labelled snippets: the rotation error is the angle of R_pred^T R_true, the
translation error the angle between the two translation directions (scale-free, as monocular motion is).
ATE aligns a scale per snippet and sees translation only, so a net that outputs one constant forward step
scores near constant velocity there; these errors show whether it reads each snippet's own motion.
"""
from __future__ import annotations

from typing import Callable, Mapping, Sequence

import numpy as np
import torch

from bss.geometry import pose_vec2mat


def compute_ate(gt_xyz: np.ndarray, pred_xyz: np.ndarray) -> float:
    """SfMLearner's compute_ate: first-frame alignment, one LS scale, sqrt(sum sq err) / N.

    gt_xyz, pred_xyz: (N, 3) camera positions of one snippet.
    """
    gt_xyz, pred_xyz = np.asarray(gt_xyz, np.float64), np.asarray(pred_xyz, np.float64)
    if gt_xyz.ndim != 2 or gt_xyz.shape[1] != 3 or pred_xyz.shape != gt_xyz.shape:
        raise ValueError(f"gt_xyz and pred_xyz must both be (N, 3); got {gt_xyz.shape} and {pred_xyz.shape}")
    pred_xyz = pred_xyz + (gt_xyz[0] - pred_xyz[0])
    # The scale acts about the origin, where both trajectories start (relative_to_first), as in SfMLearner;
    # an all-zero prediction gets scale 0 (error = |gt| / N) instead of SfMLearner's NaN.
    denom = np.sum(pred_xyz ** 2)
    scale = np.sum(gt_xyz * pred_xyz) / denom if denom > 0 else 0.0
    error = pred_xyz * scale - gt_xyz
    return float(np.sqrt(np.sum(error ** 2)) / gt_xyz.shape[0])


def relative_to_first(cam_to_world: np.ndarray) -> np.ndarray:
    """Camera-to-world poses (N, 4, 4) -> T_{i->0} (N, 4, 4), each camera in the first camera's frame."""
    cam_to_world = np.asarray(cam_to_world, np.float64)
    if cam_to_world.ndim != 3 or cam_to_world.shape[1:] != (4, 4):
        raise ValueError(f"cam_to_world must be (N, 4, 4); got {cam_to_world.shape}")
    relative = np.linalg.inv(cam_to_world[0])[None] @ cam_to_world
    # The first is the identity by definition; inv(C0) @ C0 leaves ~1e-15 in its position, which compute_ate
    # would then fit a scale to for an all-zero prediction (zero motion).
    relative[0] = np.eye(4)
    return relative


def chain_windows(window_poses: torch.Tensor) -> torch.Tensor:
    """Chain K 3-frame windows (stride 2) into a (2K+1)-frame trajectory T_{i->0}.

    window_poses: (B, K, 2, 4, 4), window k centred at frame 2k+1: [T_{c->c-1}, T_{c->c+1}].
    Returns (B, 2K+1, 4, 4) with T_{0->0} = I.
    """
    if window_poses.dim() != 5 or window_poses.shape[2:] != (2, 4, 4):
        raise ValueError(f"window_poses must be (B, K, 2, 4, 4); got {tuple(window_poses.shape)}")
    batch, windows = window_poses.shape[:2]
    eye = torch.eye(4, dtype=window_poses.dtype, device=window_poses.device).expand(batch, 4, 4)
    out = [eye]
    for k in range(windows):
        to_prev, to_next = window_poses[:, k, 0], window_poses[:, k, 1]
        centre = out[-1] @ to_prev  # T_{c->0} = T_{c-1->0} T_{c->c-1}
        out += [centre, centre @ torch.linalg.inv(to_next)]  # T_{c+1->0} = T_{c->0} T_{c+1->c}
    return torch.stack(out, dim=1)


def predict_windows(pose_nets: Mapping[str, torch.nn.Module], load_frame: Callable[[int], np.ndarray],
                    num_frames: int, device: torch.device, batch_size: int = 16) -> dict[str, torch.Tensor]:
    """Each pose net's output for every 3-frame window (i, i+1, i+2) of a sequence, as matrices.

    load_frame(i) -> (H, W, 3) uint8, called once per frame (frames are shared by all nets and windows).
    Returns {name: (num_frames - 2, 2, 4, 4) float64 on the CPU}.
    """
    if num_frames < 3:
        raise ValueError(f"a sequence needs at least 3 frames for a pose window; got {num_frames}")
    results: dict[str, list[torch.Tensor]] = {name: [] for name in pose_nets}
    frames: dict[int, torch.Tensor] = {}
    for start in range(0, num_frames - 2, batch_size):
        stop = min(start + batch_size, num_frames - 2)
        for i in range(start, stop + 2):
            if i not in frames:
                frames[i] = torch.from_numpy(np.ascontiguousarray(load_frame(i))).permute(2, 0, 1).float() / 255.0
        batch = torch.stack([torch.stack([frames[i + j] for j in range(3)]) for i in range(start, stop)]).to(device)
        for name, net in pose_nets.items():
            vec = net(batch)  # (B, 2, 6) T_{c->c-1}, T_{c->c+1}
            results[name].append(pose_vec2mat(vec.reshape(-1, 6)).reshape(-1, 2, 4, 4).double().cpu())
        for i in [i for i in frames if i < stop]:  # keep only the frames the next batch still needs
            del frames[i]
    return {name: torch.cat(parts) for name, parts in results.items()}


def sequence_ate(windows: torch.Tensor, cam_to_world: np.ndarray, snippet: int = 5) -> np.ndarray:
    """ATE of every ``snippet``-frame snippet of a sequence (one starting at each frame).

    windows: (N-2, 2, 4, 4) from predict_windows; cam_to_world: (N, 4, 4) ground truth. Returns (N-snippet+1,).
    """
    if snippet < 3 or snippet % 2 == 0:
        raise ValueError(f"snippet must be odd and >= 3 (chained 3-frame windows); got {snippet}")
    num = cam_to_world.shape[0]
    if windows.shape[0] != num - 2:
        raise ValueError(f"windows must hold N-2 = {num - 2} windows for N = {num} poses; got {windows.shape[0]}")
    if num < snippet:
        raise ValueError(f"sequence has {num} frames, fewer than one {snippet}-frame snippet")
    k = (snippet - 1) // 2
    starts = np.arange(num - snippet + 1)
    chained = chain_windows(torch.stack([windows[starts + 2 * j] for j in range(k)], dim=1)).numpy()
    errors = [compute_ate(relative_to_first(cam_to_world[s:s + snippet])[:, :3, 3], chained[n, :, :3, 3])
              for n, s in enumerate(starts)]
    return np.asarray(errors)


def rotation_angle_deg(rotation: torch.Tensor) -> torch.Tensor:
    """Angle of rotation matrices (..., 3, 3) in degrees, from the trace: cos a = (tr R - 1) / 2."""
    cos = (rotation.diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0) / 2.0
    return torch.rad2deg(torch.arccos(cos.clamp(-1.0, 1.0)))


def rotation_spread_deg(rotations: torch.Tensor) -> float:
    """How much a pose net's rotations vary over snippets: the RMS angle, in degrees, between each rotation and
    the mean rotation of its column (the chordal L2 mean: the mean matrix projected onto SO(3) by SVD).

    rotations: (N, P, 3, 3), N snippets x P transforms each (e.g. T_{c->c-1}, T_{c->c+1}); each of the P
    columns has its own mean. A net whose output does not depend on its input has spread 0.
    """
    if rotations.dim() != 4 or rotations.shape[2:] != (3, 3):
        raise ValueError(f"rotations must be (N, P, 3, 3); got {tuple(rotations.shape)}")
    r = rotations.double()
    u, _, vh = torch.linalg.svd(r.mean(dim=0))  # (P, 3, 3) each
    fix = torch.ones(r.shape[1], 3, dtype=r.dtype)
    fix[:, 2] = torch.linalg.det(u @ vh)  # a proper rotation, not a reflection
    mean = u @ torch.diag_embed(fix) @ vh
    angles = rotation_angle_deg(mean.transpose(1, 2).unsqueeze(0) @ r)  # (N, P)
    return float(angles.pow(2).mean().sqrt())


def relative_pose_errors(pred: torch.Tensor, true: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-transform rotation error and translation-direction error, both in degrees.

    pred, true: (N, 4, 4) rigid transforms. Returns (rotation (N,), direction (N,)); direction is NaN where
    either translation is zero (no direction), e.g. for the zero-motion baseline.
    """
    if pred.dim() != 3 or pred.shape[1:] != (4, 4) or true.shape != pred.shape:
        raise ValueError(f"pred and true must both be (N, 4, 4); got {tuple(pred.shape)} and {tuple(true.shape)}")
    pred, true = pred.double(), true.double()
    rotation = rotation_angle_deg(pred[:, :3, :3].transpose(1, 2) @ true[:, :3, :3])
    t_pred, t_true = pred[:, :3, 3], true[:, :3, 3]
    norms = t_pred.norm(dim=1) * t_true.norm(dim=1)
    cos = (t_pred * t_true).sum(dim=1) / norms.clamp_min(1e-300)
    direction = torch.where(norms > 0, torch.rad2deg(torch.arccos(cos.clamp(-1.0, 1.0))), torch.nan)
    return rotation, direction


def summarize(errors: Sequence[float]) -> dict[str, float]:
    """Mean and (population) std over snippets, as SfMLearner's eval_pose prints them."""
    errors = np.asarray(errors, np.float64)
    return {"mean": float(errors.mean()), "std": float(errors.std()), "n": int(errors.size)}
