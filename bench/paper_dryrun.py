"""`make paper-dryrun`: every stage of the graph through `dvc repro` on full-size fixtures in the real datasets'
layouts (tests/fixtures_paper.py) with profiles/paper.yaml, then reports/scale.md and reports/scale.csv.
As the paper, stage 1 is given the public AdapNet++ checkpoints (here release zips in TF's format with the public
variable names, imported by bss.nets.import_adapnet) and trains depth alone.

The run overrides only step counts, split caps and checkpoint cadence (OVERRIDES), never a resolution, a
width or a batch size, so each stage's seconds per step, peak memory and prepared bytes per item are those
of the paper's configuration on this machine. From them the report extrapolates the full paper profile:
disk of data/prepared/ per dataset (bytes per item x the published item counts, PAPER_COUNTS), hours per stage
on this CPU, and GPU hours from reports/gpu.json (`make gpu-check`) where a GPU measured its throughput.

    python -m bench.paper_dryrun [--work DIR] [--keep]
    python -m bench.paper_dryrun --report-from DIR     # the report again from a kept run's DIR (no rerun)
"""
from __future__ import annotations

import argparse
import copy
import csv
import io
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the fixture writers live beside the adapter tests that check them
import fixtures_paper  # noqa: E402

from bench.common import NEEDED_SNIPPETS_PER_S  # noqa: E402

REPORT_MD, REPORT_CSV, GPU_JSON = ROOT / "reports" / "scale.md", ROOT / "reports" / "scale.csv", ROOT / "reports" / "gpu.json"
# What the dry run may change in profiles/paper.yaml: step counts, split caps, checkpoint cadence (and the roots).
STEPS = 2
SCHEDULE_OVERRIDES = {"steps": STEPS, "checkpoint_every": 1, "log_every": 1}
POSE_WARMUP_STEPS = 1
SPLIT_CAPS = {"cs": {"train": 2, "snippets": 4, "test": 1}, "cs416": {"train": 2},
              "k": {"snippets": 4, "test": 2, "test_depth": 3, "odom_09": 11, "odom_10": 11},
              "sn": {"train": 3, "snippets": 2, "test": 3},
              "sun": {"train": 2, "test": 2}}
# Items of each split in the real datasets under profiles/paper.yaml (where its number is a cap above them):
# vid2depth's Cityscapes snippets (2975 clips x 26 targets at skip 2), SfMLearner's KITTI snippets of both
# cameras (44,540), the ScanNet 25k val frames (the profile's previous count), the rest as the profile states.
TRAINING_SPLITS = ("train", "snippets")  # the rest are scored by the eval stages
PAPER_COUNTS = {"cs": {"snippets": 2975 * 26}, "k": {"snippets": 44_540}, "sn": {"test": 5436}}


def copy_project(dest: Path) -> Path:
    """The tracked project (and untracked files git does not ignore), without its committed results, in `dest`."""
    files = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                           capture_output=True, text=True, check=True).stdout.split()
    for name in files:
        if name.startswith(("reports/", "data/")) or not (ROOT / name).is_file():
            continue  # the committed results are what a run regenerates
        (dest / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / name, dest / name)
    return dest


def dryrun_params(paper: dict, raw: dict[str, Path], caps: dict = SPLIT_CAPS) -> dict:
    """profiles/paper.yaml (as a dict) pointed at the fixtures, with the dry run's step counts, split caps and
    checkpoint cadence, launched as one process (the CPU has no GPUs for torchrun's one per GPU); every other value
    (resolutions, widths, batch sizes, weights) is the paper's."""
    params = copy.deepcopy(paper)
    params["launch"] = "python"
    for cfg in params["datasets"].values():  # by source: cs and cs416 both read the Cityscapes fixture
        source = cfg["source"]
        if source in ("scannet", "sunrgbd") and source not in raw:  # a user with KITTI and Cityscapes only: the
            cfg["source"] = "none"                                    # indoor experiments are not run (bss.not_run)
        elif source in ("cityscapes", "sunrgbd"):
            cfg["root"] = str(raw[source])
        elif source == "kitti_raw":
            cfg["root"] = str(raw["kitti_raw"])
            cfg["options"].update(odometry_root=str(raw["kitti_odometry"]), semantics_root=str(raw["kitti_semantics"]),
                                  eigen_test_files=str(raw["eigen_test_files"]))  # the Eigen frames written: a cap
        elif source == "scannet":
            cfg["root"] = str(raw["scannet"] / "scannet_frames_25k")
            cfg["options"]["sequences_root"] = str(raw["scannet"] / "scans")
    ds = params["datasets"]
    for name, cap in caps.items():
        ds[name]["splits"] = {split: min(ds[name]["splits"][split], n) for split, n in cap.items()}
    for schedule in ("supervise", "bootstrap", "selfsup"):
        set_schedule(params, schedule, **SCHEDULE_OVERRIDES)
    set_schedule(params, "bootstrap", pose_warmup_steps=POSE_WARMUP_STEPS)
    return params


