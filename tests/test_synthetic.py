"""Rendered worlds: photometric consistency across views, moving objects, labels, depth, determinism; the
texture, material and furniture pieces of bss.data.synthetic."""
from __future__ import annotations

import hashlib

import numpy as np
import pytest

from bss.data import synthetic
from bss.data.classes import CLASSES, SUN_TO_SCANNET, SUNRGBD_37, VOID
from bss.data.synthetic import IndoorRoom, OutdoorWorld, WorldSpec, intrinsics, render, render_item
from bss.data.synthetic.indoor import _INDOOR_STYLE, _ROOM_ITEMS
from bss.data.synthetic.items import FURNITURE, WallFrame, build_furniture
from bss.data.synthetic.materials import GLASS, MATERIALS, NOISE, SOFT, Surface
from bss.data.synthetic.noise import lattice_hash, pulse, value_noise
from bss.data.synthetic.scene import PRIMITIVE_COLUMNS, Primitives
from bss.evaluate.drives import true_warp_error, turning_and_straight

H, W = 64, 128


def warp_error(img0, d0, img1, d1, K, T0, T1):
    """Inverse-warp view 0 into view 1 with view 1's depth and the poses (eq. 1): (mean |error|, median,
    mean |img1 - img0| as a no-warp baseline), in grey levels over pixels visible in both views."""
    e = true_warp_error(img0, d0, img1, d1, K, T0, T1)
    assert e.visible > 0.4  # sky (no depth) is invalid: about half of an outdoor view
    return e.warped, e.warped_median, e.unwarped


@pytest.mark.parametrize("world", ["cs", "k"])
def test_outdoor_static_views_are_photometrically_consistent_on_turns_and_straights(world):
    """With the true depth and poses, a frame 0.1 s later in the real drive warps onto this one as well at its
    sharpest turn (up to 3.4 degrees a frame at 10 Hz) as on a straight stretch."""
    w = OutdoorWorld(world, 3, "09")
    K = intrinsics(H, W, w.style["hfov"])
    later = round(w.style["fps"] / 10)
    errors = []
    for (frame,) in turning_and_straight(w, 1).values():  # the sharpest turn, then the straightest frame
        along, span = w.distance[frame], w.distance[frame + later] - w.distance[frame]
        scene, env = w.scene(along, 0.0, span), w.environment(along, span)  # one instant: everything static
        T0, T1 = w.camera(frame), w.camera(frame + later)
        (i0, d0, _), (i1, d1, _) = render(scene, env, K, T0, H, W), render(scene, env, K, T1, H, W)
        mean, median, base = warp_error(i0, d0, i1, d1, K, T0, T1)
        # base: the identity warp's error; 0.1 s straight ahead changes little near the centre of the view
        assert mean < 4.5 and median < 1.5 and mean < 0.4 * base, (frame, mean, median, base)
        errors.append(mean)
    assert errors[0] < 1.2 * errors[1], errors  # the turn reconstructs as well as the straight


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
    w = OutdoorWorld("cs", 4, "00")
    K = intrinsics(H, W, w.style["hfov"])
    T, along = w.camera(900), w.distance[900]
    env = w.environment(along)
    (i0, _, l0), (i1, _, l1) = (render(w.scene(along, t), env, K, T, H, W) for t in (0.0, 0.3))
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


def test_snippets_move_and_sequences_are_the_real_drives():
    """Training snippets come from KITTI's drives 00-08 while moving (>= MIN_SPEED); odometry frames are every
    frame of 09 in order, at its real planar positions (x, z of the pose file) and the camera height."""
    from bss.data import trajectories
    k = WorldSpec("k", 2, H, W)
    s = render_item(k, ("snippets", "snippets", 5))
    assert s.images.shape == (3, H, W, 3) and s.labels is None and s.depth is None
    steps = np.linalg.norm(np.diff(s.poses[:, :3, 3], axis=0), axis=1)
    assert steps.sum() >= 2 * synthetic.MIN_SPEED / 10 and (steps < 3.0).all(), steps
    real = trajectories.read_poses(trajectories.POSES_DIR / "09.txt")
    for i in (0, 1, 700):
        pose = render_item(k, ("odom_09", "sequence", i)).poses[0]
        np.testing.assert_allclose(pose[:3, 3], [real[i, 0, 3], real[i, 2, 3], 1.65], atol=1e-4)
        np.testing.assert_allclose(pose[:2, 2] / np.linalg.norm(pose[:2, 2]),  # heading: the optical axis on the ground
                                   real[i, [0, 2], 2] / np.linalg.norm(real[i, [0, 2], 2]), atol=1e-5)
    with pytest.raises(IndexError, match="drive 09 has 1591 frames"):
        render_item(k, ("odom_09", "sequence", 1591))
    sn = render_item(WorldSpec("sn", 2, H, W, frame_skip=10), ("snippets", "snippets", 1))
    steps = np.linalg.norm(np.diff(sn.poses[:, :3, 3], axis=0), axis=1)
    assert ((steps > 0.05) & (steps < 0.3)).all(), steps


