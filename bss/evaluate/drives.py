"""The stand-in road worlds against the real drives they follow (reports/drives.md, stage `drives`).

- Motion of each test drive (KITTI 09 and 10): metres and degrees of heading per frame.
- Table IV's trivial rows (zero motion, straight ahead at constant velocity) under Table IV's protocol
  (bss.evaluate.odometry), on the real poses (all six degrees of freedom) and on the stand-in's cameras
  (planar position, heading, the body's pitch and roll, a fixed height): they differ only by what the flat
  world leaves out of the real pose.
- A geometry check of the renderer on real motion: with the true depth and poses, the next frame warped onto
  this one (eq. 1) against the unwarped next frame, on the drive's sharpest turns and straightest stretches.
`stand_in_report` gathers them all for the stage; bss.report.drives writes them as Markdown.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

from bss.config import NOT_AVAILABLE, ConfigError, Params
from bss.data import synthetic, trajectories
from bss.data.synthetic import OutdoorWorld, intrinsics, render_radiance
from bss.data.synthetic import camera as cameras
from bss.evaluate import odometry
from bss.evaluate.baselines import ConstantVelocity, ZeroMotion
from bss.geometry import pose_vec2mat
from bss.loss_equations import ssim

TEST_DRIVES = ("09", "10")
SPLITS = {"09": "odom_09", "10": "odom_10"}  # the prepared split of each test drive
CHECK_FRAMES = 8  # turning and straight frames per drive for the warp check
DEPTH_AGREEMENT = 0.03  # the warp check scores pixels whose source depth agrees with the warped one to 3%


def motion(track: trajectories.GroundTrack) -> dict:
    """Metres and heading change per frame of a drive: mean, 5th-95th percentile, maximum."""
    step = np.diff(track.distance())
    turn = np.degrees(np.abs(np.diff(track.heading)))
    return {"frames": len(track), "metres_mean": float(step.mean()), "metres_p05": float(np.percentile(step, 5)),
            "metres_p95": float(np.percentile(step, 95)), "turn_deg_mean": float(turn.mean()),
            "turn_deg_p95": float(np.percentile(turn, 95)), "turn_deg_max": float(turn.max())}


def trivial_ate(cam_to_world: np.ndarray, snippet: int) -> dict[str, dict[str, float]]:
    """Table IV's zero-motion and constant-velocity rows (ATE mean and std) of a drive's poses (N, 4, 4)."""
    dummy = torch.zeros(1, 3, 3, 1, 1)  # the trivial predictors never look at the frames
    out = {}
    for name, net in (("zero", ZeroMotion()), ("cv", ConstantVelocity())):
        window = pose_vec2mat(net(dummy).reshape(-1, 6).double()).reshape(2, 4, 4)
        windows = window.expand(len(cam_to_world) - 2, 2, 4, 4)
        out[name] = odometry.summarize(odometry.sequence_ate(windows, cam_to_world, snippet))
    return out


def stand_in_cameras(world: OutdoorWorld) -> np.ndarray:
    """The stand-in's camera-to-world pose of every frame of its drive (N, 4, 4)."""
    return np.stack([world.camera(f) for f in range(len(world.track))])


@dataclass(frozen=True)
class WarpError:
    """Photometric errors over the pixels both views see: absolute grey-level error (eq. 2's term, 0-255) of the
    true warp (mean, median) and of no warp (mean), and 1 - SSIM (eq. 3's, 3x3 windows) of both."""

    warped: float
    warped_median: float
    unwarped: float
    visible: float  # fraction of the pixels scored
    ssim_warped: float
    ssim_unwarped: float