def import_releases(project: Path, params: dict, releases: Path) -> None:
    """For each dataset present whose `supervise.segmentation` names a checkpoint, the public AdapNet++ release of its
    classes (bss.data.classes.SOURCE_FAMILY: cs and cs416 take the Cityscapes one) as a zip in TF's format
    (tests/fixtures_paper.py: the public variable names and shapes, values of the right scale), imported by
    bss.nets.import_adapnet to that path in `project`, as a user does with the real releases."""
    from bss.data.classes import SOURCE_FAMILY
    from bss.nets.import_adapnet import import_adapnet

    zips = {}
    for dataset, checkpoint in params["supervise"]["segmentation"].items():
        source = params["datasets"][dataset]["source"]
        if checkpoint == "train" or source == "none":
            continue
        family, target = SOURCE_FAMILY[source], project / checkpoint
        if family not in zips:
            zips[family] = fixtures_paper.write_adapnet_release(releases / family, family)
        print(import_adapnet(zips[family], family, target.parent), flush=True)
        if target.name != "seg.pt":
            (target.parent / "seg.pt").rename(target)
    shutil.rmtree(releases, ignore_errors=True)


def set_schedule(params: dict, schedule: str, **values) -> None:
    """Set `values` in the top-level `schedule` and in each experiment's override of it that sets the same key
    (an experiment's own `bootstrap.pose_warmup_steps` would otherwise keep its paper-scale value)."""
    params[schedule].update(values)
    for exp in params["experiments"].values():
        overrides = exp.get(schedule) if schedule in ("bootstrap", "selfsup") else None
        for key in values:
            if overrides and key in overrides:
                overrides[key] = values[key]


def run_dvc(work: Path, targets: list[str]) -> float:
    """`dvc repro [targets]` in a fresh git repository at `work`; its wall time in seconds."""
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
           "DVC_NO_ANALYTICS": "1", "GIT_AUTHOR_NAME": "dryrun", "GIT_AUTHOR_EMAIL": "dryrun@localhost",
           "GIT_COMMITTER_NAME": "dryrun", "GIT_COMMITTER_EMAIL": "dryrun@localhost"}
    for args in (["git", "init", "-q"], ["git", "add", "-A"], ["git", "commit", "-qm", "paper dry run"]):
        subprocess.run(args, cwd=work, env=env, check=True, capture_output=True)
    start = time.perf_counter()
    result = subprocess.run(["dvc", "repro", *targets], cwd=work, env=env, capture_output=True, text=True)
    if result.returncode:
        raise RuntimeError(f"dvc repro {' '.join(targets)} failed in {work} ({result.returncode}):\n"
                           f"{result.stdout[-6000:]}\n{result.stderr[-6000:]}")
    return time.perf_counter() - start


def prepared_sizes(work: Path) -> dict[str, dict[str, dict]]:
    """{dataset: {split: {items, frames, bytes, bytes_per_item, bytes_per_frame}}} of data/prepared/ in `work`."""
    sizes = {}
    for manifest_path in sorted((work / "data" / "prepared").glob("*/manifest.json")):
        manifest, folder = json.loads(manifest_path.read_text()), manifest_path.parent
        sizes[folder.name] = {}
        for split, info in manifest["splits"].items():
            total = sum(p.stat().st_size for p in folder.glob(f"{split}_*.h5"))
            items, frames = int(info["count"]), int(info["count"]) * int(info["frames"])
            sizes[folder.name][split] = {"kind": info["kind"], "items": items, "frames": frames, "bytes": total,
                                         "bytes_per_item": total / items, "bytes_per_frame": total / frames}
    return sizes


LOADER_PASSES = 3  # passes over a split's (few) fixture snippets, each with other random crops