def test_splits_drive_where_no_test_place_is_a_training_place():
    for world, drives in synthetic.DRIVES.items():
        trained = set(drives.get("train", ())) | set(drives["snippets"])
        tested = set(drives["test"]) | set(drives["probe"]) | set(drives["odom_09"]) | set(drives["odom_10"])
        assert not trained & tested, world
    assert synthetic.DRIVES["k"]["odom_09"] == ("09",) and synthetic.DRIVES["k"]["odom_10"] == ("10",)
    assert synthetic.drive_frames("k", "odom_09") == 1591 and synthetic.drive_frames("k", "odom_10") == 1201
    assert synthetic.drive_frames("cs", "odom_10") == 2041  # 1201 frames at 10 Hz -> 120 s at 17 Hz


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


# Primitive count and digest of what each furniture kind builds (4 random draws on one rotated wall, see
# furniture_digest), recorded from the if-chain that the FURNITURE table replaced: same boxes, same draws.
FURNITURE_DIGESTS = {
    "sn": {
        "bathtub": (8, "73c22e526cd01fde"), "bed": (8, "2b417c34bed39a73"), "bookshelf": (4, "f36f46bc95e9635b"),
        "box": (4, "6ee339f6a7c78f4c"), "cabinet": (4, "47f3ba55ad06a824"), "counter": (9, "95b5f336993a6dec"),
        "desk": (36, "9ea3746b13e3d023"), "dresser": (4, "6a8b1c015b1cbcd1"), "night stand": (4, "44a784b744aacb9f"),
        "otherfurniture": (4, "55ba2ffcaf65cc0f"), "refrigerator": (4, "449b85a13dabaf85"),
        "shelves": (17, "3fcb93ff75d8da0b"), "sofa": (8, "5f8dd3027c764633"), "table": (68, "3c266edf26238911"),
        "television": (8, "f9d831ded29e9f07"), "toilet": (8, "a502553221a42dd6"),
    },
    "sun": {
        "bathtub": (8, "535bf676eb003059"), "bed": (17, "84d14efe0cbb6da1"), "bookshelf": (4, "59d79cdf976e36dd"),
        "box": (4, "bded72774e838737"), "cabinet": (4, "f5647a96830d2088"), "counter": (11, "7241a46402900fc4"),
        "desk": (41, "99ad6ddee3263b42"), "dresser": (14, "3a896b13c80963c1"),
        "night stand": (10, "521589e6043f0e93"), "otherfurniture": (4, "be746e616b9647d0"),
        "refrigerator": (4, "dbfb6057478ce226"), "shelves": (17, "154d65a6ad7dac3c"),
        "sofa": (12, "a1131f98796cd210"), "table": (68, "f4502408fd2a4be9"), "television": (8, "fec8942514fde9ca"),
        "toilet": (8, "b586dbed941f4048"),
    },
}


def furniture_digest(world: str, name: str) -> tuple[int, str]:
    """Build `name` four times on one wall; (primitive count, digest of every column, depths and the next draw)."""
    p = Primitives()
    frame = WallFrame(p, (4.0, 5.0), np.array([0.0, -1.0]), np.array([-1.0, 0.0]), world)
    tails = []
    for seed in range(4):  # several draws, so that the random branches (lamps, sinks, chairs) show up
        rng = np.random.default_rng([3, seed])
        tails += [build_furniture(frame, name, 1.5, 1.2, rng, _INDOOR_STYLE[world]), rng.random()]
    arr = p.arrays()
    nums = np.concatenate([np.asarray(arr[k], np.float64).ravel() for k in PRIMITIVE_COLUMNS] + [tails])
    return len(p.rows), hashlib.sha256((np.round(nums, 9) + 0.0).tobytes()).hexdigest()[:16]


@pytest.mark.parametrize("world", ["sn", "sun"])
def test_furniture_table_builds_the_same_pieces_as_before(world):
    kinds = {n for names in _ROOM_ITEMS.values() for n in names}
    assert kinds == set(FURNITURE) == set(FURNITURE_DIGESTS[world])
    got = {name: furniture_digest(world, name) for name in sorted(kinds)}
    assert got == FURNITURE_DIGESTS[world]


