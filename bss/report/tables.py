"""The paper's Tables I-IV rebuilt from reports/metrics/<exp>.json and reports/eval/<exp>/info.json alone.

Layouts follow the paper (§IV): a baseline row in absolute numbers, then the bootstrapped row as the signed
change over it; class IoU in %; each of our rows is followed by the paper's published row, labeled "paper".
Tables III and IV add rows of trivial predictors (bss.evaluate.baselines: constant depth, zero motion, constant
velocity) scored by the same protocol, so a reader sees whether a network learned anything.
Each table also says which data made our numbers (synthetic stand-in or real dataset, resolution, widths).
CSV cells are numbers (deltas signed, empty where a value is missing); Markdown cells are formatted text.
An experiment that was not run (its dataset's source is none: bss.not_run) keeps its rows, "not run" in each cell.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from bss.data.classes import CITYSCAPES_11, SCANNET_20
from bss.evaluate import class_slug  # no torch import: tabulate reads JSON only
from bss.io import read_json, write_text_atomic
from bss.not_run import metrics_reason
from bss.report import paper_results as paper

MISSING = "—"
NOT_RUN = "not run"
DATASET_NAMES = {"cs": "Cityscapes", "k": "KITTI", "sn": "ScanNet", "sun": "SUN RGB-D"}
DEPTH_HEADERS = {"abs_rel": "Abs Rel", "sq_rel": "Sq Rel", "rmse": "RMSE", "rmse_log": "RMSE log",
                 "a1": "δ<1.25", "a2": "δ<1.25²", "a3": "δ<1.25³", "scale": "Scale"}
CLASS_HEADERS = {"mean": "Mean", "otherfurniture": "Other furniture", "sign": "Traffic sign"}
# Table I is printed in two halves, as in the paper, so a page can hold it.
TABLE1_SPLIT = 12


@dataclass
class Table:
    """One output table: CSV frame (numbers), Markdown text, and the lines saying what data made it."""

    name: str
    title: str
    frame: pd.DataFrame
    markdown: str
    made_from: list[str] = field(default_factory=list)


def load_reports(metrics_dir: str | Path, info_dir: str | Path) -> dict[str, dict]:
    """{exp: {"metrics": {...}, "info": {...}}} from <metrics_dir>/<exp>.json and <info_dir>/<exp>/info.json;
    an experiment that was not run has empty metrics and info and "not_run": the reason."""
    reports = {}
    for path in sorted(Path(metrics_dir).glob("*.json")):
        exp = path.stem
        metrics = read_json(path, "metrics file")
        reason = metrics_reason(metrics)
        if reason is not None:
            reports[exp] = {"metrics": {}, "info": {}, "not_run": reason}
            continue
        info_path = Path(info_dir) / exp / "info.json"
        info = read_json(info_path, "evaluation info file") if info_path.is_file() else {}
        reports[exp] = {"metrics": metrics, "info": info}
    return reports


def _missing(reports: dict, exp: str) -> str:
    """What an empty cell of our rows says: "not run" for an experiment that was not, else MISSING."""
    return NOT_RUN if "not_run" in reports.get(exp, {}) else MISSING


def describe_data(exp: str, info: dict) -> str:
    """One line: which data and models made an experiment's numbers."""
    data = info.get("data")
    if not data:
        return f"{exp}: no info.json (data unknown)"
    name = DATASET_NAMES.get(data.get("dataset"), data.get("dataset"))
    kind = {"synthetic": f"synthetic stand-in for {name}", "video": f"the video {name}"}.get(
        data.get("source"), f"real {name} ({data.get('source')})")
    if data.get("camera"):
        kind += f" through {_camera_phrase(data['camera'])}"
    widths = ", ".join(f"{arch} {w:g}" for arch, w in sorted(info.get("widths", {}).items()))
    boot = info.get("training", {}).get("boot", {}).get("schedule", {})
    stage2 = (f"; stage 2: {boot['pose_warmup_steps']} pose warm-up + {boot['steps']} joint steps, student "
              f"BatchNorm {boot['batchnorm']}" if "batchnorm" in boot else "")
    sup_camera = info.get("training", {}).get("sup", {}).get("camera")
    stage1 = f"; stage 1's frames through {_camera_phrase(sup_camera)}" if sup_camera else ""
    tested = f"{data['n_test']} test images" if "n_test" in data else \
        f"no test split, {data.get('splits', {}).get('heldout', '?')} held-out snippets"  # bss.evaluate.unlabelled
    return (f"{exp}: {kind}, {data.get('width')}x{data.get('height')} (WxH), "
            f"{tested}; model widths: {widths or 'unknown'}{stage2}{stage1}")


