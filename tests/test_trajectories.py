"""KITTI's odometry trajectories (bss.data.trajectories) and the roads laid along them
(bss.data.synthetic.outdoor.RoadLayout): file format, what the flat world keeps of a pose, road coordinates
on turns and loops, nothing standing on the road where it folds."""
from __future__ import annotations

import numpy as np
import pytest

from bss.data import trajectories
from bss.data.realio import DatasetError
from bss.data.synthetic import OutdoorWorld
from bss.data.synthetic.outdoor import RoadLayout
from bss.data.synthetic.scene import look_pose


def _kitti_pose(x, z, yaw, pitch=0.0, height=0.0):
    """A KITTI camera-to-world 3x4 (x right, y down, z forward): turned `yaw` right about -y, then `pitch` down."""
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    turn = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])  # forward (0, 0, 1) -> (sin yaw, 0, cos yaw)
    tilt = np.array([[1, 0, 0], [0, cp, sp], [0, -sp, cp]])  # forward -> (0, sin pitch, cos pitch): down
    return np.concatenate([turn @ tilt, [[x], [-height], [z]]], 1)


def test_read_poses_reads_kitti_lines_and_names_a_bad_one(tmp_path):
    rows = [_kitti_pose(0, 0, 0), _kitti_pose(1.5, 2.0, 0.1)]
    good = tmp_path / "00.txt"
    good.write_text("".join(" ".join(f"{v:.9e}" for v in r.ravel()) + "\n" for r in rows))
    poses = trajectories.read_poses(good)
    assert poses.shape == (2, 4, 4)
    np.testing.assert_allclose(poses[1, :3], rows[1], atol=1e-9)
    np.testing.assert_array_equal(poses[:, 3], [[0, 0, 0, 1]] * 2)
    bad = tmp_path / "01.txt"
    bad.write_text(good.read_text() + "1 0 0 0 0 1 0 0 0 0 1\n")
    with pytest.raises(DatasetError, match=r"01\.txt, line 3: expected 12 finite floats"):
        trajectories.read_poses(bad)
    with pytest.raises(DatasetError, match="cannot read the pose file"):
        trajectories.read_poses(tmp_path / "missing.txt")


def test_the_shipped_sequences_are_kittis_eleven_drives():
    lengths = {s: len(trajectories.read_poses(trajectories.POSES_DIR / f"{s}.txt")) for s in ("04", "09", "10")}
    assert lengths == {"04": 271, "09": 1591, "10": 1201}
    track = trajectories.kitti_track("09")
    step = np.diff(track.distance())
    assert 1.0 < step.mean() < 1.15 and step.max() < 2.0  # 1.07 m a frame on average
    assert np.degrees(np.abs(np.diff(track.heading))).max() == pytest.approx(3.44, abs=0.05)
    with pytest.raises(ValueError, match="unknown KITTI odometry sequence '11'"):
        trajectories.kitti_track("11")


def test_ground_track_keeps_planar_position_heading_and_the_pitch_against_the_road():
    """A drive 1.2 times around a circle, climbing a steady 4-degree slope with the camera tilted 1 degree
    down against it and one extra 1-degree nod at frame 30: the heading unwraps past 2 pi, the height and the
    slope go, the mounting tilt and the nod stay."""
    n, slope, mount = 72, np.radians(4.0), np.radians(1.0)
    yaw = np.linspace(0, 2 * np.pi * 1.2, n)
    xz = np.stack([10 * np.sin(yaw), 10 * np.cos(yaw)], 1)
    height = np.concatenate([[0], np.cumsum(np.hypot(*np.diff(xz, axis=0).T))]) * np.tan(slope)
    pitch = mount - slope + np.radians(1.0) * (np.arange(n) == 30)  # the camera looks up the hill
    poses = np.stack([_kitti_pose(x, z, a, p, h) for (x, z), a, p, h in zip(xz, yaw, pitch, height)])
    track = trajectories.ground_track(poses)
    np.testing.assert_allclose(track.xy, poses[:, [0, 2], 3], atol=1e-12)  # KITTI x, z -> our x, y
    np.testing.assert_allclose(track.heading, yaw, atol=1e-9)  # 1.2 turns: unwrapped
    np.testing.assert_allclose(track.pitch, mount + np.radians(1.0) * (np.arange(n) == 30), atol=1e-9)
    np.testing.assert_allclose(track.roll, 0.0, atol=1e-9)


