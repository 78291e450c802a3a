"""Shared fixtures: tiny prepared datasets rendered by the synthetic worlds, and a tiny params file.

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
import os
from pathlib import Path

import pytest
import torch
import yaml

from bss.config import DatasetConfig
from bss.data.snippets import write_prepared
from bss.data.sources import SOURCES

ROOT = Path(__file__).resolve().parents[1]
# Test tensors are tiny, so intra-op threads gain nothing; on a busy 2-core machine they cost up to 10x
# (OpenMP threads spin-waiting for a descheduled sibling), so the whole test process uses one (the
# environment variable keeps bss.train.loop.set_cpu_threads from raising it again).
os.environ["OMP_NUM_THREADS"] = "1"
torch.set_num_threads(1)
TINY_SPLITS = {"train": 4, "snippets": 4, "test": 2}
WORLD_SEEDS = {"cs": 11, "k": 12, "sn": 13, "sun": 14}  # as params.yaml


def make_prepared(out_dir: Path, world: str = "cs", splits: dict[str, int] | None = None, height: int = 32,
                  width: int = 64) -> Path:
    """Render `splits` (split -> item count) of the synthetic `world` into a prepared folder `out_dir`."""
    cfg = DatasetConfig(source="synthetic", root=None, height=height, width=width, seed=WORLD_SEEDS[world],
                        splits=dict(splits or TINY_SPLITS), options={})
    classes, sources = SOURCES["synthetic"](world, cfg)
    write_prepared(out_dir, dataset=world, source="synthetic", classes=classes, height=height, width=width,
                   splits=sources, workers=1, progress=False)
    return out_dir


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory):
    """Factory of cached tiny prepared folders: tiny_data(world="cs", splits=None, height=32, width=64)."""
    cache: dict[tuple, Path] = {}

    def get(world: str = "cs", splits: dict[str, int] | None = None, height: int = 32, width: int = 64) -> Path:
        key = (world, tuple(sorted((splits or TINY_SPLITS).items())), height, width)
        if key not in cache:
            cache[key] = make_prepared(tmp_path_factory.mktemp(f"prepared_{world}") / world, world, splits,
                                       height, width)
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