def _camera_phrase(camera: str) -> str:
    return "a perfect camera" if camera == "perfect" else f"the camera of {camera}"


def _num(value, digits):
    return None if value is None or (isinstance(value, float) and math.isnan(value)) else round(float(value), digits)


def _fmt(value, digits, signed=False, na=MISSING):
    if value is None:
        return na
    text = f"{value:+.{digits}f}" if signed else f"{value:.{digits}f}"
    # The paper writes an unchanged value as "0.0", without a sign.
    return text[1:] if text[0] in "+-" and float(text) == 0 else text


def _header(name: str) -> str:
    return CLASS_HEADERS.get(name, name.capitalize())


_TEXT_COLUMNS = ("numbers", "Method", "Sup.", "Self.", "Test")


def _markdown(frame: pd.DataFrame) -> str:
    # disable_numparse keeps "+0.3" and "0.0" as written (tabulate would reformat numbers); numbers right-aligned.
    align = ["left" if c in _TEXT_COLUMNS else "right" for c in frame.columns]
    return frame.to_markdown(index=False, disable_numparse=True, colalign=align)


def _iou_rows(reports, exp, classes, published, sup, self_, test, digits=1):
    """Four rows (ours/paper x baseline/delta) of Table I or II, as (csv rows, md rows)."""
    metrics = reports.get(exp, {}).get("metrics")
    keys = ["mean"] + list(classes)

    def ours(model):
        if metrics is None:
            return {k: None for k in keys}
        out = {"mean": metrics.get(f"{model}_miou")}
        out.update({c: metrics.get(f"{model}_iou_{class_slug(c)}") for c in classes})
        return out

    base, boot = ours("sup"), ours("boot")
    delta = {k: (boot[k] - base[k]) if base[k] is not None and boot[k] is not None else None for k in keys}
    rows = (("ours", "none", "absolute", base), ("paper", "none", "absolute", published["baseline"]),
            ("ours", self_, "delta", delta), ("paper", self_, "delta", published["delta"]))
    csv_rows, md_rows = [], []
    for source, boot_data, kind, values in rows:
        head = {"numbers": source, "Sup.": sup, "Self.": boot_data, "Test": test}
        csv_rows.append({**head, "kind": kind, **{_header(k): _num(values.get(k), digits) for k in keys}})
        na = "n/a" if source == "paper" else _missing(reports, exp)
        md_rows.append({**head, **{_header(k): _fmt(values.get(k), digits, signed=(kind == "delta"), na=na)
                                   for k in keys}})
    return csv_rows, md_rows


def _made_from(reports, exps, paper_line):
    lines = [f"{e}: not run ({reports[e]['not_run']})" if "not_run" in reports.get(e, {}) else
             describe_data(e, reports[e]["info"]) if e in reports else f"{e}: not evaluated (no metrics file)"
             for e in exps]
    return [f"ours — {line}" for line in lines] + [f"paper — {paper_line}"]


def _iou_table(name, title, reports, experiments, classes, published, data_line, split=None) -> Table:
    csv_rows, md_rows = [], []
    for exp, (sup, self_, test) in experiments.items():
        c, m = _iou_rows(reports, exp, classes, published[exp], sup, self_, test)
        csv_rows += c
        md_rows += m
    frame = pd.DataFrame(csv_rows)
    md = pd.DataFrame(md_rows)
    if split is None:
        markdown = _markdown(md)
    else:
        head = list(md.columns[:4])
        markdown = _markdown(md[head + list(md.columns[4:4 + split])]) + "\n\n" + \
            _markdown(md[head + list(md.columns[4 + split:])])
    return Table(name, title, frame, markdown, _made_from(reports, list(experiments), data_line))