def test_furniture_pieces_have_their_classes_and_depth():
    p = Primitives()
    frame = WallFrame(p, (0.0, 0.0), np.array([0.0, 1.0]), np.array([1.0, 0.0]), "sn")  # wall x = 0, room x > 0
    depth = build_furniture(frame, "refrigerator", 1.0, 0.8, np.random.default_rng(0), _INDOOR_STYLE["sn"])
    (row,) = p.rows
    assert CLASSES["sn"][row[4]] == "refrigerator" and depth == 0.7
    np.testing.assert_allclose(row[1], [0.35, 1.0, 0.9])  # centre: 0.35 m out, 1 m along, 0.9 m up
    np.testing.assert_allclose(row[2], [0.4, 0.35, 0.9])  # half sizes (along, out, up) before the wall's yaw
    assert row[3] == pytest.approx(-np.pi / 2)
    with pytest.raises(ValueError, match="unknown furniture 'piano'; expected one of .*'bed'"):
        build_furniture(frame, "piano", 1.0, 0.8, np.random.default_rng(0), _INDOOR_STYLE["sn"])


def surface(n: int, footprint: float = 0.01, **override) -> Surface:
    rng = np.random.default_rng(0)
    fields = dict(s=rng.uniform(0, 5, n).astype(np.float32), t=rng.uniform(0, 5, n).astype(np.float32),
                  axis=np.zeros(n, np.int64), footprint=np.full(n, footprint, np.float32),
                  colour=np.tile(np.float32([0.6, 0.4, 0.2]), (n, 1)), colour2=np.zeros((n, 3), np.float32),
                  param=np.full(n, 2.0, np.float32), seed=np.full(n, 5), point=np.zeros((n, 3)))
    fields.update(override)
    return Surface(**fields)


def test_surface_checks_shapes_and_slices_rows():
    sf = surface(6)
    part = sf.rows(2, 5)
    assert len(part.s) == 3 and part.colour.shape == (3, 3)
    np.testing.assert_array_equal(part.t, sf.t[2:5])
    with pytest.raises(ValueError, match=r"Surface.colour2: expected shape \(6, 3\) \(N = 6\), got \(6,\)"):
        surface(6, colour2=np.zeros(6))
    with pytest.raises(ValueError, match=r"Surface.seed: expected shape \(6,\)"):
        surface(6, seed=np.zeros(5))


@pytest.mark.parametrize("material", [NOISE, SOFT, GLASS])
def test_materials_fade_to_their_mean_colour_below_the_pixel_footprint(material):
    """When every noise octave is finer than a pixel, a mottled material shows its plain colour."""
    fine = MATERIALS[material](surface(50), None)
    coarse = MATERIALS[material](surface(50, footprint=1e3), None)
    assert fine.shape == (50, 3) and fine[:, 0].std() > 0.01  # mottled at a fine footprint
    np.testing.assert_allclose(coarse, np.tile([0.6, 0.4, 0.2], (50, 1)), rtol=1e-6)


def test_value_noise_interpolates_the_lattice_hash():
    ix, iy = np.array([0.0, 3.0, -2.0]), np.array([0.0, -7.0, 4.0])
    np.testing.assert_array_equal(value_noise(ix, iy, 9), lattice_hash(ix, iy, 9))
    mid = value_noise(np.float32([0.5]), np.float32([0.0]), 9)  # halfway between two lattice points
    ends = lattice_hash(np.array([0, 1]), np.array([0, 0]), 9)
    np.testing.assert_allclose(mid, ends.mean(), rtol=1e-6)
    v = value_noise(np.linspace(-20, 20, 999), np.linspace(5, -3, 999), 1)
    assert v.min() >= 0 and v.max() <= 1 and v.std() > 0.1


def test_pulse_is_box_filtered_coverage():
    x = np.array([0.1, 0.3, 0.7])  # pulses [0, 0.4) every 1.0
    np.testing.assert_allclose(pulse(x, 1.0, 0.4, np.full(3, 1e-6)), [1, 1, 0])
    np.testing.assert_allclose(pulse(x, 1.0, 0.4, np.full(3, 1.0)), [0.4, 0.4, 0.4])  # a pixel spans a period
    np.testing.assert_allclose(pulse(np.array([0.4]), 1.0, 0.4, np.array([0.2])), [0.5])  # half on the edge


