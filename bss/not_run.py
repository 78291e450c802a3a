"""Stages whose data the user does not have: `datasets.<ds>.source: none` -> "not run" placeholders.

DVC runs every stage of dvc.yaml and requires each declared output afterwards, so a stage that cannot run still
writes its outputs, as placeholders that say why: a folder gets MARKER (`{"not_run": reason}`), a metrics file
is that object, a figure is a PNG with the reason in words. The reason travels with the data: prepare_<ds>
writes it into data/prepared/<ds>/, and every later stage finds it in an input folder (prepared data, a
checkpoint) and passes it on, so an experiment that needs an absent dataset is not run, while the others run
as before. tabulate marks such experiments' rows "not run". A stage that runs removes the placeholders a run
without its data left (`clear`): DVC removes only declared outputs before it runs a stage, and a training stage's
dvclive folder, which gets a placeholder, holds declared outputs but is not one itself.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Iterable

from bss.io import write_json

MARKER = "not_run.json"
KEY = "not_run"


def absent_dataset(dataset: str) -> str:
    """The reason a prepare stage records when `datasets.<dataset>.source` is none."""
    return f"datasets.{dataset}.source is none (the dataset is not available)"


def reason(*inputs: str | Path | None) -> str | None:
    """The reason recorded in the first of `inputs` (folders; None skipped) that is a placeholder, else None."""
    for folder in inputs:
        if folder is not None and (Path(folder) / MARKER).is_file():
            return str(json.loads((Path(folder) / MARKER).read_text())[KEY])
    return None


def metrics_reason(metrics: dict) -> str | None:
    """The reason a metrics mapping carries when its experiment was not run, else None."""
    value = metrics.get(KEY)
    return str(value) if value is not None else None


def write_placeholders(reason_text: str, *, folders: Iterable[str | Path | None] = (),
                       files: Iterable[str | Path | None] = (), figures: Iterable[str | Path | None] = ()) -> None:
    """Each of `folders` gets MARKER, each of `files` (a metrics JSON) is the marker object itself, and each of
    `figures` a PNG that says what was not run and why (None entries skipped: an optional output not asked for)."""
    record = {KEY: reason_text}
    for folder in filter(None, folders):
        write_json(Path(folder) / MARKER, record)
    for path in filter(None, files):
        write_json(path, record)
    for path in filter(None, figures):
        from bss.report.figures import not_run_figure  # matplotlib only where a figure is asked for

        not_run_figure(path, reason_text)


def clear(*folders: str | Path | None) -> None:
    """Remove the MARKER of each of `folders` (None skipped): a stage's own outputs, before a real run."""
    for folder in filter(None, folders):
        (Path(folder) / MARKER).unlink(missing_ok=True)
