"""Shared fixtures: devices, dtypes, intrinsics and network-output snippets for the tensor tests; tiny prepared
datasets rendered by the synthetic worlds, and a tiny params file.

Tensor tests (kornia's test fixtures as the model): a test that takes `device` runs once on the CPU and once
on the GPU where one is present; one that takes `dtype` runs in float32 and in float64 (its tolerances come
from torch.testing.assert_close's defaults for the dtype). Known values that need float64's precision, and
every gradcheck, name torch.float64 themselves. `intrinsics(batch, fx=..., ...)` and `snippet(batch=...,
seed=...)` are factories: they build a K and a random bss.losses.SnippetTerms (float64 on the CPU unless
told otherwise).

`make_prepared(out_dir, world, splits, height, width)` writes a prepared folder with
bss.data.snippets.write_prepared from bss.data.synthetic (real geometry, depth, labels, poses; about a
second for a dozen items at 32x64). The session fixture `tiny_data` caches one folder per (world, splits)
so that every test module reuses it: `tiny_data("cs")`, `tiny_data("k", splits={"snippets": 4})`.
`tiny_params({"supervise.steps": 6})` writes profiles/tiny.yaml with dotted-key overrides into the test's
tmp_path and returns the file's path (one file per test: a second call rewrites it; `write_params` writes
anywhere).
"""
from __future__ import annotations

import copy
import json
import os
from pathlib import Path

import pytest

from bss.cpu_pins import PINS

# The suite runs on the kernels the stages use (bss.cpu_pins, params' `reproducible`), set before torch loads;
# a variable set outside (ATEN_CPU_CAPABILITY=default, say) wins, so the suite can run on other kernels.
for _name, _value in PINS.items():
    os.environ.setdefault(_name, _value)

import torch  # noqa: E402  (after the pins)
import yaml

from bss.config import DatasetConfig
from bss.data.snippets import write_prepared
from bss.data.sources import SOURCES, camera_model
from bss.losses import SnippetTerms

ROOT = Path(__file__).resolve().parents[1]
# Test tensors are tiny, so intra-op threads gain nothing; on a busy 2-core machine they cost up to 10x
# (OpenMP threads spin-waiting for a descheduled sibling), so the whole test process uses one (the
# environment variable keeps bss.train.loop.set_cpu_threads from raising it again).
os.environ.setdefault("OMP_NUM_THREADS", "1")  # an explicit count runs the suite on it (docs/training.md)
torch.set_num_threads(int(os.environ["OMP_NUM_THREADS"]))
DEVICES = ("cpu", "cuda") if torch.cuda.is_available() else ("cpu",)
TINY_SPLITS = {"train": 4, "snippets": 4, "test": 2}
WORLD_SEEDS = {"cs": 11, "k": 12, "sn": 13, "sun": 14}  # as params.yaml


@pytest.fixture(params=DEVICES)
def device(request) -> torch.device:
    """The CPU, and the GPU where one is present."""
    return torch.device(request.param)


@pytest.fixture(params=[torch.float32, torch.float64], ids=["float32", "float64"])
def dtype(request) -> torch.dtype:
    """float32 (what trains) and float64 (where rounding cannot hide a wrong formula)."""
    return request.param