def loader_rates(work: Path, paper: dict) -> dict[str, float]:
    """{dataset: training snippets/s of one DataLoader worker} in `work`'s data/prepared/: SnippetDataset's
    __getitem__ (the shard's item read and decompressed) with the paper profile's augmentation (bootstrap.scale_max, flip), timed in a subprocess on one
    thread (a worker's share of the cores), after one untimed item."""
    code = (
        "import sys, time, torch\n"
        "torch.set_num_threads(1)\n"
        "from bss.data.snippets import SnippetDataset\n"
        "folder, scale, flip, passes = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])\n"
        "data = SnippetDataset(folder, 'snippets', augment=True, scale_max=scale, seed=0, flip=flip)\n"
        "data.set_epoch(0); data[0]\n"
        "start = time.perf_counter()\n"
        "for epoch in range(1, passes + 1):\n"
        "    data.set_epoch(epoch)\n"
        "    for i in range(len(data)): data[i]\n"
        "print(passes * len(data) / (time.perf_counter() - start))\n")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(work)}
    rates = {}
    for folder in sorted((work / "data" / "prepared").glob("*/manifest.json")):
        if "snippets" not in json.loads(folder.read_text())["splits"]:
            continue
        out = subprocess.run([sys.executable, "-c", code, str(folder.parent), str(paper["bootstrap"]["scale_max"]),
                              str(paper["bootstrap"]["flip"]), str(LOADER_PASSES)], cwd=work, env=env,
                             capture_output=True, text=True, check=True).stdout
        rates[folder.parent.name] = float(out.split()[-1])
    return rates


