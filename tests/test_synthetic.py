"""Rendered worlds: photometric consistency across views, moving objects, labels, depth, determinism."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from bss.data import synthetic
from bss.data.classes import CLASSES, SUN_TO_SCANNET, SUNRGBD_37, VOID
from bss.data.synthetic import IndoorRoom, OutdoorWorld, WorldSpec, intrinsics, render, render_item

H, W = 64, 128


def warp_error(img0, d0, img1, d1, K, T0, T1):
    """Inverse-warp view 0 into view 1 with view 1's depth and the poses (eq. 1): (mean |error|, median,
    mean |img1 - img0| as a no-warp baseline), in grey levels over pixels visible in both views."""
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    pts = (np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T) * d1[..., None]
    T = np.linalg.inv(T0) @ T1  # camera 1 -> camera 0
    cam0 = pts @ T[:3, :3].T + T[:3, 3]
    z = cam0[..., 2]
    proj = cam0 @ K.T
    mu, mv = (proj[..., 0] / z).astype(np.float32), (proj[..., 1] / z).astype(np.float32)
    warped = cv2.remap(img0.astype(np.float32), mu, mv, cv2.INTER_LINEAR)
    seen = cv2.remap(d0, mu, mv, cv2.INTER_NEAREST)
    valid = (d1 > 0) & (z > 0.1) & (mu > 0) & (mu < W - 1) & (mv > 0) & (mv < H - 1) & (np.abs(seen - z) < 0.03 * z)
    err = np.abs(warped - img1).mean(-1)[valid]
    base = np.abs(img0.astype(np.float32) - img1).mean(-1)[valid]
    assert valid.mean() > 0.5
    return err.mean(), np.median(err), base.mean()


@pytest.mark.parametrize("world", ["cs", "k"])
def test_outdoor_static_views_are_photometrically_consistent(world):
    w = OutdoorWorld(world, 3)
    K = intrinsics(H, W, w.style["hfov"])
    scene = w.scene(300.0, 0.0)  # one time instant: everything is static
    T0, T1 = w.camera(300.0, 1.75), w.camera(300.8, 1.75, 0.01, 0.0, 0.02)
    (i0, d0, _), (i1, d1, _) = render(scene, w.env, K, T0, H, W), render(scene, w.env, K, T1, H, W)
    mean, median, base = warp_error(i0, d0, i1, d1, K, T0, T1)
    assert mean < 4.5 and median < 1.5 and mean < 0.3 * base, (mean, median, base)


@pytest.mark.parametrize("world", ["sn", "sun"])
def test_indoor_views_are_photometrically_consistent(world):
    room = IndoorRoom(world, 1)
    K = intrinsics(H, W, room.style["hfov"])
    pose = room.trajectory(np.random.default_rng(1))
    T0, T1 = pose(0.0), pose(10 / 30)
    assert np.linalg.norm(T1[:3, 3] - T0[:3, 3]) > 0.05  # the frame skip gives a real baseline
    (i0, d0, _), (i1, d1, _) = (render(room.prims, room.env, K, T, H, W) for T in (T0, T1))
    mean, median, base = warp_error(i0, d0, i1, d1, K, T0, T1)
    assert mean < 4.5 and median < 1.5 and mean < 0.3 * base, (mean, median, base)


def test_moving_objects_move_and_nothing_else():
    w = OutdoorWorld("cs", 4)
    K = intrinsics(H, W, w.style["hfov"])
    T = w.camera(500.0, 1.75)
    (i0, _, l0), (i1, _, l1) = (render(w.scene(500.0, t), w.env, K, T, H, W) for t in (0.0, 0.3))
    changed = np.abs(i0.astype(int) - i1.astype(int)).max(-1) > 0
    names = CLASSES["cs"]
    movers = [names.index(n) for n in ("car", "pedestrian", "cyclist")]
    assert changed.sum() > 20
    # only cars, pedestrians and cyclists may change between two instants seen from the same pose
    assert (np.isin(l0[changed], movers) | np.isin(l1[changed], movers)).all()


@pytest.mark.parametrize("world", synthetic.WORLDS)
def test_labels_depth_and_intrinsics(world):
    spec = WorldSpec(world, 7, H, W)
    n_classes = len(CLASSES[world])
    for i in range(3):
        s = render_item(spec, ("test", "frames", i))
        assert s.images.shape == (1, H, W, 3) and s.images.dtype == np.uint8
        assert s.labels.dtype == np.uint8 and s.depth.dtype == np.float32
        ok = (s.labels < n_classes) | (s.labels == VOID)
        assert ok.all(), np.unique(s.labels)
        assert np.isfinite(s.depth).all() and (s.depth >= 0).all()
        if world in synthetic.OUTDOOR:  # no depth exactly where the sky is
            np.testing.assert_array_equal(s.depth == 0, s.labels == CLASSES[world].index("sky"))
        else:
            assert (s.depth > 0.05).all() and s.depth.max() < 12
        np.testing.assert_allclose(s.intrinsics[:2, 2], [(W - 1) / 2, (H - 1) / 2])
        R = s.poses[0, :3, :3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-5)


def test_snippets_have_baseline_and_sequences_are_continuous():
    k = WorldSpec("k", 2, H, W)
    s = render_item(k, ("snippets", "snippets", 5))
    assert s.images.shape == (3, H, W, 3) and s.labels is None and s.depth is None
    steps = np.linalg.norm(np.diff(s.poses[:, :3, 3], axis=0), axis=1)
    assert ((steps > 0.45) & (steps < 1.1)).all(), steps
    seq = [render_item(k, ("odom_09", "sequence", i)).poses[0] for i in range(4)]
    gaps = [np.linalg.norm(b[:3, 3] - a[:3, 3]) for a, b in zip(seq, seq[1:])]
    assert all(0.5 < g < 1.2 for g in gaps), gaps
    sn = render_item(WorldSpec("sn", 2, H, W, frame_skip=10), ("snippets", "snippets", 1))
    steps = np.linalg.norm(np.diff(sn.poses[:, :3, 3], axis=0), axis=1)
    assert ((steps > 0.05) & (steps < 0.3)).all(), steps


def test_deterministic_and_split_dependent():
    spec = WorldSpec("cs", 1, H, W)
    a, b = render_item(spec, ("train", "frames", 3)), render_item(spec, ("train", "frames", 3))
    np.testing.assert_array_equal(a.images, b.images)
    c = render_item(spec, ("test", "frames", 3))
    assert not np.array_equal(a.images, c.images)


def test_indoor_class_coverage():
    """sn uses ScanNet's 20 classes (ceiling is void there); sun adds SUN-only classes to the shared ones."""
    seen = {"sn": set(), "sun": set()}
    for world in seen:
        for r in range(12):
            labels = IndoorRoom(world, r).prims["cls"]
            seen[world].update(int(x) for x in labels)
    assert VOID in seen["sn"] and max(seen["sn"] - {VOID}) < 20
    sun_names = {SUNRGBD_37[i] for i in seen["sun"] if i != VOID}
    shared = {SUNRGBD_37[i] for i in SUN_TO_SCANNET}
    assert len(sun_names & shared) >= 15 and len(sun_names - shared) >= 8, sun_names