def dssim(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """1 - SSIM (H, W) of two (H, W, 3) images in [0, 1], mean over channels: eq. 3's (bss.loss_equations.ssim)."""
    def chw(x):
        return torch.from_numpy(np.ascontiguousarray(x.transpose(2, 0, 1), np.float32))[None]

    return 1 - ssim(chw(a), chw(b))[0].mean(0).numpy()


def true_warp_error(img0, d0, img1, d1, K, T0, T1) -> WarpError:
    """Inverse-warp view 0 (H, W, 3) into view 1 with view 1's depth d1 (H, W) and the camera-to-world poses
    (eq. 1, bilinear), scored where the source sees the same surface (its depth agrees) and there is depth."""
    H, W = d1.shape
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    points = (np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T) * d1[..., None]
    T = np.linalg.inv(T0) @ T1  # camera 1 -> camera 0
    cam0 = points @ T[:3, :3].T + T[:3, 3]
    z = cam0[..., 2]
    proj = cam0 @ K.T
    with np.errstate(divide="ignore", invalid="ignore"):
        mu, mv = (proj[..., 0] / z).astype(np.float32), (proj[..., 1] / z).astype(np.float32)
    source, target = img0.astype(np.float32), img1.astype(np.float32)
    warped = cv2.remap(source, mu, mv, cv2.INTER_LINEAR)
    seen = cv2.remap(d0, mu, mv, cv2.INTER_NEAREST)
    valid = ((d1 > 0) & (z > 0.1) & (mu > 0) & (mu < W - 1) & (mv > 0) & (mv < H - 1)
             & (np.abs(seen - z) < DEPTH_AGREEMENT * z))
    err = np.abs(warped - target).mean(-1)[valid]
    base = np.abs(source - target).mean(-1)[valid]
    return WarpError(float(err.mean()), float(np.median(err)), float(base.mean()), float(valid.mean()),
                     float(dssim(warped / 255, target / 255)[valid].mean()),
                     float(dssim(source / 255, target / 255)[valid].mean()))


def turning_and_straight(world: OutdoorWorld, count: int) -> dict[str, np.ndarray]:
    """The `count` frames (moving at 1 m/s or more) whose heading changes most, and least, to the next one."""
    turn = np.abs(np.diff(world.track.heading))
    moving = np.nonzero(np.diff(world.distance) * world.style["fps"] >= synthetic.MIN_SPEED)[0]
    order = moving[np.argsort(turn[moving], kind="stable")]
    return {"turning": np.sort(order[-count:]), "straight": np.sort(order[:count])}


def render_views(world: OutdoorWorld, frames: list[int], height: int, width: int):
    """Frames `frames` (increasing, evenly spaced) of a drive at one instant, so all static, through a perfect
    camera and through the world's: ([(clean image, camera image, depth, pose)], K)."""
    K = intrinsics(height, width, world.style["hfov"])
    along = world.distance[frames[0]]
    span = world.distance[frames[-1]] - along
    scene, env = world.scene(along, 0.0, span), world.environment(along, span)
    fps = world.style["fps"]
    views = []
    for f in frames:
        pose = world.camera(f)
        radiance, depth, _ = render_radiance(scene, env, K, pose, height, width)
        views.append(cameras.View(radiance, depth, pose, world.camera(max(f - 1, 0)), (f - frames[0]) / fps))
    shots = cameras.expose(cameras.CAMERAS[world.world], views, K, fps, frames[1] - frames[0] if len(frames) > 1 else 1,
                           cameras.camera_rng(world.seed, frames[0]), sun=world.env.light.direction)
    return [(cameras.quantise(v.radiance), shot, v.depth, v.pose) for v, shot in zip(views, shots)], K


def mean_errors(errors: list[WarpError]) -> dict:
    """The reported fields of `errors` (all but the median), averaged."""
    return {name: float(np.mean([getattr(e, name) for e in errors]))
            for name in ("warped", "unwarped", "visible", "ssim_warped", "ssim_unwarped")}


def warp_check(world: OutdoorWorld, height: int, width: int, count: int = CHECK_FRAMES) -> dict:
    """Per kind of stretch (turning, straight): mean heading change, true-warp and unwarped errors through a
    perfect camera, and (`camera`) through the world's."""
    out = {}
    for kind, frames in turning_and_straight(world, count).items():
        clean, shot = [], []
        for f in frames:
            (a, b), K = render_views(world, [int(f), int(f) + 1], height, width)
            clean.append(true_warp_error(a[0], a[2], b[0], b[2], K, a[3], b[3]))
            shot.append(true_warp_error(a[1], a[2], b[1], b[2], K, a[3], b[3]))
        out[kind] = {"frames": [int(f) for f in frames],
                     "turn_deg": float(np.degrees(np.abs(np.diff(world.track.heading))[frames]).mean()),
                     **mean_errors(clean), "camera": mean_errors(shot)}
    return out


def stand_in_report(params: Params, dataset: str) -> tuple[dict, list]:
    """Every figure of reports/drives.md for the synthetic road world `datasets.<dataset>` of `params`, and the
    figure's rows (caption, frames). A real dataset (the paper profile's KITTI) has no stand-in to check: its
    report says so and its figure is one blank row. Raises ConfigError for a dataset that is no road world."""
    cfg = params.datasets.get(dataset)
    if cfg is not None and cfg.source != "synthetic":
        h, w = cfg.height, cfg.width
        return ({"dataset": dataset, "source": cfg.source, "stand_in": False},
                [(f"datasets.{dataset} is {'not available' if cfg.source == NOT_AVAILABLE else 'real'}\n"
                  f"({cfg.source}): no stand-in", [np.zeros((h, w, 3), np.uint8)])])
    if cfg is None or (cfg.options or {}).get("world", dataset) not in synthetic.OUTDOOR:
        raise ConfigError(f"{params.path}: datasets.{dataset} must be a synthetic road world (k or cs)")
    world_name = (cfg.options or {}).get("world", dataset)
    snippet = params.evaluate.ate_snippet
    report = {"dataset": dataset, "source": "synthetic", "stand_in": True, "height": cfg.height, "width": cfg.width,
              "ate_snippet": snippet}
    rows = []
    for drive in TEST_DRIVES:
        world = synthetic.sequence_world(world_name, int(cfg.seed), SPLITS[drive])
        real = trajectories.read_poses(trajectories.POSES_DIR / f"{drive}.txt")
        report[drive] = {"motion": motion(trajectories.kitti_track(drive)),
                         "ate_real": trivial_ate(real, snippet),
                         "ate_stand_in": trivial_ate(stand_in_cameras(world), snippet),
                         "warp": warp_check(world, cfg.height, cfg.width)}
        turn = np.abs(np.diff(world.track.heading))
        speed = np.diff(world.distance)
        stretch = {"sharpest turn": 1 + int(np.argmax(turn[1:-1])),  # frames f - 1, f, f + 1
                   "slowest stretch": 1 + int(np.argmin(speed[:-1] + speed[1:]))}
        for what, f in stretch.items():
            views, _ = render_views(world, [f - 1, f, f + 1], cfg.height, cfg.width)
            caption = (f"{drive} {what}\nframes {f - 1}-{f + 1}\n{speed[f]:.2f} m, "
                       f"{np.degrees(turn[f]):.2f} deg / frame")
            rows.append((caption, [shot for _, shot, _, _ in views]))
    return report, rows
