"""The indoor worlds `sn` (ScanNet-like) and `sun` (SUN RGB-D-like): furnished rooms and hand-held cameras.

A room is a box shell (four walls, floor, ceiling) with furniture along the walls (bss.data.synthetic.items),
sometimes a table in the middle, and wall decor; its camera paths drift slowly with 6-DoF hand shake.
"""
from __future__ import annotations


import numpy as np

from bss.data.synthetic import fpmath
from bss.data.synthetic.items import Slot, WallFrame, build_furniture, table_with_chairs
from bss.data.synthetic.materials import GLASS, LEAVES, NOISE, PLANKS, SOFT, STRIPES, TILES
from bss.data.synthetic.scene import CLOTHES, SKIN, Environment, Light, Primitives, class_id, look_pose

_INDOOR_STYLE = {
    # sn: ScanNet-like apartments: cool, pale walls, grey carpet or light wood, lit from a ceiling window
    "sn": dict(size=((3.5, 6.5), (3.5, 6.5), (2.5, 2.9)), hfov=70.0, pitch=(0.1, 0.5),
               walls=((0.85, 0.86, 0.88), (0.75, 0.8, 0.85), (0.88, 0.87, 0.82), (0.7, 0.72, 0.74)),
               floors=((NOISE, (0.45, 0.45, 0.48), 3.0), (PLANKS, (0.7, 0.58, 0.42), 0.15)),
               ceiling=(0.93, 0.93, 0.93), wood=((0.55, 0.4, 0.25), (0.75, 0.62, 0.45), (0.35, 0.25, 0.18)),
               fabric=((0.25, 0.3, 0.5), (0.5, 0.5, 0.52), (0.3, 0.45, 0.35), (0.6, 0.25, 0.2)),
               rooms=("bedroom", "living", "kitchen", "bathroom", "office"),
               light=Light((0.3, 0.45, 0.85), 0.55, (1.0, 1.0, 1.0))),
    # sun: SUN RGB-D-like: warmer palette, tiles and dark wood, more clutter, light from the side
    "sun": dict(size=((3.0, 7.5), (3.0, 7.5), (2.4, 3.2)), hfov=65.0, pitch=(-0.2, 0.4),
                walls=((0.9, 0.82, 0.66), (0.78, 0.84, 0.7), (0.92, 0.9, 0.85), (0.85, 0.72, 0.6)),
                floors=((PLANKS, (0.5, 0.34, 0.2), 0.12), (TILES, (0.8, 0.78, 0.72), 0.45),
                        (NOISE, (0.55, 0.42, 0.35), 3.0)),
                ceiling=(0.96, 0.95, 0.9), wood=((0.4, 0.26, 0.15), (0.62, 0.45, 0.28), (0.25, 0.17, 0.1)),
                fabric=((0.6, 0.15, 0.15), (0.2, 0.35, 0.55), (0.75, 0.65, 0.4), (0.35, 0.5, 0.25)),
                rooms=("bedroom", "living", "kitchen", "bathroom", "office"),
                light=Light((-0.6, 0.3, 0.7), 0.5, (1.05, 1.0, 0.9))),
}

# furniture kinds along the walls per room type (a kind listed twice is twice as likely)
_ROOM_ITEMS = {
    "bedroom": ("bed", "cabinet", "desk", "bookshelf", "dresser", "night stand", "otherfurniture", "sofa",
                "shelves"),
    "living": ("sofa", "bookshelf", "cabinet", "otherfurniture", "television", "shelves", "table", "box"),
    "kitchen": ("counter", "refrigerator", "cabinet", "counter", "otherfurniture", "shelves"),
    "bathroom": ("toilet", "bathtub", "counter", "cabinet", "otherfurniture"),
    "office": ("desk", "bookshelf", "cabinet", "desk", "otherfurniture", "shelves", "box"),
}
_SUN_ONLY = {"dresser", "night stand", "shelves", "television", "box", "blinds", "pillow", "mirror",
             "floor mat", "clothes", "ceiling", "books", "paper", "towel", "whiteboard", "person", "lamp", "bag"}


