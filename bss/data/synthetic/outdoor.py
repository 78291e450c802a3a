"""The outdoor worlds `cs` (city street) and `k` (rural road): a road along a real drive, with its surroundings.

The road follows one of KITTI's odometry trajectories (bss.data.trajectories): its centre line is the drive's
smoothed path, `lane` metres left of it, and the camera rides the drive itself (its own lateral offset,
heading, speed and stops). Objects are generated per 12 m cell of the drive's distance from (seed, cell
index), so any stretch can be rendered without building the ones before it; cars, pedestrians and cyclists
move along the road at constant speed. Ground points take their road coordinates from the nearest part of
the stretch a scene shows, so turns and junctions render right, and nothing is placed where a sharp turn
folds the roadside back onto the road.
"""
from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field

import numpy as np

from bss.data import trajectories
from bss.data.synthetic import fpmath
from bss.data.classes import CLASSES, VOID
from bss.data.synthetic.materials import FACADE, GLASS, LEAVES, NOISE, ROAD, STRIPES, TILES, TWO_TONE
from bss.data.synthetic.scene import CLOTHES, SKIN, Environment, Light, Primitives, class_id, look_pose


STEP = 1.0  # metres of the driving line's parameter between the road's polyline vertices
EXTEND = 250.0  # metres of straight road added before the drive's start and after its end
SMOOTH_HALF = 3  # the driving line: 3 box filters of 2 * 3 + 1 vertices (sd ~3.5 m) over the drive's path
WINDOW = (-40.0, 140.0)  # metres of the line, from the scene's first camera, that ground points are matched to
COARSE = 6  # road_coords' first pass looks at every 6th vertex