def test_road_slope_is_measured_over_distance_so_a_stop_keeps_it():
    xy = np.stack([np.array([0, 1, 2, 2, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14.0]), np.zeros(17)], 1)
    slope = trajectories.road_slope(xy, 0.1 * xy[:, 0])  # 10% up, with a stop at x = 2
    np.testing.assert_allclose(slope, np.arctan(0.1), atol=1e-12)


def test_angles_invert_look_pose():
    rng = np.random.default_rng(0)
    for heading, pitch, roll in rng.uniform([-3, -0.2, -0.1], [3, 0.2, 0.1], (20, 3)):
        rotation = look_pose(np.zeros(3), heading, pitch, roll)[:3, :3]
        got = trajectories._angles(rotation[None])
        np.testing.assert_allclose([g[0] for g in got], [heading, pitch, roll], atol=1e-12)


def test_resampled_interpolates_in_time():
    xy = np.stack([np.arange(11.0), np.zeros(11)], 1)
    track = trajectories.GroundTrack(xy, np.zeros(11), np.zeros(11), np.zeros(11), 10.0)
    fast = track.resampled(17.0)
    assert len(fast) == 18 and fast.hz == 17.0  # 1 s: frames at 0, 1/17, ..., 17/17
    np.testing.assert_allclose(fast.xy[:, 0], np.arange(18) * 10 / 17, atol=1e-12)


def _circle_road(turns: float, radius: float = 30.0):
    angle = np.linspace(0, 2 * np.pi * turns, int(400 * turns))
    xy = np.stack([radius * (1 - np.cos(angle)), radius * np.sin(angle)], 1)  # clockwise from +y: right turns
    distance = np.concatenate([[0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    return RoadLayout.along_drive(xy, distance, 1.75, ((-3.5, 3.5, 0),), 2, ()), distance


def test_road_coords_invert_place_on_a_turn():
    road, _ = _circle_road(0.5)
    along = np.array([5.0, 40.0, 80.0])
    for lat in (-10.0, 0.0, 1.75, 6.0):
        points = np.array([road.place(a, lat)[:2] for a in along])
        got_along, got_lat = road.road_coords(points)
        np.testing.assert_allclose(got_along, along, atol=0.1)
        np.testing.assert_allclose(got_lat, lat, atol=0.02)


def test_the_window_keeps_a_loop_from_claiming_the_ground_of_its_first_pass():
    """Two laps of one circle: a point beside lap one is matched to lap one or two as the window says."""
    road, distance = _circle_road(2.0)
    lap = distance[-1] / 2
    point = np.array([road.place(20.0, -6.0)[:2]])
    assert road.windowed(0, 60).road_coords(point)[0][0] == pytest.approx(20.0, abs=0.3)
    assert road.windowed(lap, lap + 60).road_coords(point)[0][0] == pytest.approx(lap + 20.0, abs=0.5)


def _off_road(world: OutdoorWorld) -> tuple[int, list]:
    """(static objects checked, those reaching onto the road) over a whole drive: an object's centre, less its
    lateral half-size (a box's, laid along the road, or a radius), nearer the centre line than the kerb.
    Parked cars stand on the road by design, and signs overhang the kerb by 0.35 m: the margin is 0.5 m."""
    limit = world.style["road_half"] - 0.5
    on_road = {world.c["car"]}
    checked, offending = 0, []
    for j in range(0, int(world.distance[-1] // 12)):
        rows, _ = world.cell(j)
        kept = [row for row in rows if row[4] not in on_road]
        if kept:
            centres, reach = np.array([row[1] for row in kept]), np.array([row[2][0] for row in kept])
            _, lat = world.road.windowed(j * 12 - 60.0, j * 12 + 72.0).road_coords(centres)
            inside = np.abs(lat) - reach < limit
            offending += [(j, float(v)) for v in lat[inside]]
            checked += len(kept)
    return checked, offending


def test_nothing_stands_on_the_road_where_a_sharp_turn_folds_the_roadside_onto_it(monkeypatch):
    """Along a whole real drive with right-angle junctions (KITTI 07), no building, tree, fence, hedge, pole
    or bin reaches onto the road, though each was laid out beside a stretch of it; without the check, some
    would."""
    checked, offending = _off_road(OutdoorWorld("cs", 5, "07"))
    assert checked > 300 and not offending, offending
    monkeypatch.setattr(OutdoorWorld, "_own_stretch", lambda self, points, lo, hi: np.ones(len(points), bool))
    _, unchecked = _off_road(OutdoorWorld("cs", 5, "07"))
    assert len(unchecked) >= 5  # 5 on this drive (the same bits on every CPU)