def table1(reports: dict) -> Table:
    """Table I: ScanNet 20-class IoU (%), sn->sn and sun->sn."""
    return _iou_table("table1", "Table I — class IoU (%) on ScanNet", reports,
                      {"sn2sn": ("sn", "sn", "sn"), "sun2sn": ("sun", "sn", "sn")}, SCANNET_20, paper.TABLE1,
                      paper.PAPER_DATA["table1"], split=TABLE1_SPLIT)


def table2(reports: dict) -> Table:
    """Table II: the 11 Cityscapes classes' IoU (%), cs->cs and cs->k."""
    return _iou_table("table2", "Table II — class IoU (%) on Cityscapes and KITTI", reports,
                      {"cs2cs": ("cs", "cs", "cs"), "cs2k": ("cs", "k", "k")}, CITYSCAPES_11, paper.TABLE2,
                      paper.PAPER_DATA["table2"])


_TABLE3_ROWS = {"cs2k": (("sup", "cs", ""), ("self", "", "k"), ("boot", "cs", "k")),
                "sn2sn": (("sup", "sn", ""), ("self", "", "sn"), ("boot", "sn", "sn"))}
_TABLE3_TEST = {"cs2k": "k", "sn2sn": "sn"}


def table3(reports: dict) -> Table:
    """Table III: depth metrics (Eigen protocol) of supervised, self-supervised and bootstrapped models, after
    each experiment's constant-depth floor (one depth everywhere, median-scaled per image)."""
    cols = paper.DEPTH_COLUMNS
    csv_rows, md_rows = [], []

    def add(method, source, sup, self_, values, missing=MISSING):
        head = {"numbers": source, "Method": method, "Sup.": sup, "Self.": self_}
        csv_rows.append({**head, **{DEPTH_HEADERS[c]: _num(values.get(c), 3) for c in cols}})
        na = "n/a" if source == "paper" else missing
        md_rows.append({**head, **{DEPTH_HEADERS[c]: _fmt(values.get(c), 2 if c == "scale" else 3, na=na)
                                   for c in cols}})

    for method, sup, self_, values in paper.TABLE3_OTHERS:
        add(method, "paper", sup, self_, values)
    for exp, rows in _TABLE3_ROWS.items():
        report = reports.get(exp)
        size = f"{report['info']['data']['width']}x{report['info']['data']['height']}" \
            if report and report["info"].get("data") else "?"
        metrics = report["metrics"] if report else {}
        # Trained on nothing, so Sup. and Self. stay empty and the label names the test set it was scored on.
        add(f"Constant depth, median-scaled ({_TABLE3_TEST[exp]} test, {size})", "ours", "", "",
            {c: metrics.get(f"const_{c}") for c in cols}, _missing(reports, exp))
        for model, sup, self_ in rows:
            add(f"Ours ({size})", "ours", sup, self_, {c: metrics.get(f"{model}_{c}") for c in cols},
                _missing(reports, exp))
            add(f"Paper ({paper.TABLE3_RESOLUTION[exp]})", "paper", sup, self_, paper.TABLE3[exp][model])
    return Table("table3", "Table III — depth (Eigen protocol; median scaling per image)", pd.DataFrame(csv_rows),
                 _markdown(pd.DataFrame(md_rows)), _made_from(reports, list(_TABLE3_ROWS), paper.PAPER_DATA["table3"]))