class IndoorRoom:
    """One furnished room (seeded); views and hand-held trajectories inside it."""

    def __init__(self, world: str, seed: int):
        self.world = world
        st = self.style = _INDOOR_STYLE[world]
        rng = np.random.default_rng([seed, 5])
        sx, sy, sz = (rng.uniform(*r) for r in st["size"])
        self.size = (sx, sy, sz)
        self.kind = st["rooms"][rng.integers(len(st["rooms"]))]
        p = Primitives()
        self._shell(p, rng)
        self.env = Environment(st["light"], room=dict(lo=(0.0, 0.0, 0.0), hi=(sx, sy, sz)), ids=(0, 1, 2, 3, 4, 5))
        walls = [((0, 0), (0, 1), (1, 0), sy), ((sx, sy), (0, -1), (-1, 0), sy), ((sx, 0), (-1, 0), (0, 1), sx),
                 ((0, sy), (1, 0), (0, -1), sx)]  # (origin, along, inward, length)
        self.keepout = []  # (x0, y0, x1, y1) of furniture, to keep the camera out
        kinds = [n for n in _ROOM_ITEMS[self.kind] if world == "sun" or n not in _SUN_ONLY]
        if world == "sun":
            kinds = [n for n in kinds if n != "otherfurniture"]
        door_wall = int(rng.integers(4))
        for k, (o, ex, ey, length) in enumerate(walls):
            f = WallFrame(p, o, np.asarray(ex, float), np.asarray(ey, float), world)
            cursor = 0.15
            if k == door_wall:
                f.box(0.6, 0.03, 1.05, (0.45, 0.03, 1.05), "door", PLANKS, st["wood"][0], param=0.25,
                      seed=int(rng.integers(1 << 30)))
                cursor = 1.3
            self._wall_decor(f, length, rng, st, k == door_wall)
            self._furnish_wall(f, length, cursor, kinds, rng)
        if rng.random() < 0.6 and min(sx, sy) > 3.2:  # a table in the middle
            f = WallFrame(p, (sx / 2 - 0.6, sy / 2 - 0.45), np.array([1.0, 0]), np.array([0, 1.0]), world)
            table_with_chairs(Slot(f, 0.6, 1.2, rng, st, int(rng.integers(1 << 30))), 0.0)
            self.keepout.append((sx / 2 - 0.9, sy / 2 - 1.2, sx / 2 + 0.9, sy / 2 + 1.2))
        if world == "sun":
            self._sun_floor(p, rng)
        self.prims = p.arrays()

    def _shell(self, p: Primitives, rng):
        """The six room planes, rows 0-5 as Environment.ids says: four walls, floor, ceiling."""
        st, world = self.style, self.world
        wall_col = np.asarray(st["walls"][rng.integers(len(st["walls"]))])
        for _ in range(4):
            p.plane(class_id(world, "wall"), SOFT, wall_col * rng.uniform(0.93, 1.05), param=1.5,
                    seed=int(rng.integers(1 << 30)))
        fmat, fcol, fpar = st["floors"][rng.integers(len(st["floors"]))]
        p.plane(class_id(world, "floor"), fmat, fcol, col2=np.asarray(fcol) * 0.6, param=fpar,
                seed=int(rng.integers(1 << 30)))
        p.plane(class_id(world, "ceiling"), SOFT, st["ceiling"], param=1.0, seed=int(rng.integers(1 << 30)))

    def _furnish_wall(self, f: WallFrame, length: float, cursor: float, kinds: list, rng):
        """Slots of random width from `cursor` to the wall's end, three in four of them furnished."""
        while cursor < length - 0.6:
            w = rng.uniform(0.6, 2.0)
            if cursor + w > length - 0.15:
                w = length - 0.15 - cursor
            if rng.random() < 0.75:
                name = kinds[rng.integers(len(kinds))]
                if name == "bed":
                    w = max(w, 1.4)
                if cursor + w <= length - 0.1:
                    dpt = build_furniture(f, name, cursor + w / 2, w, rng, self.style)
                    a0, a1 = f.o + cursor * f.ex, f.o + (cursor + w) * f.ex + dpt * f.ey
                    self.keepout.append((min(a0[0], a1[0]), min(a0[1], a1[1]), max(a0[0], a1[0]),
                                         max(a0[1], a1[1])))
            cursor += w + rng.uniform(0.05, 0.5)

    def _sun_floor(self, p: Primitives, rng):
        """SUN RGB-D's floor mats and people."""
        sx, sy, _ = self.size
        if rng.random() < 0.5:
            cx, cy = rng.uniform(1.0, sx - 1.0), rng.uniform(1.0, sy - 1.0)
            p.box((cx, cy, 0.005), (0.8, 0.55, 0.005), class_id(self.world, "floor mat"), STRIPES, (0.6, 0.2, 0.2),
                  col2=(0.8, 0.6, 0.3), param=0.2, seed=int(rng.integers(1 << 30)))
        if rng.random() < 0.4:
            cx, cy = rng.uniform(0.6, sx - 0.6), rng.uniform(0.6, sy - 0.6)
            self._person(p, cx, cy, rng)
            self.keepout.append((cx - 0.5, cy - 0.5, cx + 0.5, cy + 0.5))

    def _wall_decor(self, f, length, rng, st, has_door):
        sd = int(rng.integers(1 << 30))
        w = self.world
        if rng.random() < 0.55:  # window (+ curtains or blinds)
            a = rng.uniform(1.8 if has_door else 0.9, max(length - 0.9, 2.0))
            ww = rng.uniform(0.8, 1.4)
            if w == "sun" and rng.random() < 0.4:
                f.box(a, 0.03, 1.55, (ww / 2, 0.025, 0.6), "blinds", STRIPES, (0.92, 0.9, 0.85),
                      col2=(0.7, 0.68, 0.62), param=0.08, seed=sd)
            else:
                f.box(a, 0.02, 1.55, (ww / 2, 0.02, 0.6), "window", GLASS, (0.75, 0.88, 1.0), param=1.0, seed=sd)
                if rng.random() < 0.6:
                    curtain = st["fabric"][rng.integers(len(st["fabric"]))]
                    for k in (-1, 1):
                        f.box(a + k * (ww / 2 + 0.2), 0.06, 1.3, (0.2, 0.04, 1.1), "curtain", STRIPES, curtain,
                              col2=np.asarray(curtain) * 0.7, param=0.12, seed=sd + k)
        for k in range(rng.integers(0, 3)):  # pictures
            a = rng.uniform(0.6, max(length - 0.6, 0.7))
            f.box(a, 0.015, rng.uniform(1.4, 1.8), (rng.uniform(0.15, 0.4), 0.015, rng.uniform(0.15, 0.3)),
                  "picture", LEAVES, st["fabric"][rng.integers(4)], col2=(0.9, 0.8, 0.5), param=4.0, seed=sd + k)
        if w == "sun" and self.kind in ("office", "living") and rng.random() < 0.3:
            f.box(length / 2, 0.015, 1.5, (0.8, 0.015, 0.5), "whiteboard", NOISE, (0.97, 0.97, 0.97), param=1.0,
                  seed=sd)
        if w == "sun" and self.kind == "bathroom" and rng.random() < 0.5:
            f.box(length / 2, 0.015, 1.5, (0.3, 0.015, 0.4), "mirror", GLASS, (0.7, 0.78, 0.8), param=1.0, seed=sd)

    def _person(self, p, x, y, rng):
        c = class_id(self.world, "person")
        cloth = np.asarray(CLOTHES[rng.integers(len(CLOTHES))])
        s = int(rng.integers(1 << 30))
        p.cyl((x, y, 0), 0.18, 0.85, c, NOISE, cloth * 0.6, param=4.0, seed=s)
        p.cyl((x, y, 0.85), 0.22, 0.65, c, NOISE, cloth, param=4.0, seed=s)
        p.sphere((x, y, 1.62), 0.12, c, NOISE, SKIN[rng.integers(3)], param=4.0, seed=s)

    def free(self, x, y, margin=0.35) -> bool:
        sx, sy, _ = self.size
        if not (0.7 < x < sx - 0.7 and 0.7 < y < sy - 0.7):
            return False
        return all(not (x0 - margin < x < x1 + margin and y0 - margin < y < y1 + margin)
                   for x0, y0, x1, y1 in self.keepout)

    def trajectory(self, rng):
        """A hand-held camera path: smooth drift with 6-DoF jitter; returns pose(tau seconds) -> (4, 4)."""
        for _ in range(200):
            x, y = rng.uniform(0.7, self.size[0] - 0.7), rng.uniform(0.7, self.size[1] - 0.7)
            if self.free(x, y):
                break
        z = rng.uniform(1.2, 1.6)
        # look roughly across the room (as people scanning a room do), not into the nearest wall
        yaw0 = fpmath.arctan2(self.size[0] / 2 - x, self.size[1] / 2 - y) + rng.uniform(-0.9, 0.9)
        pitch0 = rng.uniform(*self.style["pitch"])
        speed, heading = rng.uniform(0.25, 0.5), rng.uniform(-np.pi, np.pi)
        yaw_rate = rng.uniform(-0.25, 0.25)
        freq = rng.uniform(0.4, 1.6, size=(6, 2))
        phase = rng.uniform(0, 2 * np.pi, size=(6, 2))
        amp = np.array([0.015, 0.015, 0.01, 0.02, 0.015, 0.01])  # metres / radians of hand shake

        def pose(tau):
            j = (amp[:, None] * fpmath.sin(2 * np.pi * freq * tau + phase)).sum(1)
            pos = np.array([x + speed * tau * fpmath.sin(heading) + j[0], y + speed * tau * fpmath.cos(heading) + j[1],
                            z + j[2]])
            return look_pose(pos, yaw0 + yaw_rate * tau + j[3], pitch0 + j[4], j[5])

        return pose
