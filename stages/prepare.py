"""Stage prepare_<ds>: params `datasets.<ds>` -> data/prepared/<ds>/ (atomic) + a contact sheet PNG.

    python -m stages.prepare --dataset cs --out data/prepared/cs --figure reports/figures/prepared_cs.png
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from bss.config import ConfigError, load_params
from bss.data.classes import VOID
from bss.data.snippets import PreparedSplit, read_manifest, write_prepared
from bss.data.sources import SOURCES

SHEET_ITEMS = 3  # items per split on the contact sheet
MISSING = (None, "no depth", "no labels")  # per column: the caption of a panel the split has no data for


def _palette(n: int) -> np.ndarray:
    """Distinct colours (n, 3) in [0, 1] for class indices; VOID is drawn black."""
    import matplotlib

    cmaps = [matplotlib.colormaps[name] for name in ("tab20", "tab20b", "tab20c")]
    cols = [c(i)[:3] for c in cmaps for i in range(20)]
    return np.asarray(cols[:n], np.float32)


def _colour_labels(labels: np.ndarray, palette: np.ndarray) -> np.ndarray:
    out = np.zeros(labels.shape + (3,), np.float32)
    ok = labels != VOID
    out[ok] = palette[np.minimum(labels[ok], len(palette) - 1)]
    return out


def _colour_depth(depth: np.ndarray) -> np.ndarray:
    """Inverse depth through a colour map (near = bright); no measurement = black."""
    import matplotlib

    inv = np.where(depth > 0, 1.0 / np.maximum(depth, 1e-6), 0.0)
    top = np.percentile(inv[depth > 0], 98) if (depth > 0).any() else 1.0
    rgb = matplotlib.colormaps["magma"](np.clip(inv / max(top, 1e-6), 0, 1))[..., :3]
    rgb[depth <= 0] = 0
    return rgb


def contact_sheet(data_dir, figure, per_split: int = SHEET_ITEMS) -> None:
    """RGB | depth | labels for the first frames of a few items of each split, written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    manifest = read_manifest(data_dir)
    splits, classes = manifest["splits"], manifest["classes"]
    rows = []
    palette = _palette(len(classes))
    seen = set()
    for split, info in splits.items():
        data = PreparedSplit(data_dir, split)
        n = 1 if info["frames"] > 1 else min(per_split, len(data))  # one snippet shows all its frames
        for i in np.linspace(0, len(data) - 1, n).round().astype(int):
            s = data[int(i)]
            for t in range(s.images.shape[0]):
                depth = labels = None  # drawn as a captioned blank panel
                if s.depth is not None:
                    depth = _colour_depth(s.depth[t]) if s.depth.shape[1:] == s.images.shape[1:3] \
                        else np.zeros(s.images.shape[1:], np.float32)
                if s.labels is not None:
                    labels = _colour_labels(s.labels[t], palette)
                    seen.update(int(v) for v in np.unique(s.labels[t]) if v != VOID)
                rows.append((f"{split}[{i}] t{t}", [s.images[t] / 255.0, depth, labels]))
    h, w = rows[0][1][0].shape[:2]
    fig_w = 3 * 2.4 * w / max(h, 1) * 0.5
    fig, axes = plt.subplots(len(rows), 3, figsize=(fig_w, 1.25 * len(rows) + 1.2), squeeze=False)
    for r, (title, panels) in enumerate(rows):
        for c, img in enumerate(panels):
            ax = axes[r, c]
            ax.imshow(np.zeros((h, w, 3), np.float32) if img is None else img, interpolation="nearest")
            if img is None:
                ax.text(0.5, 0.5, MISSING[c], transform=ax.transAxes, ha="center", va="center", fontsize=7,
                        color="0.8")
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(("RGB", "inverse depth", "labels")[c], fontsize=8)
        axes[r, 0].set_ylabel(title, fontsize=6, rotation=0, ha="right", va="center")
    handles = [Patch(color=palette[k], label=classes[k]) for k in sorted(seen)]
    fig.legend(handles=handles, loc="lower center", ncol=6, fontsize=6, frameon=False)
    fig.tight_layout(rect=(0, 0.04 + 0.01 * len(handles) / 6, 1, 1))
    figure = Path(figure)
    figure.parent.mkdir(parents=True, exist_ok=True)
    tmp = figure.with_name(figure.name + ".tmp.png")
    fig.savefig(tmp, dpi=110, metadata={"Software": None})
    plt.close(fig)
    os.replace(tmp, figure)


def prepare(dataset: str, params_path, out, figure=None, workers: int | None = None, progress: bool = True) -> dict:
    """Prepare `datasets.<dataset>` of a params file into `out`; returns the manifest."""
    params = load_params(params_path)
    if dataset not in params.datasets:
        raise ConfigError(f"{params_path}: no datasets.{dataset}; it has {sorted(params.datasets)}")
    cfg = params.datasets[dataset]
    if cfg.source not in SOURCES:
        raise ConfigError(f"{params_path}: datasets.{dataset}.source {cfg.source!r} has no adapter here; "
                          f"available: {sorted(SOURCES)}")
    classes, splits = SOURCES[cfg.source](dataset, cfg)
    workers = workers or min(2, os.cpu_count() or 1)
    manifest = write_prepared(out, dataset=dataset, source=cfg.source, classes=classes, height=cfg.height,
                              width=cfg.width, splits=splits, workers=workers, progress=progress,
                              extra_manifest={"seed": int(cfg.seed), "options": dict(cfg.options or {}),
                                              "root": cfg.root})
    if figure:
        contact_sheet(out, figure)
    return manifest


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", required=True, help="datasets.<name> in params (cs, k, sn, sun)")
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("--out", required=True, help="prepared folder, e.g. data/prepared/cs")
    ap.add_argument("--figure", default=None, help="contact sheet PNG, e.g. reports/figures/prepared_cs.png")
    ap.add_argument("--workers", type=int, default=None, help="processes (default: min(2, cores))")
    args = ap.parse_args(argv)
    start = time.time()
    try:
        manifest = prepare(args.dataset, args.params, args.out, args.figure, args.workers)
    except ConfigError as e:
        raise SystemExit(f"prepare: {e}") from None
    counts = ", ".join(f"{k}={v['count']}" for k, v in manifest["splits"].items())
    print(f"prepared {args.dataset} ({manifest['source']}) -> {args.out}: {counts} in {time.time() - start:.1f}s")
    return 0


if __name__ == "__main__":
    from stages.cli import run_main  # one clear line for a user-caused error

    raise SystemExit(run_main(main))
