"""Furniture of the indoor worlds, placed against a wall: `FURNITURE` maps each kind to its builder.

A builder adds the piece's boxes and cylinders to the room's primitives through a `WallFrame` and returns
how far the piece reaches into the room (metres), which keeps the camera out of it. Lengths are metres;
boxes are given by their centre (along the wall, out from it, up) and half sizes in that frame. The
random draws of a piece happen in the order its builder makes them, so a room is the same for one seed.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from bss.data.synthetic import fpmath
from bss.data.synthetic.materials import GLASS, NOISE, PLANKS, SPINES, STRIPES, TILES
from bss.data.synthetic.scene import Primitives, class_id


class WallFrame:
    """Local frame of a wall: a along the wall (unit ex), b away from it into the room (unit ey), z up."""

    def __init__(self, prims: Primitives, origin, ex, ey, world: str):
        self.p, self.o, self.ex, self.ey, self.world = prims, np.asarray(origin, float), ex, ey, world
        self.yaw = fpmath.arctan2(-ey[0], ey[1])

    def box(self, a, b, z, half, name, mat, col, **kw):
        """Box of class `name` centred at (a, b, z) local; half = (along, out, up)."""
        c = self.o + a * self.ex + b * self.ey
        self.p.box((c[0], c[1], z), half, class_id(self.world, name), mat, col, yaw=self.yaw, **kw)

    def cyl(self, a, b, z0, r, h, name, mat, col, **kw):
        """Vertical cylinder of class `name` standing at (a, b, z0) local."""
        c = self.o + a * self.ex + b * self.ey
        self.p.cyl((c[0], c[1], z0), r, h, class_id(self.world, name), mat, col, **kw)


@dataclass(frozen=True)
class Slot:
    """Where a piece goes and what it draws from: centre and width along the wall (metres), the room's
    random stream, its world's indoor style (colour palettes) and the piece's texture seed."""

    frame: WallFrame
    centre: float
    width: float
    rng: np.random.Generator
    style: dict
    seed: int

    @property
    def sun(self) -> bool:
        """SUN RGB-D's extra classes (pillows, lamps, books ...) decorate the pieces of the `sun` world only."""
        return self.frame.world == "sun"


def build_furniture(frame: WallFrame, name: str, centre: float, width: float, rng, style: dict) -> float:
    """Build one piece of furniture `name` of `width` centred at `centre` along the wall; returns its depth."""
    if name not in FURNITURE:
        raise ValueError(f"unknown furniture {name!r}; expected one of {sorted(FURNITURE)}")
    seed = int(rng.integers(1 << 30))
    wood = style["wood"][rng.integers(len(style["wood"]))]
    fabric = style["fabric"][rng.integers(len(style["fabric"]))]
    return FURNITURE[name](Slot(frame, centre, width, rng, style, seed), wood, fabric)


def chair(slot: Slot, a: float, b: float, seed: int):
    """A chair centred at (a, b) in the slot's frame: seat, back and four legs."""
    f, style = slot.frame, slot.style
    col = style["fabric"][slot.rng.integers(len(style["fabric"]))]
    f.box(a, b, 0.45, (0.22, 0.22, 0.03), "chair", NOISE, col, param=6.0, seed=seed)
    f.box(a, b + 0.2, 0.72, (0.22, 0.03, 0.25), "chair", NOISE, col, param=6.0, seed=seed)
    for da in (-0.18, 0.18):
        for db in (-0.18, 0.18):
            f.cyl(a + da, b + db, 0.0, 0.025, 0.42, "chair", NOISE, (0.2, 0.2, 0.2), param=5.0, seed=seed)


