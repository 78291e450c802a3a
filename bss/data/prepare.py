"""What stage prepare_<ds> does: params `datasets.<ds>` -> a prepared folder (bss.data.snippets, atomic) and its
contact sheet, or the "not run" placeholders of a dataset that is not available (bss.not_run)."""
from __future__ import annotations

import os

from bss import not_run
from bss.config import NOT_AVAILABLE, ConfigError, load_params
from bss.data.snippets import write_prepared
from bss.data.sources import SOURCES, camera_model
from bss.report.figures import contact_sheet


def prepare(dataset: str, params_path, out, figure=None, workers: int | None = None, progress: bool = True) -> dict:
    """Prepare `datasets.<dataset>` of a params file into `out` (workers: processes, default min(2, cores)) and
    draw its contact sheet into `figure`; returns the manifest (with "not_run" for an absent dataset)."""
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
    classes, splits, *measured = SOURCES[cfg.source](dataset, cfg)  # video: a third, what its preparation measured
    workers = workers or min(2, os.cpu_count() or 1)
    manifest = write_prepared(out, dataset=dataset, source=cfg.source, classes=classes, height=cfg.height,
                              width=cfg.width, splits=splits, workers=workers, progress=progress, storage=cfg.storage,
                              extra_manifest={"seed": int(cfg.seed), "options": dict(cfg.options or {}),
                                              "root": cfg.root, "camera": camera_model(dataset, cfg),
                                              **dict(*measured)})
    if figure:
        contact_sheet(out, figure)
    return manifest
