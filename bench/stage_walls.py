"""`make stage-walls OLD=<commit>`: the wall time of training stages, compilation and start-up included, at their
default step counts, for the code of an older commit against this one's, in one sitting on this machine, on the
same inputs. Writes reports/stage_walls.csv and prints the ratios (README, "Benchmarks").

Each version runs in a git worktree of its commit (this one's: HEAD, so commit first) under --work, with the
inputs of each stage (its data/ and models/ dependencies in that version's dvc.yaml) linked to this checkout's,
so both train on the same prepared data and the same supervised checkpoints; each runs its own dvc.yaml command
and params.yaml. The versions take turns stage by stage (old, new, next stage), so that a slow spell of a shared
machine falls on both. Needs this checkout's inputs (`make repro` first). Outputs stay in the worktrees; nothing
of this checkout is written but the report.
"""
from __future__ import annotations

import argparse
import csv
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "reports" / "stage_walls.csv"
# the stage kinds whose code issue 23 changed; the supervised stages run none of it
STAGES = ("bootstrap_sn2sn", "bootstrap_sun2sn", "bootstrap_cs2cs", "bootstrap_cs2k", "selfsup_k", "selfsup_sn")
INPUT_ROOTS = ("data/", "models/")


def _git(*args: str, cwd: Path = ROOT) -> str:
    return subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True, text=True).stdout.strip()


def remove_worktree(path: Path) -> None:
    """Remove the worktree at `path` and whatever is left of its folder."""
    subprocess.run(["git", "worktree", "remove", "--force", str(path)], cwd=ROOT, capture_output=True)
    shutil.rmtree(path, ignore_errors=True)


def worktree(commit: str, path: Path) -> Path:
    """A detached worktree of `commit` at `path` (replacing one left there)."""
    if path.exists():
        remove_worktree(path)
    _git("worktree", "add", "--detach", "--force", str(path), commit)
    return path


def stage_spec(tree: Path, stage: str) -> dict:
    """{"cmd", "deps"} of `stage` in the dvc.yaml of `tree`; a stage it does not have is an error naming both."""
    stages = yaml.safe_load((tree / "dvc.yaml").read_text())["stages"]
    if stage not in stages:
        raise SystemExit(f"{tree / 'dvc.yaml'}: no stage {stage!r}; it has {sorted(stages)}")
    return stages[stage]


def link_inputs(tree: Path, spec: dict) -> None:
    """Link the stage's data/ and models/ dependencies in `tree` to this checkout's (which must have them)."""
    for dep in spec["deps"]:
        dep = str(dep)
        if not dep.startswith(INPUT_ROOTS):
            continue
        source = ROOT / dep
        if not source.exists():
            raise SystemExit(f"{source}: missing; run `make repro` first (stage walls train on this checkout's inputs)")
        target = tree / dep
        target.parent.mkdir(parents=True, exist_ok=True)
        if target.is_symlink() or target.exists():
            continue
        target.symlink_to(source, target_is_directory=source.is_dir())


def run_stage(tree: Path, stage: str) -> float:
    """Wall seconds of the stage's command in `tree`, with this environment's Python; its output is left there."""
    spec = stage_spec(tree, stage)
    link_inputs(tree, spec)
    cmd = spec["cmd"]
    program, _, rest = cmd.partition(" ")
    if program not in ("python", "${launch}"):  # one process here, whatever params.yaml's launcher
        raise SystemExit(f"{tree / 'dvc.yaml'}: stage {stage!r} does not start with `python ` or `${{launch}} `: "
                         f"{cmd!r}")
    start = time.perf_counter()
    done = subprocess.run(f"{sys.executable} {rest}", shell=True, cwd=tree, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{stage} in {tree} failed ({done.returncode}):\n{done.stderr[-3000:]}")
    return seconds


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old", required=True, help="the older commit (e.g. the main before a change)")
    parser.add_argument("--stages", nargs="+", default=list(STAGES))
    parser.add_argument("--work", type=Path, default=None, help="where the worktrees go (default: a temp folder)")
    args = parser.parse_args(argv)
    if _git("status", "--porcelain", "--untracked-files=no"):
        raise SystemExit("uncommitted changes: the new side runs HEAD, so commit them first")
    work = args.work or Path(tempfile.mkdtemp(prefix="bss-stage-walls-"))
    versions = {"old": _git("rev-parse", "--short", args.old), "new": _git("rev-parse", "--short", "HEAD")}
    trees = {name: worktree(commit, work / name) for name, commit in versions.items()}
    rows = []
    try:
        for stage in args.stages:
            seconds = {}
            for name, tree in trees.items():
                seconds[name] = run_stage(tree, stage)
                print(f"{stage} {name} ({versions[name]}): {seconds[name]:.1f} s", flush=True)
            rows.append({"stage": stage, "old_commit": versions["old"], "new_commit": versions["new"],
                         "old_s": round(seconds["old"], 1), "new_s": round(seconds["new"], 1),
                         "speedup": round(seconds["old"] / seconds["new"], 3)})
    finally:
        for tree in trees.values():
            remove_worktree(tree)
    boot = [r for r in rows if r["stage"].startswith("bootstrap_")]
    if boot:
        old, new = sum(r["old_s"] for r in boot), sum(r["new_s"] for r in boot)
        rows.append({"stage": "bootstrap_* together", "old_commit": versions["old"], "new_commit": versions["new"],
                     "old_s": round(old, 1), "new_s": round(new, 1), "speedup": round(old / new, 3)})
    OUT.parent.mkdir(parents=True, exist_ok=True)
    with OUT.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    for r in rows:
        print(f"{r['stage']:>22}: {r['old_s']:7.1f} s -> {r['new_s']:7.1f} s ({r['speedup']:.2f}x)")
    print(f"wrote {OUT.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