def table_with_chairs(slot: Slot, b: float) -> float:
    """A table with four legs, its near edge b from the wall, and up to two chairs; returns its depth."""
    f, a, w, rng, sd = slot.frame, slot.centre, slot.width, slot.rng, slot.seed
    dpt, h = rng.uniform(0.7, 1.0), 0.74
    wood = slot.style["wood"][rng.integers(len(slot.style["wood"]))]
    f.box(a, b + dpt / 2, h - 0.03, (w / 2, dpt / 2, 0.03), "table", PLANKS, wood, param=0.12, seed=sd)
    for da in (-w / 2 + 0.06, w / 2 - 0.06):
        for db in (0.06, dpt - 0.06):
            f.cyl(a + da, b + db, 0.0, 0.035, h - 0.06, "table", NOISE, np.asarray(wood) * 0.7, param=5.0, seed=sd)
    if slot.sun and rng.random() < 0.5:
        f.box(a, b + dpt / 2, h + 0.03, (0.12, 0.09, 0.03), "books", SPINES, (0.3, 0.4, 0.6), col2=(0.3, 0.4, 0.6),
              param=0.03, seed=sd)
        f.box(a + 0.3, b + dpt / 2 - 0.1, h + 0.1, (0.15, 0.08, 0.1), "bag", NOISE, (0.35, 0.2, 0.12), param=6.0,
              seed=sd)
    for db in (-0.35, dpt + 0.35):
        if rng.random() < 0.8:
            chair(slot, a + rng.uniform(-0.2, 0.2) * w, b + db, sd + 1)
    return dpt


def _bed(slot: Slot, wood, fabric) -> float:
    f, a, w, rng, sd = slot.frame, slot.centre, slot.width, slot.rng, slot.seed
    dpt = 2.0
    f.box(a, dpt / 2, 0.25, (w / 2, dpt / 2, 0.25), "bed", NOISE, (0.88, 0.88, 0.9), param=3.0, seed=sd)
    f.box(a, 0.04, 0.6, (w / 2, 0.04, 0.6), "bed", PLANKS, wood, param=0.1, seed=sd)  # headboard
    if slot.sun:
        for k in (-1, 1):
            f.box(a + k * w / 4, 0.3, 0.56, (w / 5, 0.18, 0.07), "pillow", NOISE, fabric, param=6.0, seed=sd + k)
        if rng.random() < 0.5:
            f.box(a + rng.uniform(-0.3, 0.3) * w, 1.3, 0.53, (0.3, 0.25, 0.03), "clothes", STRIPES,
                  (0.3, 0.4, 0.6), col2=(0.2, 0.25, 0.4), param=0.08, seed=sd)
    return dpt


@dataclass(frozen=True)
class _Storage:
    """A closed storage piece: one box against the wall (what differs between the kinds)."""

    name: str  # its class
    material: int  # TILES: doors and drawers (param 0.45 m); NOISE: plain (param 4/m)
    painted: bool = False  # otherfurniture: a random depth and a pale fabric colour instead of wood
    lamp: bool = False  # sun: a lamp on top with probability 0.7
    mirror: bool = False  # sun: a mirror above with probability 0.5


_STORAGE = (_Storage("cabinet", TILES), _Storage("dresser", TILES, lamp=True, mirror=True),
            _Storage("night stand", NOISE, lamp=True), _Storage("otherfurniture", NOISE, painted=True))


def _storage(kind: _Storage, slot: Slot, wood, fabric) -> float:
    f, a, w, rng, sd = slot.frame, slot.centre, slot.width, slot.rng, slot.seed
    # all three random heights are drawn whatever the kind, so that each kind leaves the room's random
    # stream where the prepared data has it
    h = {"cabinet": rng.uniform(0.8, 2.0), "dresser": rng.uniform(0.8, 1.1), "night stand": 0.55,
         "otherfurniture": rng.uniform(0.4, 1.2)}[kind.name]
    dpt = rng.uniform(0.3, 0.7) if kind.painted else 0.45
    col = np.asarray(slot.style["fabric"][rng.integers(4)]) * 0.8 + 0.15 if kind.painted else wood
    f.box(a, dpt / 2, h / 2, (w / 2, dpt / 2, h / 2), kind.name, kind.material, col, col2=np.asarray(col) * 0.4,
          param=0.45 if kind.material == TILES else 4.0, seed=sd)
    if slot.sun and kind.lamp and rng.random() < 0.7:
        f.cyl(a, dpt / 2, h, 0.06, 0.35, "lamp", NOISE, (0.8, 0.75, 0.6), param=5.0, seed=sd)
        f.cyl(a, dpt / 2, h + 0.35, 0.16, 0.2, "lamp", NOISE, (0.98, 0.92, 0.7), param=5.0, seed=sd)
    if slot.sun and kind.mirror and rng.random() < 0.5:
        f.box(a, 0.02, h + 0.5, (0.35, 0.015, 0.4), "mirror", GLASS, (0.7, 0.78, 0.8), param=1.0, seed=sd)
    return dpt


