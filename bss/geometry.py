"""Camera geometry of view synthesis (paper §III-C, eq. 1): SE(3) from 6-DoF vectors, back-projection,
projection, bilinear inverse warp with its valid mask V, and intrinsics per pyramid level.

Conventions (used by every function here):
- Pose vectors follow SfMLearner: ``vec = (tx, ty, tz, rx, ry, rz)``, Euler angles in radians,
  ``R = Rx(rx) @ Ry(ry) @ Rz(rz)``, ``T = [[R, t], [0, 1]]`` (rotation first, then translation), and
  ``T_{t->t'}`` maps a point from camera t's frame into camera t''s frame.
- Pixel coordinates ``(x, y)``: x indexes columns, y rows, and integer values are pixel *centres* (the
  OpenCV/kornia convention). Sampling is ``grid_sample(..., align_corners=True)`` on coordinates normalised
  by kornia's ``normalize_pixel_coordinates``, which is that same convention.
- Valid mask V (paper: "pixels projected within the image borders of frame t'"): a target pixel is valid when
  its projection lies in front of the source camera (z > ``MIN_DEPTH``) and inside the closed rectangle
  ``0 <= x' <= W-1, 0 <= y' <= H-1`` spanned by the source's pixel centres (widened by ``BORDER_TOL`` = 1e-3
  px so float32 rounding of a projection that lands exactly on the border does not flicker), i.e. every
  bilinear neighbour with a noticeable weight is a real pixel. Unlike vid2depth's ``x0 >= 0, x0+1 <= W-1``
  it keeps the last row and column, so the identity warp is valid everywhere.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from kornia.geometry import create_meshgrid
from kornia.geometry.conversions import normalize_pixel_coordinates
from kornia.geometry.linalg import inverse_transformation

__all__ = [
    "MIN_DEPTH",
    "BORDER_TOL",
    "pose_vec2mat",
    "mat2pose_vec",
    "invert_pose",
    "backproject",
    "project",
    "transfer",
    "bilinear_sample",
    "valid_mask",
    "inverse_warp",
    "scale_intrinsics",
    "intrinsics_pyramid",
]

# Points closer than this to (or behind) the source camera's image plane are not visible there: they get
# no valid projection. SfMLearner clamps z at the same value.
MIN_DEPTH = 1e-3
# Slack of V's rectangle, in pixels: absorbs float32 rounding (a border pixel of the identity warp lands at
# -1e-7 or W-1+1e-7); sampling there puts at most 1e-3 of the weight on zero padding.
BORDER_TOL = 1e-3
# Pixel coordinate given to points behind the camera: far outside any frame, so V is 0 and sampling reads 0.
_OUTSIDE = -1.0e4


def _check(name: str, t: torch.Tensor, shape: tuple, expected: str) -> None:
    """Raise ValueError unless ``t`` is a tensor whose shape matches ``shape`` (None = any size)."""
    if not isinstance(t, torch.Tensor):
        raise ValueError(f"{name}: expected a tensor of shape {expected}, got {type(t).__name__}")
    if t.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, t.shape)):
        raise ValueError(f"{name}: expected shape {expected}, got {tuple(t.shape)}")


def _check_batch(name: str, t: torch.Tensor, batch: int) -> None:
    if t.shape[0] != batch:
        raise ValueError(f"{name}: expected batch size {batch}, got {t.shape[0]}")


def _euler_xyz_to_matrix(angles: torch.Tensor) -> torch.Tensor:
    # Hand-written: kornia's Euler helpers compose Rz @ Ry @ Rx (roll-pitch-yaw); SfMLearner uses Rx @ Ry @ Rz.
    cx, cy, cz = torch.cos(angles).unbind(-1)
    sx, sy, sz = torch.sin(angles).unbind(-1)
    # Entries of Rx @ Ry @ Rz, multiplied out.
    rows = (
        cy * cz, -cy * sz, sy,
        cx * sz + sx * sy * cz, cx * cz - sx * sy * sz, -sx * cy,
        sx * sz - cx * sy * cz, sx * cz + cx * sy * sz, cx * cy,
    )
    return torch.stack(rows, dim=-1).unflatten(-1, (3, 3))


def pose_vec2mat(vec: torch.Tensor) -> torch.Tensor:
    """6-DoF vector -> SE(3) matrix, SfMLearner convention (module docstring).

    Args:
        vec: (B, 6) = (tx, ty, tz, rx, ry, rz), angles in radians.
    Returns:
        (B, 4, 4) rigid transform [Rx @ Ry @ Rz | t].
    """
    _check("vec", vec, (None, 6), "(B, 6)")
    rot = _euler_xyz_to_matrix(vec[:, 3:])
    top = torch.cat([rot, vec[:, :3, None]], dim=2)  # (B, 3, 4)
    bottom = torch.zeros_like(top[:, :1])
    bottom[:, :, 3] = 1.0
    return torch.cat([top, bottom], dim=1)


def mat2pose_vec(mat: torch.Tensor) -> torch.Tensor:
    """SE(3) matrix -> 6-DoF vector, the inverse of :func:`pose_vec2mat` for |ry| < pi/2.

    Args:
        mat: (B, 4, 4) rigid transform.
    Returns:
        (B, 6) = (tx, ty, tz, rx, ry, rz).
    """
    _check("mat", mat, (None, 4, 4), "(B, 4, 4)")
    r = mat[:, :3, :3]
    # From R = Rx @ Ry @ Rz: R02 = sin(ry), R12 = -sin(rx)cos(ry), R22 = cos(rx)cos(ry), R01 = -cos(ry)sin(rz).
    ry = torch.atan2(r[:, 0, 2], torch.sqrt(r[:, 0, 0] ** 2 + r[:, 0, 1] ** 2))
    rx = torch.atan2(-r[:, 1, 2], r[:, 2, 2])
    rz = torch.atan2(-r[:, 0, 1], r[:, 0, 0])
    return torch.cat([mat[:, :3, 3], torch.stack([rx, ry, rz], dim=1)], dim=1)


def invert_pose(mat: torch.Tensor) -> torch.Tensor:
    """Inverse of a rigid transform, ``T_{t'->t} = T_{t->t'}^-1`` in closed form ([R^T | -R^T t]).

    Args:
        mat: (B, 4, 4) rigid transform.
    Returns:
        (B, 4, 4).
    """
    _check("mat", mat, (None, 4, 4), "(B, 4, 4)")
    return inverse_transformation(mat)


def backproject(depth: torch.Tensor, K_inv: torch.Tensor) -> torch.Tensor:
    """Lift every pixel to a 3-D point in its camera's frame, ``D(p) K^-1 p`` (the right half of eq. 1).

    Args:
        depth: (B, 1, H, W) depth (not inverse depth).
        K_inv: (B, 3, 3) inverse intrinsics at this resolution.
    Returns:
        (B, 3, H, W) camera-frame points (x, y, z) with z = depth.
    """
    _check("depth", depth, (None, 1, None, None), "(B, 1, H, W)")
    _check("K_inv", K_inv, (None, 3, 3), "(B, 3, 3)")
    _check_batch("K_inv", K_inv, depth.shape[0])
    b, _, h, w = depth.shape
    # Hand-written instead of kornia's depth_to_3d: that one inverts K itself on every call, while here the
    # caller computes K^-1 once per scale and reuses it for every frame and pair.
    grid = create_meshgrid(h, w, normalized_coordinates=False, device=depth.device, dtype=depth.dtype)
    pix = torch.cat([grid.reshape(1, h * w, 2), grid.new_ones(1, h * w, 1)], dim=2).transpose(1, 2)  # (1,3,HW)
    rays = K_inv @ pix  # (B, 3, HW)
    return (rays * depth.reshape(b, 1, h * w)).reshape(b, 3, h, w)


def project(points: torch.Tensor, K: torch.Tensor, T: torch.Tensor) -> torch.Tensor:
    """Pixel coordinates in camera t' of points given in camera t: ``p' ~ K T_{t->t'} X`` (eq. 1).

    Points that land behind the source camera (z <= MIN_DEPTH) get coordinates far outside the frame, so
    :func:`valid_mask` rejects them and sampling reads zeros; no gradient flows from them.

    Args:
        points: (B, 3, H, W) points in camera t (from :func:`backproject`).
        K: (B, 3, 3) intrinsics of camera t' at this resolution.
        T: (B, 4, 4) T_{t->t'}.
    Returns:
        (B, H, W, 2) pixel coordinates (x, y) in frame t'.
    """
    _check("points", points, (None, 3, None, None), "(B, 3, H, W)")
    _check("K", K, (None, 3, 3), "(B, 3, 3)")
    _check("T", T, (None, 4, 4), "(B, 4, 4)")
    b, _, h, w = points.shape
    _check_batch("K", K, b)
    _check_batch("T", T, b)
    # Hand-written instead of kornia's transform_points + project_points: folding K into [R|t] gives one
    # batched (3x3)@(3xHW) matmul on channel-first points, with no permutes of the point cloud.
    rot = K @ T[:, :3, :3]
    trans = K @ T[:, :3, 3:]
    cam = rot @ points.reshape(b, 3, h * w) + trans  # (B, 3, HW)
    z = cam[:, 2:3]
    xy = cam[:, :2] / z.clamp_min(MIN_DEPTH)  # clamp keeps the rejected branch finite (no NaN gradients)
    xy = torch.where(z > MIN_DEPTH, xy, torch.full_like(xy, _OUTSIDE))
    return xy.reshape(b, 2, h, w).permute(0, 2, 3, 1).contiguous()  # grid_sample reads (x, y) pairs


def transfer(depth: torch.Tensor, K: torch.Tensor, T: torch.Tensor) -> torch.Tensor:
    """Pixel coordinates in camera t' of every pixel of camera t, for S depth maps of the same camera pair at once:
    ``p' ~ K T_{t->t'} D(p) K^-1 p = D(p) (K R K^-1 p) + K t`` (eq. 1, the same as :func:`project` of
    :func:`backproject`).

    The depth-free part ``K R K^-1 p`` is one small matmul per camera pair, so each depth map costs three
    multiply-adds per pixel and no point cloud is materialised: the fused losses transfer every scale's depth
    of a pair this way. Points behind the source camera are handled as in :func:`project`.

    Args:
        depth: (B, S, H, W) S depth maps (not inverse depth) of camera t.
        K: (B, 3, 3) intrinsics of both cameras at (H, W).
        T: (B, 4, 4) T_{t->t'}.
    Returns:
        (B, S, H, W, 2) pixel coordinates (x, y) in frame t'.
    """
    _check("depth", depth, (None, None, None, None), "(B, S, H, W)")
    _check("K", K, (None, 3, 3), "(B, 3, 3)")
    _check("T", T, (None, 4, 4), "(B, 4, 4)")
    b, s, h, w = depth.shape
    _check_batch("K", K, b)
    _check_batch("T", T, b)
    grid = create_meshgrid(h, w, normalized_coordinates=False, device=depth.device, dtype=depth.dtype)
    pix = torch.cat([grid.reshape(1, h * w, 2), grid.new_ones(1, h * w, 1)], dim=2).transpose(1, 2)  # (1,3,HW)
    k_inv = torch.linalg.inv_ex(K).inverse  # inv_ex: no host sync for an error check
    # One (B, S, HW) tensor per coordinate, not a stacked (B, S, 3, HW): slicing a stacked tensor costs a
    # zero-filled full-size gradient per slice in the backward pass.
    rx, ry, rz = (K @ T[:, :3, :3] @ k_inv @ pix).unsqueeze(1).unbind(2)  # (B, 1, HW) each
    tx, ty, tz = (K @ T[:, :3, 3:]).unsqueeze(1).unbind(2)  # (B, 1, 1) each
    d = depth.reshape(b, s, h * w)
    z = d * rz + tz
    z_safe = z.clamp_min(MIN_DEPTH)  # keeps the rejected branch finite (no NaN gradients)
    in_front = z > MIN_DEPTH
    x = torch.where(in_front, (d * rx + tx) / z_safe, _OUTSIDE)
    y = torch.where(in_front, (d * ry + ty) / z_safe, _OUTSIDE)
    return torch.stack([x, y], dim=-1).view(b, s, h, w, 2)  # (x, y) last, as grid_sample reads them


def bilinear_sample(src: torch.Tensor, coords: torch.Tensor) -> torch.Tensor:
    """Differentiable bilinear sampling of ``src`` at pixel coordinates (Jaderberg et al.), zeros outside.

    Args:
        src: (B, C, H, W) source image or map.
        coords: (B, Ho, Wo, 2) pixel coordinates (x, y) in ``src``.
    Returns:
        (B, C, Ho, Wo).
    """
    _check("src", src, (None, None, None, None), "(B, C, H, W)")
    _check("coords", coords, (None, None, None, 2), "(B, H, W, 2)")
    _check_batch("coords", coords, src.shape[0])
    grid = normalize_pixel_coordinates(coords, src.shape[2], src.shape[3])
    return F.grid_sample(src, grid, mode="bilinear", padding_mode="zeros", align_corners=True)


def valid_mask(coords: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """The valid set V: projections inside ``[0, W-1] x [0, H-1]`` (+-BORDER_TOL) of the source frame.

    Args:
        coords: (B, H, W, 2) pixel coordinates from :func:`project`.
        height, width: size of the source frame.
    Returns:
        (B, 1, H, W) float mask (1 = valid), in ``coords``' dtype, without gradient.
    """
    _check("coords", coords, (None, None, None, 2), "(B, H, W, 2)")
    x, y = coords.detach().unbind(-1)
    lo, hi_x, hi_y = -BORDER_TOL, width - 1 + BORDER_TOL, height - 1 + BORDER_TOL
    inside = (x >= lo) & (x <= hi_x) & (y >= lo) & (y <= hi_y)
    return inside.unsqueeze(1).to(coords.dtype)


def inverse_warp(
    src: torch.Tensor, depth_t: torch.Tensor, T_t2s: torch.Tensor, K: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Synthesise frame t from source frame t' (eq. 1 + bilinear sampling), with the valid mask V.

    Args:
        src: (B, C, H, W) source frame t' (image, or any per-pixel map such as softmax probabilities).
        depth_t: (B, 1, H, W) depth of the target frame t.
        T_t2s: (B, 4, 4) T_{t->t'}.
        K: (B, 3, 3) intrinsics at this resolution (shared by both frames).
    Returns:
        warped: (B, C, H, W) ``src`` sampled at p'; zeros where V is 0.
        valid: (B, 1, H, W) float V.
    """
    _check("src", src, (None, None, None, None), "(B, C, H, W)")
    _check("depth_t", depth_t, (None, 1, src.shape[2], src.shape[3]), f"(B, 1, {src.shape[2]}, {src.shape[3]})")
    _check_batch("depth_t", depth_t, src.shape[0])
    points = backproject(depth_t, torch.linalg.inv_ex(K).inverse)  # inv_ex: no host sync for an error check
    coords = project(points, K, T_t2s)
    return bilinear_sample(src, coords), valid_mask(coords, src.shape[2], src.shape[3])


def scale_intrinsics(K: torch.Tensor, sx: float, sy: float) -> torch.Tensor:
    """Intrinsics of the same camera after resizing the image by (sx, sy) (area-style, pixel centres).

    A pixel centre x at full resolution is at ``(x + 0.5) * sx - 0.5`` after resizing (integer coordinates are
    pixel centres), so ``fx' = sx fx`` and ``cx' = sx (cx + 0.5) - 0.5``; likewise for y.

    Args:
        K: (B, 3, 3).
        sx, sy: new width / old width, new height / old height.
    Returns:
        (B, 3, 3).
    """
    _check("K", K, (None, 3, 3), "(B, 3, 3)")
    # Rows of [[sx, 0, 0.5 sx - 0.5], [0, sy, 0.5 sy - 0.5], [0, 0, 1]] @ K, with Python scalars only (a tensor
    # built from a list would be a host-to-device copy on CUDA).
    row_x = sx * K[:, 0] + (0.5 * sx - 0.5) * K[:, 2]
    row_y = sy * K[:, 1] + (0.5 * sy - 0.5) * K[:, 2]
    return torch.stack([row_x, row_y, K[:, 2]], dim=1)


def intrinsics_pyramid(K: torch.Tensor, num_scales: int) -> list[torch.Tensor]:
    """Intrinsics at scales s = 0..num_scales-1, each scale halving the resolution (H/2^s, W/2^s).

    Args:
        K: (B, 3, 3) at full resolution.
        num_scales: number of levels (>= 1).
    Returns:
        list of num_scales (B, 3, 3); element 0 is ``K`` itself.
    """
    _check("K", K, (None, 3, 3), "(B, 3, 3)")
    if num_scales < 1:
        raise ValueError(f"num_scales: expected >= 1, got {num_scales}")
    return [K] + [scale_intrinsics(K, 0.5**s, 0.5**s) for s in range(1, num_scales)]