def test_probe_snippets_are_the_snippets_with_depth_and_labels():
    """kind labelled_snippets (the probe split): 3 views drawn as snippets' are, each with its depth and labels.
    Indoors its first view is the same reference rendered as a frame (outdoors a frame may come from a
    standstill, which snippets leave out)."""
    for world in ("k", "sn"):
        spec = WorldSpec(world, 2, H, W)
        probe = render_item(spec, ("probe", "labelled_snippets", 1))
        video = render_item(spec, ("probe", "snippets", 1))
        assert probe.images.shape == (3, H, W, 3) and video.labels is None and video.depth is None
        np.testing.assert_array_equal(probe.images, video.images)
        np.testing.assert_array_equal(probe.poses, video.poses)
        assert probe.depth.shape == (3, H, W) and probe.labels.shape == (3, H, W)
        if world == "sn":
            first = render_item(spec, ("probe", "frames", 1))
            np.testing.assert_array_equal(probe.poses[:1], first.poses)
            assert ((probe.labels[0] == first.labels[0]) & (probe.depth[0] == first.depth[0])).all()
    with pytest.raises(ValueError, match="unknown kind 'clips'"):
        render_item(WorldSpec("k", 2, H, W), ("probe", "clips", 0))


def test_snippet_skip_spaces_outdoor_snippet_frames_in_video_frames():
    """snippet_skip n: snippet frames are n video frames of the same real drive apart (k: 10 Hz, cs: 17 Hz)."""
    for world, fps in (("k", 10.0), ("cs", 17.0)):
        for n in (1, 3):
            s = render_item(WorldSpec(world, 2, H, W, snippet_skip=n), ("snippets", "snippets", 5))
            drive = next(d for d in synthetic.DRIVES[world]["snippets"]
                         if _frame_of(synthetic._outdoor(world, 0, d), s.poses[0]) is not None)
            w = synthetic._outdoor(world, 0, drive)
            assert w.style["fps"] == fps
            first = _frame_of(w, s.poses[0])
            for k in range(3):
                np.testing.assert_allclose(s.poses[k], w.camera(first + k * n), atol=1e-5)
    # its repr (part of prepared shards' keys) names it only away from the default: old keys stay the same
    assert repr(WorldSpec("k", 2, H, W)) == "WorldSpec(world='k', seed=2, height=64, width=128, frame_skip=10)"
    assert repr(WorldSpec("k", 2, H, W, snippet_skip=3)).endswith("frame_skip=10, snippet_skip=3)")


def _frame_of(w: OutdoorWorld, pose: np.ndarray):
    """The frame of drive w whose camera is `pose`, or None."""
    gaps = np.abs(w.track.xy - pose[:2, 3]).max(1)
    frame = int(np.argmin(gaps))
    return frame if gaps[frame] < 1e-4 and np.allclose(w.camera(frame), pose, atol=1e-5) else None


def _source(world: str, splits: dict, options: dict):
    from bss.config import DatasetConfig
    from bss.data.sources import synthetic_source
    return synthetic_source("ds", DatasetConfig(source="synthetic", root=None, height=32, width=64, seed=1,
                                                splits=splits, options={"world": world, **options}))


def test_synthetic_source_probe_split_and_spacing_options():
    from bss.config import ConfigError
    _, splits = _source("k", {"snippets": 2, "probe": 2}, {"snippet_skip": 2})
    assert splits["probe"].kind == splits["snippets"].kind == "snippets"
    assert splits["probe"].items == [("probe", "labelled_snippets", 0), ("probe", "labelled_snippets", 1)]
    assert splits["snippets"].items == [("snippets", "snippets", 0), ("snippets", "snippets", 1)]
    assert splits["probe"].load.args[0].snippet_skip == 2
    assert splits["snippets"].load(splits["snippets"].items[0]).labels is None  # training video stays unlabelled
    _, splits = _source("sn", {"probe": 1}, {"frame_skip": 20})
    assert splits["probe"].load.args[0].frame_skip == 20
    with pytest.raises(ConfigError, match=r"datasets\.ds\.options\.frame_skip: world 'k' takes snippet_skip"):
        _source("k", {"probe": 1}, {"frame_skip": 20})
    with pytest.raises(ConfigError, match=r"datasets\.ds\.options\.snippet_skip: world 'sn' takes frame_skip"):
        _source("sn", {"probe": 1}, {"snippet_skip": 2})
    with pytest.raises(ConfigError, match=r"options\.snippet_skip: expected a positive integer, got 1\.5"):
        _source("cs", {"probe": 1}, {"snippet_skip": 1.5})