def _bookshelf(slot: Slot, wood, fabric) -> float:
    f, a, w, sd = slot.frame, slot.centre, slot.width, slot.seed
    h, dpt = slot.rng.uniform(1.4, 2.1), 0.35
    f.box(a, dpt / 2, h / 2, (w / 2, dpt / 2, h / 2), "bookshelf", SPINES, wood, col2=wood, param=0.05, seed=sd)
    return dpt


def _shelves(slot: Slot, wood, fabric) -> float:
    """Open shelves: boards with a few books on them."""
    f, a, w, rng, sd = slot.frame, slot.centre, slot.width, slot.rng, slot.seed
    h, dpt = rng.uniform(1.4, 2.1), 0.35
    f.box(a, dpt / 2, h / 2, (w / 2, dpt / 2, h / 2), "shelves", STRIPES, (0.85, 0.85, 0.82),
          col2=np.asarray(wood) * 0.8, param=0.5, seed=sd)
    for k in range(int(h / 0.5)):
        f.box(a + rng.uniform(-0.3, 0.3) * w, dpt + 0.1, 0.5 * k + 0.15, (0.15, 0.1, 0.1), "books",
              SPINES, (0.6, 0.3, 0.3), col2=(0.6, 0.3, 0.3), param=0.04, seed=sd + k)
    return dpt


def _desk(slot: Slot, wood, fabric) -> float:
    f, a, w, rng, sd = slot.frame, slot.centre, slot.width, slot.rng, slot.seed
    dpt, h = 0.7, 0.75
    f.box(a, dpt / 2, h - 0.03, (w / 2, dpt / 2, 0.03), "desk", PLANKS, np.asarray(wood) * 0.7, param=0.2, seed=sd)
    f.box(a - w / 2 + 0.2, dpt / 2, (h - 0.06) / 2, (0.2, dpt / 2 - 0.02, (h - 0.06) / 2), "desk", NOISE,
          np.asarray(wood) * 0.6, param=4.0, seed=sd)  # drawers
    f.box(a + w / 2 - 0.03, dpt / 2, (h - 0.06) / 2, (0.03, dpt / 2 - 0.02, (h - 0.06) / 2), "desk", NOISE,
          np.asarray(wood) * 0.6, param=4.0, seed=sd)  # side panel
    chair(slot, a, dpt + 0.25, sd)
    if slot.sun:
        f.box(a + 0.2, 0.3, h + 0.005, (0.15, 0.11, 0.005), "paper", NOISE, (0.97, 0.97, 0.97), param=8.0, seed=sd)
        if rng.random() < 0.5:
            f.box(a - 0.2, 0.2, h + 0.04, (0.12, 0.08, 0.04), "books", SPINES, (0.5, 0.3, 0.2),
                  col2=(0.5, 0.3, 0.2), param=0.03, seed=sd)
    return dpt + 0.6  # and the chair


def _sofa(slot: Slot, wood, fabric) -> float:
    f, a, w, sd = slot.frame, slot.centre, slot.width, slot.seed
    dpt = 0.9
    f.box(a, dpt / 2, 0.22, (w / 2, dpt / 2, 0.22), "sofa", NOISE, fabric, param=5.0, seed=sd)
    f.box(a, 0.12, 0.55, (w / 2, 0.12, 0.35), "sofa", NOISE, np.asarray(fabric) * 0.85, param=5.0, seed=sd)
    if slot.sun:
        f.box(a - w / 4, 0.35, 0.55, (0.2, 0.08, 0.16), "pillow", NOISE, (0.9, 0.8, 0.4), param=6.0, seed=sd)
    return dpt


def _table(slot: Slot, wood, fabric) -> float:
    return table_with_chairs(slot, 0.6) + 0.6  # 0.6 m out from the wall: room for a chair behind it


