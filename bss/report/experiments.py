"""reports/tables/experiments.{csv,md}: one row per experiment beyond the paper's four (a user's own datasets and
videos), from its metrics and info.json alone, as Tables I-IV are (bss.report.tables).

Columns: the experiment, its supervised, video and test datasets, then what its evaluation could measure: mean IoU
of the supervised and bootstrapped nets (a labelled test split), their AbsRel (a test split with depth), the
reprojection errors on held-out snippets (bss.evaluate.unlabelled: supervised depth, bootstrapped depth and pose,
no warp) and the % of pixels whose class stage 2 changed. A cell the evaluation could not measure is MISSING; an
experiment that was not run (bss.not_run) says so in each cell. No table when only the paper's experiments exist.
"""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from bss.report import paper_results as paper
from bss.report.tables import MISSING, NOT_RUN, Table, describe_data

NAME = "experiments"
PAPER_EXPERIMENTS = tuple(paper.TABLE1) + tuple(paper.TABLE2)  # Tables I-IV's: sn2sn, sun2sn, cs2cs, cs2k
# Header -> (metric key, digits) of the measured columns.
COLUMNS = {"mIoU sup.": ("sup_miou", 2), "mIoU boot.": ("boot_miou", 2), "AbsRel sup.": ("sup_abs_rel", 3),
           "AbsRel boot.": ("boot_abs_rel", 3), "Reproj. sup.": ("sup_reproj", 4), "Reproj. boot.": ("boot_reproj", 4),
           "Reproj. zero": ("zero_reproj", 4), "Changed %": ("changed_share", 2)}
_TEXT = ("Experiment", "Supervised", "Video", "Test")


def user_experiments(reports: dict) -> list[str]:
    """The experiments of `reports` (bss.report.tables.load_reports) that are not the paper's, sorted."""
    return sorted(exp for exp in reports if exp not in PAPER_EXPERIMENTS)


def video_of(info: dict) -> str | None:
    """The dataset stage 2 trained on: the name of the prepared folder its config.json records."""
    data = info.get("training", {}).get("boot", {}).get("data")
    return Path(data).name if data else None


def experiments_table(reports: dict) -> Table | None:
    """The table of every experiment beyond the paper's four; None when there is none."""
    exps = user_experiments(reports)
    if not exps:
        return None
    csv_rows, md_rows = [], []
    for exp in exps:
        report = reports[exp]
        info, metrics = report["info"], report["metrics"]
        empty = NOT_RUN if "not_run" in report else MISSING
        head = {"Experiment": exp, "Supervised": info.get("supervised") or empty, "Video": video_of(info) or empty,
                "Test": info.get("test") or empty}
        values = {header: (metrics.get(key), digits) for header, (key, digits) in COLUMNS.items()}
        csv_rows.append({**head, **{h: None if v is None else round(float(v), d) for h, (v, d) in values.items()}})
        md_rows.append({**head, **{h: empty if v is None else f"{v:.{d}f}" for h, (v, d) in values.items()}})
    notes = [f"{e}: not run ({reports[e]['not_run']})" if "not_run" in reports[e] else
             describe_data(e, reports[e]["info"]) for e in exps] + [
        "mIoU (%) and AbsRel on the test dataset's test split where it has labels and depth (as Tables I-III)",
        "Reproj.: monodepth2's photometric reprojection error on the held-out snippets (per pixel the minimum over "
        "the two neighbouring frames of 0.85 (1 - SSIM) / 2 + 0.15 L1, mean over pixels; intensities in [0, 1]): "
        "sup. the supervised depth with the bootstrapped pose net, boot. the bootstrapped depth and pose, zero the "
        "neighbours unwarped (a warp that explains the video scores below it)",
        "Changed %: held-out middle-frame pixels whose class the bootstrapped net gives otherwise than the supervised "
        "net (per class in reports/eval/<exp>/info.json, unlabelled.changed_by_class)"]
    md = pd.DataFrame(md_rows)
    markdown = md.to_markdown(index=False, disable_numparse=True,
                              colalign=["left" if c in _TEXT else "right" for c in md.columns])
    return Table(NAME, "Experiments beyond the paper's (your own datasets and videos)", pd.DataFrame(csv_rows),
                 markdown, notes)


def remove_stale(out_dir: str | Path) -> None:
    """Delete the table's files under `out_dir` left by an earlier run that had other experiments."""
    for suffix in (".csv", ".md"):
        (Path(out_dir) / f"{NAME}{suffix}").unlink(missing_ok=True)