def table4(reports: dict) -> Table:
    """Table IV: ATE (mean ± std over 5-frame snippets) on KITTI odometry 09 and 10, with the zero-motion and
    constant-velocity baselines below our pose nets."""
    csv_rows, md_rows = [], []

    def add(method, source, values, missing=MISSING):
        csv_rows.append({"numbers": source, "Method": method,
                         **{f"Seq. {s} {stat}": _num(values[s][i], 4) if values[s] else None
                            for s in ("09", "10") for i, stat in enumerate(("mean", "std"))}})
        md_rows.append({"numbers": source, "Method": method,
                        **{f"Seq. {s}": f"{values[s][0]:.3f} ± {values[s][1]:.3f}" if values[s] else missing
                           for s in ("09", "10")}})

    for method, values in paper.TABLE4.items():
        add(method, "paper", values)
    metrics = reports.get("cs2k", {}).get("metrics", {})
    for model, label in (("boot", "Ours, bootstrapped (cs→k)"), ("self", "Ours, self-supervised only (k)"),
                         ("zero", "Zero motion"), ("cv", "Constant velocity (straight ahead)")):
        values = {}
        for seq in ("09", "10"):
            mean, std = metrics.get(f"{model}_ate{seq}_mean"), metrics.get(f"{model}_ate{seq}_std")
            values[seq] = (mean, std) if mean is not None and std is not None else None
        add(label, "ours", values, _missing(reports, "cs2k"))
    sequences = reports.get("cs2k", {}).get("info", {}).get("odometry", {}).get("sequences", {})
    frames = ", ".join(f"seq. {seq}: {v['frames']} frames" for seq, v in sorted(sequences.items()))
    note = ("ours: PoseNet sees 3 frames, 5-frame snippets chain windows (0,1,2) and (2,3,4); "
            "SfMLearner's net sees the 5 frames at once" + (f"; {frames}" if frames else ""))
    return Table("table4", "Table IV — ego-motion ATE on KITTI odometry (5-frame snippets)", pd.DataFrame(csv_rows),
                 _markdown(pd.DataFrame(md_rows)),
                 _made_from(reports, ["cs2k"], paper.PAPER_DATA["table4"]) + [note])


# Columns of the consistency diagnostic: header -> (metric key, digits, signed).
CONSISTENCY_COLUMNS = {
    "Snippets": ("n_probe", 0, False), "Motion px (median)": ("probe_motion_px_median", 1, False),
    "Motion px (p90)": ("probe_motion_px_p90", 1, False), "Disagree %": ("consistency_disagree", 1, False),
    "Target right %": ("consistency_target_right", 1, False),
    "Neighbour right %": ("consistency_neighbour_right", 1, False), "Gain pp": ("consistency_gain", 1, True),
    "Outvoted %": ("consistency_outvoted", 1, False),
    "Vote: target right %": ("consistency_vote_target_right", 1, False),
    "Vote: neighbours right %": ("consistency_vote_neighbours_right", 1, False),
    "Vote gain pp": ("consistency_vote_gain", 1, True),
    "Middle-frame mIoU": ("consistency_vote_miou_teacher", 1, False),
    "Vote mIoU gain pp": ("consistency_vote_miou_gain", 2, True), "Warp error %": ("consistency_warp_error", 1, False)}


def consistency_table(reports: dict) -> Table | None:
    """Diagnostic (not in the paper): can L_sc teach? The teacher's labels across each test dataset's probe
    snippets (bss.evaluate.consistency); None when no experiment was evaluated on a probe split."""
    exps = [e for e in sorted(reports) if "n_probe" in reports[e]["metrics"]]
    if not exps:
        return None
    csv_rows, md_rows = [], []
    for exp in exps:
        metrics = reports[exp]["metrics"]
        head = {"Method": f"{exp}: teacher (sup)", "Test": reports[exp]["info"].get("test", MISSING)}
        values = {h: (metrics.get(key), digits, signed) for h, (key, digits, signed) in CONSISTENCY_COLUMNS.items()}
        csv_rows.append({**head, **{h: _num(v, d) for h, (v, d, _) in values.items()}})
        md_rows.append({**head, **{h: _fmt(_num(v, d), d, signed) for h, (v, d, signed) in values.items()}})
    notes = [f"ours — {describe_data(e, reports[e]['info'])}" for e in exps] + [
        "the frozen teacher's labels of each probe snippet frame and of its neighbours warped into it with the "
        "TRUE depth and poses (t1<-t2, t2<-t1, t2<-t3, t3<-t2; no outlier mask), on valid ground-truth-labelled "
        "pixels; Disagree: % of them; Target / Neighbour right: % of the disagreeing ones",
        "Gain = Neighbour right - Target right is <= 0 up to noise by construction (a true correspondence counts "
        "once in each direction; the warp's own errors count for the target); the Vote columns are what L_sc "
        "can teach: middle-frame pixels where both warped neighbours agree against the target, and who is right "
        "there (Vote gain > 0: towards the truth)",
        "Middle-frame mIoU: the teacher's mean IoU on the middle frames; Vote mIoU gain: what it becomes, minus "
        "that, when every outvoted pixel takes its neighbours' label, i.e. the most L_sc could add by obeying "
        "every vote (the bootstrapped gain over supervised in Table I/II is the one to compare with it)",
        "Warp error: % of pixels where the warped neighbour's ground truth differs from the target's "
        "(occlusion, moving objects, nearest-neighbour sampling)"]
    return Table("consistency", "Diagnostic — can semantic consistency teach? (probe snippets, not in the paper)",
                 pd.DataFrame(csv_rows), _markdown(pd.DataFrame(md_rows)), notes)