@dataclass(frozen=True, eq=False)
class RoadLayout:
    """A road along a real drive: its driving line (the lane the camera car drives, `lane` metres right of
    the centre line) is a polyline with a vertex every STEP metres of the drive's own distance ("along").

    line (n, 2): vertex k is at along = start + k STEP; tangent (n, 2): unit directions at the vertices.
    window: (lo, hi) metres of along that `road_coords` matches ground points to: the stretch one scene
    shows, so that a road that passes the same place again later (a loop) does not claim its ground.
    """

    line: np.ndarray
    tangent: np.ndarray
    start: float
    lane: float
    regions: tuple  # ((lat_lo, lat_hi, prim id), ...) signed offsets from the centre line, first match wins
    outside: int  # prim id beyond every region
    markings: tuple  # ((offset from the centre line, dashed), ...)
    window: tuple = (-np.inf, np.inf)

    @classmethod
    def along_drive(cls, xy: np.ndarray, distance: np.ndarray, lane: float, regions, outside, markings):
        """The road of a drive (xy (N, 2) at `distance` (N,) metres driven): its path resampled every STEP m
        of distance (stops collapse), smoothed, and extended straight by EXTEND metres at both ends."""
        along = np.arange(-EXTEND, distance[-1] + EXTEND + STEP, STEP)
        inside = np.clip(along, 0.0, distance[-1])
        keep = np.concatenate([[True], np.diff(distance) > 0])  # a standing car repeats its distance
        line = np.stack([trajectories.interp(distance[keep], xy[keep, i], inside) for i in range(2)], 1)
        line = trajectories.moving_average(line, SMOOTH_HALF)
        for end, sign in ((along < 0, -1), (along > distance[-1], 1)):  # straight on beyond the drive
            edge = np.nonzero(~end)[0][0 if sign < 0 else -1]
            inner = line[edge - sign * 5]
            direction = (line[edge] - inner) / _length(line[edge] - inner)
            line[end] = line[edge] + np.abs(along[end] - along[edge])[:, None] * direction
        chord = np.concatenate([line[1:2] - line[:1], line[2:] - line[:-2], line[-1:] - line[-2:-1]])
        tangent = chord / _length(chord)[:, None]
        return cls(line, tangent, float(along[0]), float(lane), regions, outside, markings)

    def windowed(self, lo: float, hi: float) -> RoadLayout:
        """This road, with ground points matched to the line between along = lo and hi only."""
        return dataclasses.replace(self, window=(float(lo), float(hi)))

    def _frame(self, along):
        """Point on the driving line and unit tangent at `along` (scalars or arrays), interpolated."""
        u = np.clip((np.asarray(along, np.float64) - self.start) / STEP, 0, len(self.line) - 1.000001)
        k = np.floor(u).astype(np.int64)
        f = (u - k)[..., None]
        point = self.line[k] + (self.line[k + 1] - self.line[k]) * f
        tangent = self.tangent[k] + (self.tangent[k + 1] - self.tangent[k]) * f
        return point, tangent / _length(tangent)[..., None]

    def place(self, along, lat):
        """World (x, y) and box yaw of a point `lat` metres right of the centre line at `along`."""
        point, (tx, ty) = self._frame(along)
        offset = lat - self.lane  # right of the driving line; right of the direction (tx, ty) is (ty, -tx)
        return float(point[0] + offset * ty), float(point[1] - offset * tx), -float(fpmath.arctan2(tx, ty))

    def road_coords(self, p):
        """(along, signed offset right of the centre line) of world points (n, 2 or 3): from the nearest
        vertex of the line inside the window, projected onto the segment on its nearer side."""
        lo = int(np.clip(np.floor((self.window[0] - self.start) / STEP), 0, len(self.line) - 2))
        hi = int(np.clip(np.ceil((self.window[1] - self.start) / STEP), lo + 1, len(self.line) - 1))
        line = self.line[lo:hi + 1]
        p = np.asarray(p, np.float64)[:, :2]
        nearest = _nearest(p, line[::COARSE]) * COARSE  # every COARSE-th vertex first, then the ones around it
        around = np.clip(nearest[:, None] + np.arange(-COARSE, COARSE + 1), 0, len(line) - 1)
        nearest = np.take_along_axis(around, _nearest(p, line[around], per_point=True)[:, None], 1)[:, 0]
        best_d2, best_along, best_lat = np.full(len(p), np.inf), np.zeros(len(p)), np.zeros(len(p))
        for first in (np.maximum(nearest - 1, 0), np.minimum(nearest, len(line) - 2)):  # the two segments
            a, b = line[first], line[first + 1]
            seg = b - a
            length2 = seg[:, 0] * seg[:, 0] + seg[:, 1] * seg[:, 1]
            rel = p - a
            f = np.clip((rel[:, 0] * seg[:, 0] + rel[:, 1] * seg[:, 1]) / length2, 0.0, 1.0)
            ex, ey = rel[:, 0] - f * seg[:, 0], rel[:, 1] - f * seg[:, 1]
            d2 = ex * ex + ey * ey
            length = np.sqrt(length2)
            lat = (rel[:, 0] * seg[:, 1] - rel[:, 1] * seg[:, 0]) / length  # right of the segment's direction
            better = d2 < best_d2
            best_d2 = np.where(better, d2, best_d2)
            best_along = np.where(better, self.start + (lo + first + f) * STEP, best_along)
            best_lat = np.where(better, lat, best_lat)
        return best_along, best_lat + self.lane

    def region_ids(self, p):
        _, lat = self.road_coords(p)
        ids = np.full(len(p), self.outside, np.int64)
        for lo, hi, pid in reversed(self.regions):
            ids[(lat >= lo) & (lat < hi)] = pid
        return ids


def _nearest(p: np.ndarray, vertices: np.ndarray, per_point: bool = False) -> np.ndarray:
    """Index of the vertex nearest to each point p (n, 2), among vertices (m, 2) or, per_point, (n, m, 2)."""
    v = vertices if per_point else vertices[None]
    dx, dy = p[:, None, 0] - v[..., 0], p[:, None, 1] - v[..., 1]
    return np.argmin(dx * dx + dy * dy, axis=1)