def make_intrinsics(batch: int = 1, fx: float = 10.0, fy: float = 12.0, cx: float = 3.5, cy: float = 2.5, *,
                    size: tuple[int, int] | None = None, dtype: torch.dtype = torch.float64,
                    device: torch.device | str = "cpu") -> torch.Tensor:
    """(batch, 3, 3) pinhole K; with size=(H, W) instead: fx = fy = 0.8 W, principal point at the image centre."""
    if size is not None:
        h, w = size
        fx = fy = 0.8 * w
        cx, cy = w / 2 - 0.5, h / 2 - 0.5  # integer pixel coordinates are pixel centres
    K = torch.tensor([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=dtype, device=device)
    return K.expand(batch, 3, 3).clone()


@pytest.fixture
def intrinsics():
    """Factory: intrinsics(batch, fx, fy, cx, cy, size=None, dtype=float64, device="cpu") -> (batch, 3, 3) K."""
    return make_intrinsics


def make_snippet(batch: int = 2, h: int = 16, w: int = 32, classes: int = 4, seed: int = 0,
                 dtype: torch.dtype = torch.float64, device: torch.device | str = "cpu", semantic: bool = True,
                 grad: bool = False, scales: int = 4) -> SnippetTerms:
    """Random network outputs of 3-frame snippets with plausible ranges: depth scales 0..scales-1, segmentation
    (and the teacher) at full, 1/4 and 1/8 resolution (those present) when `semantic`, leaves that require
    grad when `grad`."""
    gen = torch.Generator().manual_seed(seed)

    def rand(*shape):
        return torch.rand(*shape, generator=gen, dtype=dtype).to(device)

    def leaf(t):
        return t.requires_grad_(grad)

    disp = [leaf(rand(batch, 3, 1, h >> s, w >> s) * 0.5 + 0.3) for s in range(scales)]
    mask = [leaf(rand(batch, 3, 1, h >> s, w >> s) * 0.8 + 0.1) for s in range(scales)]
    poses = leaf((rand(batch, 2, 6) - 0.5) * torch.tensor([0.2, 0.1, 0.2, 0.04, 0.04, 0.04], dtype=dtype,
                                                           device=device))
    probs = teacher_disp = teacher_probs = None
    if semantic:
        probs = [leaf((rand(batch, 3, classes, h >> s, w >> s) * 3).softmax(2)) for s in (0, 2, 3) if s < scales]
        teacher_probs = [(rand(*p.shape) * 3).softmax(2) for p in probs]
        teacher_disp = [rand(*d.shape) * 0.5 + 0.3 for d in disp]
    K = make_intrinsics(batch, size=(h, w), dtype=dtype, device=device)
    return SnippetTerms(images=rand(batch, 3, 3, h, w), K=K, disp=disp, mask=mask, poses=poses, probs=probs,
                        teacher_disp=teacher_disp, teacher_probs=teacher_probs)


@pytest.fixture
def snippet():
    """Factory: snippet(batch=2, h=16, w=32, classes=4, seed=0, dtype=float64, device="cpu", semantic=True,
    grad=False, scales=4) -> SnippetTerms."""
    return make_snippet


def make_prepared(out_dir: Path, world: str = "cs", splits: dict[str, int] | None = None, height: int = 32,
                  width: int = 64, camera: bool = False) -> Path:
    """Render `splits` (split -> item count) of the synthetic `world` into a prepared folder `out_dir`, through
    the world's camera or a perfect one."""
    cfg = DatasetConfig(source="synthetic", root=None, height=height, width=width, seed=WORLD_SEEDS[world],
                        splits=dict(splits or TINY_SPLITS), options={"camera": camera})
    classes, sources = SOURCES["synthetic"](world, cfg)
    write_prepared(out_dir, dataset=world, source="synthetic", classes=classes, height=height, width=width,
                   splits=sources, workers=1, progress=False,
                   extra_manifest={"camera": camera_model(world, cfg)})  # as stages.prepare records it
    return out_dir


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory):
    """Factory of cached tiny prepared folders: tiny_data(world="cs", splits=None, height=32, width=64,
    camera=False)."""
    cache: dict[tuple, Path] = {}

    def get(world: str = "cs", splits: dict[str, int] | None = None, height: int = 32, width: int = 64,
            camera: bool = False) -> Path:
        key = (world, tuple(sorted((splits or TINY_SPLITS).items())), height, width, camera)
        if key not in cache:
            cache[key] = make_prepared(tmp_path_factory.mktemp(f"prepared_{world}") / world, world, splits,
                                       height, width, camera)
        return cache[key]

    return get


def write_params(path: Path, overrides: dict | None = None, base: Path = ROOT / "profiles" / "tiny.yaml") -> Path:
    """Copy `base` to `path` with dotted-key overrides, e.g. {"supervise.steps": 6}."""
    raw = copy.deepcopy(yaml.safe_load(base.read_text()))
    for dotted, value in (overrides or {}).items():
        node, keys = raw, dotted.split(".")
        for key in keys[:-1]:
            node = node[key]
        node[keys[-1]] = value
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


@pytest.fixture
def tiny_params(tmp_path):
    """Factory: tiny_params({"supervise.steps": 6}) -> path of profiles/tiny.yaml with those overrides."""
    return lambda overrides=None: write_params(tmp_path / "params.yaml", overrides)


MARGINS_ENV = "BSS_MARGINS"  # a JSON-lines file: every `bound` check appends its measured / limit ratio there


@pytest.fixture
def bound(request):
    """bound(name, measured, limit): assert measured < limit (a training outcome's threshold) and, where
    BSS_MARGINS names a file, append {test, name, measured, limit, ratio, setting} to it, so that a run under
    other threads or kernels shows how close each threshold came (Makefile: test-portability)."""
    def check(name: str, measured: float, limit: float, detail=None) -> None:
        measured, limit = float(measured), float(limit)
        path = os.environ.get(MARGINS_ENV)
        if path:
            setting = {k: os.environ.get(k, "") for k in ("OMP_NUM_THREADS", "ATEN_CPU_CAPABILITY",
                                                           "NPY_DISABLE_CPU_FEATURES")}
            row = {"test": request.node.nodeid, "name": name, "measured": measured, "limit": limit,
                   "ratio": measured / limit, **setting}
            with open(path, "a") as f:
                f.write(json.dumps(row) + "\n")
        assert measured < limit, (name, measured, limit, detail)

    return check