MOTION_MODELS = {"boot": "bootstrapped", "self": "self-supervised only", "zero": "zero motion",
                 "cv": "constant velocity (straight ahead)", "true": "true motion"}


def snippet_motion_table(reports: dict) -> Table | None:
    """Diagnostic (not in the paper): does each pose net read its snippet's own motion? Relative pose errors on
    the probe snippets (bss.evaluate.odometry); None when no experiment was evaluated on a probe split."""
    exps = [e for e in sorted(reports) if "n_rpe" in reports[e]["metrics"]]
    if not exps:
        return None
    csv_rows, md_rows = [], []
    for exp in exps:
        metrics = reports[exp]["metrics"]
        for model, label in MOTION_MODELS.items():
            if f"{model}_rpe_rot_spread_deg" not in metrics:
                continue
            head = {"Method": f"{exp}: {label}", "Test": reports[exp]["info"].get("test", MISSING),
                    "Pairs": metrics["n_rpe"]}
            values = {"Rotation error °": metrics.get(f"{model}_rpe_rot_deg"),
                      "Direction error °": metrics.get(f"{model}_rpe_dir_deg"),
                      "Rotation spread °": metrics[f"{model}_rpe_rot_spread_deg"]}
            csv_rows.append({**head, **{h: _num(v, 2) for h, v in values.items()}})
            md_rows.append({**head, **{h: _fmt(_num(v, 2), 2) for h, v in values.items()}})
    notes = [f"ours — {describe_data(e, reports[e]['info'])}" for e in exps] + [
        "each 3-frame probe snippet's two outputs T_{c->c-1}, T_{c->c+1} against the true poses: Rotation error is "
        "the angle of R_pred^T R_true (zero motion's is the true rotation's size), Direction error the angle "
        "between the predicted and true translations (scale-free; none for zero motion); means over the pairs",
        "Rotation spread: RMS angle between each snippet's predicted rotation and their mean (per pair): 0 for a "
        "net whose output does not depend on its input; the true motion's row gives the spread to read",
        "a pose net that reads each snippet's motion scores below both baselines; one that outputs the same "
        "step for every snippet scores like constant velocity (and still does so in Table IV's ATE)"]
    return Table("snippet_motion", "Diagnostic — does the pose net read each snippet's motion? (probe snippets, "
                 "not in the paper)", pd.DataFrame(csv_rows), _markdown(pd.DataFrame(md_rows)), notes)