def _length(v: np.ndarray) -> np.ndarray:
    """|v| over the last axis of length 2 (sqrt is IEEE-exact, so the same bits on every CPU)."""
    v = np.asarray(v, np.float64)
    return np.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1])


CELL = 12.0  # metres of road per procedurally generated cell
FOLD_TOLERANCE = 3.0  # metres along by which an object's nearest road may miss the stretch it was laid beside

_OUTDOOR_STYLE = {
    # cs: dense city blocks, wide 4-lane street, busy with parked and moving cars, pedestrians, cyclists
    "cs": dict(road_half=7.5, sidewalk=4.5, fps=17.0, cam_height=1.6,
               hfov=75.0, lane=1.75, building_p=0.95, building_h=(9, 26), building_lat=12.0,
               building_cols=((0.75, 0.68, 0.55), (0.6, 0.6, 0.62), (0.7, 0.45, 0.38), (0.82, 0.78, 0.7),
                              (0.5, 0.52, 0.58)),
               window_col=(0.25, 0.32, 0.45), tree_p=0.35, trees_far=0, hedge_p=0.0, fence_p=0.2,
               pole_p=0.55, sign_p=0.45, parked=0.45, peds=2.5, cyclist_p=0.3,
               moving=((-1.75, -8.0, 0.5), (-4.9, -6.0, 0.45), (4.9, 6.5, 0.4)), bin_p=0.3,
               road_col=(0.33, 0.33, 0.35), mark_col=(0.92, 0.92, 0.88), side_col=(0.68, 0.62, 0.58),
               side_grout=(0.45, 0.42, 0.4), grass_col=((0.22, 0.4, 0.16), (0.1, 0.22, 0.08)),
               leaf_col=((0.2, 0.42, 0.15), (0.06, 0.18, 0.05)),
               light=Light((0.4, -0.5, 0.75), 0.45, (1.0, 0.98, 0.92)),
               sky=dict(top=(0.33, 0.52, 0.85), horizon=(0.75, 0.82, 0.92), clouds=0.6)),
    # k: rural two-lane road with curves, fields, many trees and hedges, few houses, few pedestrians
    "k": dict(road_half=3.5, sidewalk=1.8, fps=10.0, cam_height=1.65,
              hfov=80.0, lane=1.75, building_p=0.18, building_h=(4, 9), building_lat=16.0,
              building_cols=((0.9, 0.88, 0.82), (0.72, 0.36, 0.28), (0.85, 0.75, 0.55), (0.6, 0.62, 0.55)),
              window_col=(0.3, 0.3, 0.35), tree_p=0.9, trees_far=3, hedge_p=0.35, fence_p=0.45,
              pole_p=0.35, sign_p=0.35, parked=0.15, peds=0.15, cyclist_p=0.08,
              moving=((-1.75, -12.0, 0.25),), bin_p=0.0,
              road_col=(0.42, 0.41, 0.4), mark_col=(0.95, 0.95, 0.9), side_col=(0.6, 0.6, 0.6),
              side_grout=(0.4, 0.4, 0.4), grass_col=((0.45, 0.55, 0.22), (0.28, 0.35, 0.12)),
              leaf_col=((0.35, 0.52, 0.18), (0.14, 0.26, 0.06)),
              light=Light((-0.6, 0.3, 0.45), 0.38, (1.05, 0.95, 0.8)),
              sky=dict(top=(0.45, 0.6, 0.82), horizon=(0.86, 0.86, 0.82), clouds=0.9)),
}

_CAR_COLS = ((0.75, 0.1, 0.1), (0.1, 0.2, 0.6), (0.9, 0.9, 0.9), (0.1, 0.1, 0.1), (0.5, 0.5, 0.55),
             (0.1, 0.45, 0.2), (0.85, 0.7, 0.1))
_SIGN_COLS = ((0.95, 0.8, 0.1), (0.1, 0.3, 0.8), (0.85, 0.1, 0.1), (0.95, 0.95, 0.95))