def _television(slot: Slot, wood, fabric) -> float:
    f, a, w, sd = slot.frame, slot.centre, slot.width, slot.seed
    f.box(a, 0.25, 0.25, (w / 2, 0.22, 0.25), "cabinet", TILES, wood, col2=np.asarray(wood) * 0.4, param=0.45,
          seed=sd)
    f.box(a, 0.1, 0.85, (min(0.6, w / 2), 0.03, 0.34), "television", GLASS, (0.08, 0.09, 0.12), param=2.0,
          seed=sd)
    return 0.5


def _counter(slot: Slot, wood, fabric) -> float:
    """Kitchen or bathroom counter: cabinets under a worktop, often a sink; towels in `sun`."""
    f, a, w, rng, sd = slot.frame, slot.centre, slot.width, slot.rng, slot.seed
    dpt, h = 0.6, 0.9
    f.box(a, dpt / 2, h / 2 - 0.02, (w / 2, dpt / 2 - 0.02, h / 2 - 0.02), "cabinet", TILES, wood,
          col2=np.asarray(wood) * 0.4, param=0.5, seed=sd)
    f.box(a, dpt / 2, h - 0.02, (w / 2, dpt / 2, 0.02), "counter", NOISE, (0.3, 0.3, 0.32), param=6.0, seed=sd)
    if rng.random() < 0.6:
        f.box(a + rng.uniform(-0.2, 0.2) * w, dpt / 2, h + 0.06, (0.25, 0.2, 0.06), "sink", NOISE,
              (0.92, 0.92, 0.95), param=5.0, seed=sd)
    if slot.sun and rng.random() < 0.5:
        f.box(a, 0.05, h + 0.6, (0.15, 0.02, 0.25), "towel", STRIPES, (0.85, 0.5, 0.5), col2=(0.95, 0.9, 0.9),
              param=0.06, seed=sd)
    return dpt


def _refrigerator(slot: Slot, wood, fabric) -> float:
    slot.frame.box(slot.centre, 0.35, 0.9, (min(slot.width / 2, 0.4), 0.35, 0.9), "refrigerator", NOISE,
                   (0.93, 0.93, 0.95), param=2.0, seed=slot.seed)
    return 0.7


def _toilet(slot: Slot, wood, fabric) -> float:
    f, a, sd = slot.frame, slot.centre, slot.seed
    f.box(a, 0.1, 0.6, (0.2, 0.1, 0.2), "toilet", NOISE, (0.95, 0.95, 0.97), param=5.0, seed=sd)  # cistern
    f.cyl(a, 0.45, 0.0, 0.2, 0.42, "toilet", NOISE, (0.95, 0.95, 0.97), param=5.0, seed=sd)  # bowl
    return 0.7


def _bathtub(slot: Slot, wood, fabric) -> float:
    f, a, w, sd = slot.frame, slot.centre, slot.width, slot.seed
    dpt = 0.75
    f.box(a, dpt / 2, 0.28, (w / 2, dpt / 2, 0.28), "bathtub", NOISE, (0.96, 0.96, 0.98), param=3.0, seed=sd)
    f.box(a, dpt + 0.02, 1.1, (w / 2, 0.015, 0.8), "shower curtain", STRIPES, (0.7, 0.85, 0.9),
          col2=(0.9, 0.95, 0.97), param=0.12, seed=sd)
    return dpt + 0.1


def _box(slot: Slot, wood, fabric) -> float:
    s_ = slot.rng.uniform(0.2, 0.4)
    slot.frame.box(slot.centre, s_ + 0.05, s_, (s_, s_, s_), "box", NOISE, (0.7, 0.55, 0.35), param=4.0,
                   seed=slot.seed)
    return 2 * s_ + 0.1


# kind -> builder(slot, wood colour, fabric colour) -> depth from the wall (metres)
FURNITURE = {"bed": _bed, "bookshelf": _bookshelf, "shelves": _shelves, "desk": _desk, "sofa": _sofa,
             "table": _table, "television": _television, "counter": _counter, "refrigerator": _refrigerator,
             "toilet": _toilet, "bathtub": _bathtub, "box": _box,
             **{kind.name: functools.partial(_storage, kind) for kind in _STORAGE}}