def adaptation_table(reports: dict) -> Table | None:
    """Diagnostic (not in the paper): how much of the bootstrapped mean IoU the video's BatchNorm statistics alone
    give (the supervised net with them, AdaBN: bss.evaluate.experiment.VIDEO_STATISTICS); None when no
    experiment has that baseline."""
    exps = [e for e in sorted(reports) if "adabn_miou" in reports[e]["metrics"]]
    if not exps:
        return None
    csv_rows, md_rows = [], []
    for exp in exps:
        metrics = reports[exp]["metrics"]
        sup, adabn, boot = (metrics.get(f"{m}_miou") for m in ("sup", "adabn", "boot"))
        mode = reports[exp]["info"].get("training", {}).get("boot", {}).get("schedule", {}).get("batchnorm")
        head = {"Experiment": exp, "Student BatchNorm": mode or MISSING}
        values = {"Sup.": (sup, False), "AdaBN": (adabn, False), "Boot.": (boot, False),
                  "AdaBN - Sup.": (_diff(adabn, sup), True), "Boot. - Sup.": (_diff(boot, sup), True),
                  "Boot. - AdaBN": (_diff(boot, adabn), True)}
        csv_rows.append({**head, **{h: _num(v, 2) for h, (v, _) in values.items()}})
        md_rows.append({**head, **{h: _fmt(_num(v, 2), 2, signed) for h, (v, signed) in values.items()}})
    notes = [f"ours — {describe_data(e, reports[e]['info'])}" for e in exps] + [
        "mean IoU (%) on the test split: Sup., the supervised net (the teacher); AdaBN, the same weights with every "
        "BatchNorm layer's statistics re-estimated on the frames of evenly spaced video snippets (no training; "
        "what `bootstrap.batchnorm: reestimate` starts teacher and student from); Boot., the bootstrapped student",
        "Boot. - AdaBN is what stage 2's training adds beyond the video's statistics"]
    return Table("adaptation", "Diagnostic — the video's BatchNorm statistics and the bootstrapped gain (not in the "
                 "paper)", pd.DataFrame(csv_rows), _markdown(pd.DataFrame(md_rows)), notes)


def _diff(a, b):
    return None if a is None or b is None else a - b


def build_tables(reports: dict) -> list[Table]:
    """All four tables from loaded reports (see load_reports), and the diagnostics where evaluated."""
    diagnostics = [t for t in (adaptation_table(reports), snippet_motion_table(reports), consistency_table(reports))
                   if t is not None]
    return [table1(reports), table2(reports), table3(reports), table4(reports)] + diagnostics


def table_markdown(table: Table) -> str:
    """A table's Markdown section: title, the table, and its made-from lines."""
    lines = "\n".join(f"- {line}" for line in table.made_from)
    return f"### {table.title}\n\n{table.markdown}\n\nMade from:\n{lines}\n"


def write_tables(tables: list[Table], out_dir: str | Path) -> list[Path]:
    """Write <name>.csv and <name>.md for each table (atomic renames); returns the paths written."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for table in tables:
        for suffix, text in ((".csv", table.frame.to_csv(index=False)), (".md", table_markdown(table))):
            path = out_dir / f"{table.name}{suffix}"
            write_text_atomic(path, text)
            written.append(path)
    return written


def readme(tables: list[Table], figures: list[tuple[str, str]]) -> str:
    """reports/README.md: the four tables and the figures (caption, path relative to the README) on one page."""
    parts = ["# Results: the paper's Tables I–IV and figures", "",
             "Regenerated by `dvc repro` (stage `tabulate`) from `reports/metrics/*.json` and "
             "`reports/eval/*/info.json`. Rows whose *numbers* column says **paper** are the published numbers "
             "of Zhang & Leonard (IROS 2021); rows saying **ours** are this run's. Bootstrapped rows of Tables I "
             "and II are signed changes over the baseline row above them. The constant depth, zero motion and "
             "constant velocity rows are trivial predictors scored by the same protocol: a network that does not "
             "beat them learned nothing. Check each table's *Made from* lines: "
             "numbers from synthetic stand-ins or narrow models are not comparable to the paper's.", ""]
    parts += [table_markdown(t) for t in tables]
    if figures:
        parts += ["## Figures", ""]
        parts += [f"**{caption}**\n\n![{caption}]({path})\n" for caption, path in figures]
    return "\n".join(parts)


def figure_links(reports: dict, readme_path: str | Path, training_dir: str | Path | None = None
                 ) -> list[tuple[str, str]]:
    """(caption, path relative to the README) of each experiment's figures (from info.json) and of the
    training curves <training_dir>/<stage>.png of its stages that exist."""
    base = Path(readme_path).resolve().parent
    links = []
    for exp, report in reports.items():
        for fig in report["info"].get("figures", []):
            links.append((f"{exp}: {fig['caption']}", os.path.relpath(Path(fig["path"]).resolve(), base)))
    if training_dir is not None:
        for png in sorted(Path(training_dir).glob("*.png")):
            links.append((f"training curves: {png.stem}", os.path.relpath(png.resolve(), base)))
    return links