@dataclass
class _CellDraft:
    """One road cell while it is generated: its random stream, where it starts, what it holds so far."""

    rng: np.random.Generator
    y0: float  # metres along the road where the cell starts
    prims: Primitives = field(default_factory=Primitives)
    moving: list = field(default_factory=list)  # (kind, along at t = 0, lateral offset, speed m/s, seed)


def drive_track(world: str, drive: str) -> trajectories.GroundTrack:
    """KITTI drive `drive` at world `world`'s frame rate (k 10 Hz, cs 17 Hz): the camera path it renders."""
    return trajectories.kitti_track(drive).resampled(_OUTDOOR_STYLE[world]["fps"])


class OutdoorWorld:
    """A road along one real drive (a KITTI odometry sequence at the world's frame rate), with objects
    generated per 12 m cell of the drive's distance from (seed, cell): any stretch can be rendered."""

    def __init__(self, world: str, seed: int, drive: str = "00"):
        self.world, self.seed, self.drive = world, seed, drive
        st = self.style = _OUTDOOR_STYLE[world]
        self.c = {n: class_id(world, n) for n in CLASSES[world]}
        base = Primitives()
        rh, sw = st["road_half"], st["sidewalk"]
        base.plane(self.c["road"], ROAD, st["road_col"], col2=st["mark_col"], seed=seed)  # id 0
        base.plane(self.c["sidewalk"], TILES, st["side_col"], col2=st["side_grout"], param=0.6, seed=seed + 1)
        base.plane(self.c["vegetation"], LEAVES, st["grass_col"][0], col2=st["grass_col"][1], param=1.2,
                   seed=seed + 2)
        if world == "cs":
            regions = ((-rh, rh, 0), (-rh - sw - 50, -rh, 1), (rh, rh + sw + 50, 1))
            markings = ((0.0, False), (-3.3, True), (3.3, True), (-rh + 0.3, False), (rh - 0.3, False))
        else:  # a footpath on the right only; fields beyond
            regions = ((-rh, rh, 0), (rh + 0.6, rh + 0.6 + sw, 1))
            markings = ((0.0, True), (-rh + 0.25, False), (rh - 0.25, False))
        self.track = drive_track(world, drive)
        self.distance = self.track.distance()
        self.road = RoadLayout.along_drive(self.track.xy, self.distance, st["lane"], regions, 2, markings)
        self.base = base
        self.env = Environment(st["light"], sky=dict(st["sky"], cls=self.c["sky"]), road=self.road)
        self._cells = {}
        self.vmax = max([abs(m[1]) for m in st["moving"]] + [6.0])

    # -- cells: static objects as Primitives rows; moving objects as (kind, along0, lat, speed, seed)
    def cell(self, j: int):
        if j not in self._cells:
            self._cells[j] = self._make_cell(j)
        return self._cells[j]

    def _make_cell(self, j):
        """Rows of cell j's static objects and its movers, drawn side by side in a fixed order."""
        cell = _CellDraft(np.random.default_rng([self.seed, j & 0xFFFFFFFF, 7]), j * CELL)
        for side in (-1, 1):
            for add in (self._building, self._fence, self._trees, self._hedge, self._pole, self._parked_car,
                        self._bin, self._pedestrians, self._cyclist):
                add(cell, side)
        rng = cell.rng
        for lat, speed, prob in self.style["moving"]:
            if rng.random() < prob:
                cell.moving.append(("car", cell.y0 + rng.uniform(0, CELL), lat, speed, rng.integers(1 << 30)))
        rows = cell.prims.rows
        if rows:
            centres = np.stack([row[1] for row in rows])
            kept = self._own_stretch(centres, cell.y0, cell.y0 + CELL)
            rows = [row for row, keep in zip(rows, kept) if keep]
        return rows, cell.moving

    def _own_stretch(self, points: np.ndarray, lo: float, hi: float) -> np.ndarray:
        """(n,) bool: the nearest part of the road to each point (n, 2 or 3) is the stretch [lo, hi] (metres
        along) it was placed beside. False where a sharp turn or a loop brings another part of the road
        nearer: there an object laid out beside [lo, hi] would stand on or across that road."""
        near, _ = self.road.windowed(lo - 60.0, hi + 60.0).road_coords(points)
        return (near >= lo - FOLD_TOLERANCE) & (near <= hi + FOLD_TOLERANCE)

    def _building(self, cell: _CellDraft, side: int):
        st, rng, y0 = self.style, cell.rng, cell.y0
        if rng.random() < st["building_p"]:
            length = rng.uniform(0.7, 1.0) * CELL if self.world == "cs" else rng.uniform(7, 12)
            depth = rng.uniform(8, 14)
            h = rng.uniform(*st["building_h"])
            lat = side * (st["building_lat"] + rng.uniform(0, 0.5 if self.world == "cs" else 12) + depth / 2)
            along = y0 + CELL / 2 + rng.uniform(-0.5, 0.5) * (CELL - length)
            x, y, yaw = self.road.place(along, lat)
            col = np.asarray(st["building_cols"][rng.integers(len(st["building_cols"]))]) * rng.uniform(0.85, 1.1)
            cell.prims.box((x, y, h / 2), (depth / 2, length / 2, h / 2), self.c["building"], FACADE, col,
                           yaw=yaw, col2=st["window_col"], param=rng.uniform(2.4, 3.4), seed=rng.integers(1 << 30))

    def _fence(self, cell: _CellDraft, side: int):
        st, rng = self.style, cell.rng
        if rng.random() < st["fence_p"]:
            lat = side * (st["building_lat"] - 0.4 if self.world == "cs" else st["road_half"] + st["sidewalk"] + 1.5)
            x, y, yaw = self.road.place(cell.y0 + CELL / 2, lat)
            h = rng.uniform(0.9, 1.4)
            cell.prims.box((x, y, h / 2), (0.04, CELL / 2 * 0.95, h / 2), self.c["fence"], STRIPES,
                           (0.55, 0.4, 0.25), yaw=yaw, col2=(0.3, 0.2, 0.12), param=0.3, seed=rng.integers(1 << 30))

    def _trees(self, cell: _CellDraft, side: int):
        """A street or roadside tree with probability tree_p, and up to trees_far more out in the fields."""
        st, rng, p = self.style, cell.rng, cell.prims
        rh, sw = st["road_half"], st["sidewalk"]
        ntrees = int(rng.random() < st["tree_p"]) + (rng.integers(0, st["trees_far"] + 1) if st["trees_far"] else 0)
        for k in range(ntrees):
            near = rh + sw - 1.0 if self.world == "cs" else rh + sw + 2.5  # street trees / roadside trees
            lat = side * (near if k == 0 else rng.uniform(rh + sw + 4, 35))
            x, y, _ = self.road.place(cell.y0 + rng.uniform(0, CELL), lat)
            trunk = rng.uniform(2.0, 3.5)
            r = rng.uniform(1.4, 2.4) if self.world == "cs" else rng.uniform(1.8, 3.2)
            leaf = st["leaf_col"]
            p.cyl((x, y, 0), 0.18, trunk + r * 0.5, self.c["vegetation"], NOISE, (0.35, 0.25, 0.15), param=4.0,
                  seed=rng.integers(1 << 30))
            p.sphere((x, y, trunk + r * 0.8), r, self.c["vegetation"], LEAVES, leaf[0], col2=leaf[1], param=2.0,
                     seed=rng.integers(1 << 30))

    def _hedge(self, cell: _CellDraft, side: int):
        st, rng = self.style, cell.rng
        if rng.random() < st["hedge_p"]:
            lat = side * (st["road_half"] + st["sidewalk"] + rng.uniform(0.5, 2.5))
            x, y, yaw = self.road.place(cell.y0 + CELL / 2, lat)
            h = rng.uniform(0.8, 1.8)
            cell.prims.box((x, y, h / 2), (0.6, CELL * rng.uniform(0.25, 0.48), h / 2), self.c["vegetation"], LEAVES,
                           st["leaf_col"][0], yaw=yaw, col2=st["leaf_col"][1], param=2.5, seed=rng.integers(1 << 30))

    def _pole(self, cell: _CellDraft, side: int):
        """A pole at the kerb, carrying a sign with probability sign_p overall."""
        st, rng, p = self.style, cell.rng, cell.prims
        if rng.random() < st["pole_p"]:
            lat = side * (st["road_half"] + 0.5)
            along = cell.y0 + rng.uniform(0, CELL)
            x, y, yaw = self.road.place(along, lat)
            h = rng.uniform(5, 8)
            p.cyl((x, y, 0), 0.12, h, self.c["pole"], NOISE, (0.35, 0.36, 0.38), param=3.0, seed=rng.integers(1 << 30))
            if rng.random() < st["sign_p"] / st["pole_p"]:
                sx, sy, _ = self.road.place(along, lat - side * 0.35)
                col = _SIGN_COLS[rng.integers(len(_SIGN_COLS))]
                p.box((sx, sy, rng.uniform(2.4, 3.4)), (0.35, 0.04, 0.35), self.c["sign"], NOISE, col, yaw=yaw,
                      param=2.0, seed=rng.integers(1 << 30))

    def _parked_car(self, cell: _CellDraft, side: int):
        st, rng = self.style, cell.rng
        if rng.random() < st["parked"]:
            lat = side * (st["road_half"] - 0.95 if self.world == "cs" else st["road_half"] + 1.2)
            self._car(cell.prims, self._car_look(rng), cell.y0 + rng.uniform(0, CELL), lat)

    def _bin(self, cell: _CellDraft, side: int):
        st, rng = self.style, cell.rng
        if rng.random() < st["bin_p"]:
            x, y, _ = self.road.place(cell.y0 + rng.uniform(0, CELL), side * (st["road_half"] + st["sidewalk"] - 0.5))
            cell.prims.cyl((x, y, 0), 0.3, 0.9, VOID, NOISE, (0.2, 0.35, 0.25), param=3.0, seed=rng.integers(1 << 30))

    def _pedestrians(self, cell: _CellDraft, side: int):
        """A Poisson number of pedestrians, two in three of them walking along the road."""
        st, rng = self.style, cell.rng
        rh, sw = st["road_half"], st["sidewalk"]
        for _ in range(rng.poisson(st["peds"])):
            if self.world == "cs":  # sidewalks on both sides, clear of the cycle path
                lat = side * (rh + rng.uniform(1.5, sw - 0.4))
            else:  # the footpath on the right, or the left verge
                lat = rh + 0.6 + rng.uniform(0.3, sw - 0.3) if side > 0 else -(rh + 0.5)
            speed = rng.choice((-1, 1)) * rng.uniform(1.0, 1.6) if rng.random() < 0.65 else 0.0
            cell.moving.append(("ped", cell.y0 + rng.uniform(0, CELL), lat, speed, rng.integers(1 << 30)))

    def _cyclist(self, cell: _CellDraft, side: int):
        st, rng = self.style, cell.rng
        if rng.random() < st["cyclist_p"]:
            rh = st["road_half"]
            lat = side * (rh + 1.0 if self.world == "cs" else rh - 0.6)  # cs: a cycle path on the sidewalk
            cell.moving.append(("cyclist", cell.y0 + rng.uniform(0, CELL), lat, side * rng.uniform(3.5, 6.0),
                                rng.integers(1 << 30)))

    @staticmethod
    def _car_look(rng):
        col = np.asarray(_CAR_COLS[rng.integers(len(_CAR_COLS))]) * rng.uniform(0.85, 1.1)
        return col, rng.uniform(1.9, 2.4), int(rng.integers(1 << 30))

    def _car(self, p, look, along, lat):
        x, y, yaw = self.road.place(along, lat)
        col, length, s = look
        car = self.c["car"]
        p.box((x, y, 0.58), (0.9, length, 0.5), car, TWO_TONE, col, col2=(0.06, 0.06, 0.06), yaw=yaw, param=-0.18,
              seed=s)
        cx, cy, _ = self.road.place(along - 0.25, lat)
        p.box((cx, cy, 1.3), (0.8, length * 0.55, 0.26), car, GLASS, (0.12, 0.15, 0.2), yaw=yaw, param=1.0,
              seed=s + 1)

    @functools.lru_cache(maxsize=4096)
    def _appearance(self, kind, s):
        """Appearance of a moving object, drawn once from its seed (frames only move it)."""
        rng = np.random.default_rng([s, 3])
        if kind == "car":
            return self._car_look(rng)
        return (np.asarray(CLOTHES[rng.integers(len(CLOTHES))]), rng.uniform(1.5, 1.85), SKIN[rng.integers(3)])

    def _moving(self, p, kind, along, lat, s):
        look = self._appearance(kind, s)
        if kind == "car":
            return self._car(p, look, along, lat)
        x, y, yaw = self.road.place(along, lat)
        cloth, h, skin = look
        c = self.c
        if kind == "ped":
            p.cyl((x, y, 0), 0.22, h * 0.86, c["pedestrian"], TWO_TONE, cloth, col2=cloth[::-1] * 0.5,
                  param=h * 0.07, seed=s)
            p.sphere((x, y, h * 0.92), 0.12, c["pedestrian"], NOISE, skin, param=4.0, seed=s)
        else:
            p.box((x, y, 0.45), (0.05, 0.85, 0.35), c["cyclist"], STRIPES, (0.15, 0.15, 0.15), yaw=yaw,
                  col2=(0.6, 0.6, 0.6), param=0.2, seed=s)
            p.cyl((x, y, 0.85), 0.22, 0.75, c["cyclist"], NOISE, cloth, param=4.0, seed=s)
            p.sphere((x, y, 1.75), 0.14, c["cyclist"], NOISE, (0.9, 0.9, 0.2), param=4.0, seed=s)

    def scene(self, along: float, t: float, span: float = 0.0) -> dict:
        """Primitives for cameras in [along, along + span] (metres driven) at time `t` (seconds).

        The static objects depend only on that range (never on t), so the frames of one snippet share them.
        Movers where a turn folds the roadside onto the road are left out, as the static objects are.
        """
        lo, hi = along - 25.0, along + span + 110.0
        margin = self.vmax * abs(t)  # a mover seen now may have started in a farther cell
        p = Primitives()
        p.rows = list(self.base.rows)
        movers = []
        for j in range(int(math.floor((lo - margin) / CELL)), int(math.floor((hi + margin) / CELL)) + 1):
            rows, moving = self.cell(j)
            if lo <= (j + 1) * CELL and j * CELL <= hi:
                p.rows.extend(rows)
            for kind, a0, lat, speed, s in moving:
                a = a0 + speed * t
                if lo < a < hi:
                    movers.append((kind, a, lat, s))
        if movers:
            spots = np.array([self.road.place(a, lat)[:2] for _, a, lat, _ in movers])
            for (kind, a, lat, s), spot in zip(movers, spots):
                if self._own_stretch(spot[None], a, a)[0]:
                    self._moving(p, kind, a, lat, s)
        return p.arrays()

    def environment(self, along: float, span: float = 0.0) -> Environment:
        """The ground and sky of a scene for cameras in [along, along + span]: the road matched to that stretch."""
        return dataclasses.replace(self.env, road=self.road.windowed(along + WINDOW[0], along + span + WINDOW[1]))

    def camera(self, frame: int) -> np.ndarray:
        """Camera-to-world pose (4, 4) of the drive's frame `frame`: its planar position, heading and body
        pitch and roll (bss.data.trajectories), at the world's camera height above the flat ground."""
        tr = self.track
        x, y = tr.xy[frame]
        return look_pose(np.array([x, y, self.style["cam_height"]]), tr.heading[frame], tr.pitch[frame],
                         tr.roll[frame])
