"""Stage prepare_<ds>: params `datasets.<ds>` -> data/prepared/<ds>/ (atomic) + a contact sheet PNG
(bss.report.figures.contact_sheet).

    python -m stages.prepare --dataset cs --out data/prepared/cs --figure reports/figures/prepared_cs.png
"""
from __future__ import annotations

import argparse
import os
import time

from bss import not_run
from bss.config import NOT_AVAILABLE, ConfigError, load_params
from bss.data.snippets import write_prepared
from bss.data.sources import SOURCES, camera_model
from bss.report.figures import contact_sheet


def prepare(dataset: str, params_path, out, figure=None, workers: int | None = None, progress: bool = True) -> dict:
    """Prepare `datasets.<dataset>` of a params file into `out`; returns the manifest."""
    params = load_params(params_path)
    if dataset not in params.datasets:
        raise ConfigError(f"{params_path}: no datasets.{dataset}; it has {sorted(params.datasets)}")
    cfg = params.datasets[dataset]
    if cfg.source == NOT_AVAILABLE:
        reason = not_run.absent_dataset(dataset)
        not_run.write_placeholders(reason, folders=[out], figures=[figure])
        return {"source": cfg.source, "not_run": reason, "splits": {}}
    if cfg.source not in SOURCES:
        raise ConfigError(f"{params_path}: datasets.{dataset}.source {cfg.source!r} has no adapter here; "
                          f"available: {sorted(SOURCES)}")
    classes, splits, *found = SOURCES[cfg.source](dataset, cfg)  # video: a third, what it measured
    workers = workers or min(2, os.cpu_count() or 1)
    manifest = write_prepared(out, dataset=dataset, source=cfg.source, classes=classes, height=cfg.height,
                              width=cfg.width, splits=splits, workers=workers, progress=progress, storage=cfg.storage,
                              extra_manifest={"seed": int(cfg.seed), "options": dict(cfg.options or {}),
                                              "root": cfg.root, "camera": camera_model(dataset, cfg), **dict(*found)})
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
    if "not_run" in manifest:
        print(f"prepare {args.dataset}: not run ({manifest['not_run']}); placeholders in {args.out}")
        return 0
    counts = ", ".join(f"{k}={v['count']}" for k, v in manifest["splits"].items())
    print(f"prepared {args.dataset} ({manifest['source']}) -> {args.out}: {counts} in {time.time() - start:.1f}s")
    return 0


if __name__ == "__main__":
    from stages.cli import run_main  # one clear line for a user-caused error

    raise SystemExit(run_main(main))