def stage_rows(work: Path) -> list[dict[str, str]]:
    with (work / "reports" / "timings.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def run_minutes(rows: list[dict[str, str]]) -> float:
    """Minutes from the first stage's start to the last stage's end (timings.csv: finish time and wall time)."""
    finished = [datetime.strptime(r["finished_utc"], "%Y-%m-%d %H:%M:%S").timestamp() for r in rows]
    return (max(finished) - min(f - float(r["wall_s"]) for f, r in zip(finished, rows))) / 60


def _kind(stage: str) -> str:
    return stage.split("_")[0]


def extrapolate(rows: list[dict], sizes: dict, paper: dict, gpu: dict | None) -> list[dict]:
    """Per stage: the dry run's figures and the full paper profile's hours on this CPU (and on the GPU, where
    reports/gpu.json measured that stage kind)."""
    out = []
    for r in rows:
        stage, kind, wall = r["stage"], _kind(r["stage"]), float(r["wall_s"])
        row = {"stage": stage, "wall_s": wall, "train_steps": r["train_steps"], "cpu_threads": r["cpu_threads"],
               "s_per_step": "",
               "peak_rss_mib": r["peak_rss_mib"], "worker_peak_rss_mib": r["worker_peak_rss_mib"],
               "cpu_hours_paper": "", "gpu_hours_paper": ""}
        if r["train_steps"]:
            row["gpu_hours_paper"] = "not measured"
            seconds = float(r["train_s"]) / int(r["train_steps"])
            steps = paper[kind]["steps"] + (paper[kind].get("pose_warmup_steps", 0) if kind == "bootstrap" else 0)
            row.update(s_per_step=round(seconds, 2), cpu_hours_paper=round(seconds * steps / 3600, 1))
            rate = _gpu_steps_per_s(gpu, stage)
            if rate:
                row["gpu_hours_paper"] = round(steps / rate / 3600, 2)
        elif kind in ("prepare", "eval"):  # seconds per item (fixed costs included) x the paper's items
            name = stage.split("_", 1)[1]
            dataset = name if kind == "prepare" else paper["experiments"][name]["test"]
            if dataset not in sizes:  # its source is none: the stage wrote "not run" placeholders
                row["cpu_hours_paper"] = "not run"
                out.append(row)
                continue
            splits = [s for s in sizes[dataset] if kind == "prepare" or s not in TRAINING_SPLITS]
            done = sum(sizes[dataset][s]["items"] for s in splits)
            total = sum(paper_items(paper, dataset, s) for s in splits)
            row["cpu_hours_paper"] = round(wall / done * total / 3600, 1)
        out.append(row)
    return out


def paper_items(paper: dict, dataset: str, split: str) -> int:
    return PAPER_COUNTS.get(dataset, {}).get(split, paper["datasets"][dataset]["splits"][split])


def _gpu_steps_per_s(gpu: dict | None, stage: str) -> float | None:
    """bf16 (else fp32) steps/s of a training stage in reports/gpu.json, when measured on CUDA: its own entry
    (a stage at another resolution than its kind's largest, e.g. bootstrap_cs2k) or its kind's."""
    if not gpu or not gpu.get("cuda"):
        return None
    cases = gpu.get("paper_scale", {})
    entry = cases.get(stage) or cases.get(_kind(stage), {})
    for precision in ("bf16", "fp32"):
        rate = (entry.get(precision) or {}).get("steps_per_s")
        if rate:
            return float(rate)
    return None


def disk(sizes: dict, paper: dict) -> list[dict]:
    """Per dataset and split: bytes per item measured, and data/prepared/ of the full paper profile."""
    rows = []
    for dataset, splits in sizes.items():
        for split, s in splits.items():
            items = paper_items(paper, dataset, split)
            rows.append({"dataset": dataset, "split": split, "kind": s["kind"], "bytes_per_item": round(s["bytes_per_item"]),
                         "bytes_per_frame": round(s["bytes_per_frame"]), "paper_items": items,
                         "paper_gib": round(s["bytes_per_item"] * items / 2**30, 2)})
    return rows


def markdown(stages: list[dict], disk_rows: list[dict], machine: str, minutes: float, gpu: dict | None,
             loader: dict[str, float], resolutions: dict[str, str], storages: str = "raw") -> str:
    gib = {}
    for r in disk_rows:
        gib[r["dataset"]] = gib.get(r["dataset"], 0.0) + r["paper_gib"]
    gpu_line = (f"GPU hours from reports/gpu.json ({gpu.get('machine', {}).get('gpu', 'a GPU')}, bf16 where it ran)."
                if gpu and gpu.get("cuda") else "GPU hours: not measured (reports/gpu.json holds no CUDA run; "
                "`make gpu-check` on a GPU writes it, and a rerun of `make paper-dryrun` fills them in).")
    lines = ["# The paper's scale: a dry run of every stage at the paper's resolutions, widths and batch sizes", "",
             "Written by `make paper-dryrun` (bench/paper_dryrun.py): `dvc repro` of the whole graph with",
             "profiles/paper.yaml on full-size fixtures in the real datasets' layouts (tests/fixtures_paper.py),",
             f"overriding only step counts ({STEPS} per stage, pose warm-up {POSE_WARMUP_STEPS}), split caps and the "
             "checkpoint cadence. Stage 1 is given the public AdapNet++ checkpoints (release zips in TF's format with the",
             "public variable names, imported by bss.nets.import_adapnet), so supervise_<ds> trains depth alone.",
             f"Machine: {machine}. The whole run took {minutes:.1f} min.", "",
             "## Per stage", "",
             f"s/step: the stage's training seconds over its steps ({STEPS}; bootstrap also {POSE_WARMUP_STEPS} pose",
             "warm-up step), the first step's allocator warm-up included. Peak memory: the stage's own process, and",
             "its largest worker (prepare pool, DataLoader) where it has one. Threads: the training loop's CPU threads,",
             "the free cores less the profile's DataLoader `workers`, at least 1.", "",
             "| stage | wall (s) | steps | threads | s/step | peak RSS (MiB) | largest worker (MiB) | paper profile: CPU hours | GPU hours |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in stages:
        lines.append(f"| {r['stage']} | {r['wall_s']:.1f} | {r['train_steps']} | {r['cpu_threads']} | {r['s_per_step']} | "
                     f"{r['peak_rss_mib']} | {r['worker_peak_rss_mib']} | {r['cpu_hours_paper']} | {r['gpu_hours_paper']} |")
    cpu_total = sum(r["cpu_hours_paper"] for r in stages if isinstance(r["cpu_hours_paper"], float))
    lines += ["", f"The paper profile on this CPU, every stage: about {cpu_total:,.0f} hours ({cpu_total / 24:,.0f} "
              "days) at the threads above; preparation and evaluation are extrapolated per item, their fixed costs "
              "(start-up, model loading) included, so they are upper bounds.",
              gpu_line, "", "## Prepared data", "",
              f"Bytes per item measured on the fixtures in the profile's storage ({storages}: bss.data.snippets; fixture",
              "images are smooth texture plus sensor noise, so real photographs may compress somewhat differently),",
              "times the paper's items.", "",
              "| dataset | split | kind | bytes / item | bytes / frame | paper items | paper GiB |",
              "|---|---|---|---:|---:|---:|---:|"]
    for r in disk_rows:
        lines.append(f"| {r['dataset']} | {r['split']} | {r['kind']} | {r['bytes_per_item']:,} | {r['bytes_per_frame']:,} | "
                     f"{r['paper_items']:,} | {r['paper_gib']} |")
    lines += ["", "data/prepared/ of the full paper profile: " + ", ".join(f"{d} {g:.1f} GiB" for d, g in gib.items())
              + f"; {sum(gib.values()):.1f} GiB in all (DVC's cache holds a second copy unless its link type is "
              "reflink, hardlink or symlink: docs/gpu.md).", "",
              "## The loader", "",
              "Training snippets per second of one DataLoader worker on one thread: the shards read, scaled, "
              "cropped and mirrored as the paper profile's bootstrap stage does (bench/paper_dryrun.py "
              f"`loader_rates`); a GPU at 25 steps/s of 4 snippets fed by 16 workers needs {NEEDED_SNIPPETS_PER_S:.2f} "
              "a worker.", "",
              "| dataset | resolution (WxH) | snippets/s per worker | workers for 100 snippets/s |",
              "|---|---|---:|---:|"]
    for dataset, rate in loader.items():
        lines.append(f"| {dataset} | {resolutions.get(dataset, '?')} | {rate:.1f} | {100 / rate:.1f} |")
    lines.append("")
    return "\n".join(lines)


def write_csv(path: Path, stages: list[dict]) -> None:
    text = io.StringIO()
    writer = csv.DictWriter(text, list(stages[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(stages)
    path.write_text(text.getvalue())


def dry_run(work: Path, targets: list[str], edit=None, **fixtures) -> tuple[Path, float]:
    """Fixtures (`fixtures`: write_all's sizes), project copy, the public AdapNet++ checkpoints that the paper profile
    gives stage 1 (import_releases) and `dvc repro targets` under `work`; `edit(params)` may change the dry run's
    params further (the reduced test's batch size). Returns (the project copy, seconds of dvc repro)."""
    raw = fixtures_paper.write_all(work / "raw", **fixtures)
    project = copy_project(work / "bss")
    paper = yaml.safe_load((ROOT / "profiles" / "paper.yaml").read_text())
    params = dryrun_params(paper, raw)
    if edit is not None:
        edit(params)
    (project / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    subprocess.run([sys.executable, "-m", "bss.graph"], cwd=project, check=True)  # the paper profile's own graph
    import_releases(project, params, work / "releases")
    return project, run_dvc(project, targets)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", help="folder for the fixtures and the project copy (default: a temporary one)")
    ap.add_argument("--keep", action="store_true", help="keep the work folder")
    ap.add_argument("--report-from", help="a kept run's work folder: write the report from it, run nothing")
    args = ap.parse_args(argv)
    if args.report_from:
        write_report(Path(args.report_from) / "bss")
        return 0
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="bss-paper-dryrun-"))
    try:
        project, _ = dry_run(work, [])
        write_report(project)
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    return 0


def write_report(project: Path) -> None:
    """reports/scale.md and reports/scale.csv from the dry run in `project` (and reports/gpu.json if present)."""
    paper = yaml.safe_load((ROOT / "profiles" / "paper.yaml").read_text())
    gpu = json.loads(GPU_JSON.read_text()) if GPU_JSON.exists() else None
    rows, sizes = stage_rows(project), prepared_sizes(project)
    stages = extrapolate(rows, sizes, paper, gpu)
    machine = f"{rows[0]['machine']}, {rows[0]['cpu_model']}"
    minutes = run_minutes(rows)
    resolutions = {ds: f"{cfg['width']}x{cfg['height']}" for ds, cfg in paper["datasets"].items()}
    storages = ", ".join(sorted({f"storage {cfg.get('storage', 'raw')}" for cfg in paper["datasets"].values()}))
    REPORT_MD.write_text(markdown(stages, disk(sizes, paper), machine, minutes, gpu, loader_rates(project, paper),
                                  resolutions, storages))
    write_csv(REPORT_CSV, stages)
    print(f"paper-dryrun: {REPORT_MD}, {REPORT_CSV} (the run: {minutes:.1f} min)")


if __name__ == "__main__":
    raise SystemExit(main())
