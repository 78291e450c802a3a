"""End to end: the project copied into a fresh git repo runs `dvc repro` on the tiny profile, then the
commands a user types (`dvc exp run -S ...`, `dvc metrics diff`) rerun exactly the stages a change affects.

While the pipeline runs, every stage records which params it reads (BSS_RECORD_PARAMS, see bss.config), and
the test holds each stage to the params it declares in dvc.yaml, so DVC never misses a change.
"""
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from bench.paper_dryrun import copy_project

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
pytestmark = pytest.mark.skipif(shutil.which("dvc", path=str(BIN)) is None, reason="dvc not installed")


def _run(args, cwd, env):
    result = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True)
    if result.returncode:
        raise AssertionError(f"{' '.join(args)} failed ({result.returncode}):\n{result.stdout[-4000:]}\n"
                             f"{result.stderr[-4000:]}")
    return result.stdout


def _stages_run(output: str) -> set[str]:
    return set(re.findall(r"Running stage '([^']+)'", output))


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    """The tracked project in a new git repo, with the tiny profile as params.yaml, after `dvc repro`."""
    work = copy_project(tmp_path_factory.mktemp("e2e") / "bss")  # without the committed results it regenerates
    shutil.copy(ROOT / "profiles" / "tiny.yaml", work / "params.yaml")
    record = work.parent / "params_read"
    env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}", "BSS_RECORD_PARAMS": str(record),
           "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t",
           "GIT_COMMITTER_EMAIL": "t@t", "DVC_NO_ANALYTICS": "1"}
    _run([sys.executable, "-m", "bss.graph"], work, env)  # as a user does after editing params.yaml
    _run(["git", "init", "-q"], work, env)
    _run(["git", "add", "-A"], work, env)
    _run(["git", "commit", "-qm", "tiny"], work, env)
    output = _run(["dvc", "repro"], work, env)
    _run(["git", "add", "-A"], work, env)
    _run(["git", "commit", "-qm", "results"], work, env)
    return {"dir": work, "env": env, "repro": output, "record": record}


def test_repro_runs_every_stage_and_writes_the_tables(project):
    stages = set(yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"])
    assert _stages_run(project["repro"]) == stages
    work = project["dir"]
    for n in (1, 2, 3, 4):
        assert (work / "reports" / "tables" / f"table{n}.md").read_text().count("|") > 10
    metrics = json.loads((work / "reports" / "metrics" / "cs2k.json").read_text())
    assert 0.0 <= metrics["boot_miou"] <= 100.0 and metrics["boot_ate09_mean"] > 0  # IoU in percent


def test_the_run_records_each_stage_wall_time_and_training_speed(project):
    from bss.report.timings import read_rows
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    params = yaml.safe_load((project["dir"] / "params.yaml").read_text())
    rows = {r["stage"]: r for r in read_rows(project["dir"] / "reports" / "timings.csv")}
    assert set(rows) == set(stages)
    assert all(float(r["wall_s"]) > 0 for r in rows.values())
    cs2k = params["experiments"]["cs2k"]
    warmup = cs2k["bootstrap"].get("pose_warmup_steps", params["bootstrap"]["pose_warmup_steps"])
    expected_steps = {"supervise_cs": params["supervise"]["steps"],
                      "selfsup_k": cs2k["selfsup"].get("steps", params["selfsup"]["steps"]),
                      "bootstrap_cs2k": params["bootstrap"]["steps"] + warmup}
    for stage, steps in expected_steps.items():  # the loop's steps, warm-up included, and their rate
        assert int(rows[stage]["train_steps"]) == steps and float(rows[stage]["steps_per_s"]) > 0
        assert float(rows[stage]["train_s"]) <= float(rows[stage]["wall_s"])
    assert rows["tabulate"]["train_steps"] == rows["eval_cs2k"]["steps_per_s"] == ""  # no training there


def _covered(key: str, declared: list[str]) -> bool:
    return any(key == d or key.startswith(d + ".") for d in declared)


def test_each_stage_reads_only_the_params_it_declares(project):
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    by_command = {re.sub(r"^(python|\$\{launch\}) -m ", "", stage["cmd"]): name for name, stage in stages.items()}
    seen = {}
    for dump in project["record"].glob("*.json"):
        record = json.loads(dump.read_text())
        script, *args = record["argv"]  # `python -m stages.x` leaves the script's path in argv[0]
        command = " ".join([f"stages.{Path(script).stem}", *args])
        if command in by_command:
            seen.setdefault(by_command[command], set()).update(record["keys"])
    assert set(seen) >= {name for name, stage in stages.items() if stage.get("params")}
    for name, keys in seen.items():
        declared = [str(p) for p in stages[name].get("params", [])]
        undeclared = sorted(k for k in keys if not _covered(k, declared))
        assert not undeclared, f"stage {name} reads params it does not declare in dvc.yaml: {undeclared}"
        unused = sorted(d for d in declared if not any(_covered(k, [d]) for k in keys))
        assert not unused, f"stage {name} declares params it never reads: {unused}"


def test_default_weight_change_reruns_only_the_experiments_that_inherit_it(project):
    work, env = project["dir"], project["env"]
    output = _run(["dvc", "exp", "run", "-S", "weights.depth_prior=0.9"], work, env)
    # sun2sn and cs2k set their own depth_prior; the self-supervised ablation does not use it.
    assert _stages_run(output) == {"bootstrap_sn2sn", "bootstrap_cs2cs", "eval_sn2sn", "eval_cs2cs", "tabulate"}
    diff = _run(["dvc", "metrics", "diff", "--json"], work, env)
    changed = json.loads(diff)
    assert any(k.startswith("boot_") for k in changed.get("reports/metrics/sn2sn.json", {}))
    assert "reports/metrics/cs2k.json" not in changed
    shown = _run(["dvc", "exp", "show", "--no-pager", "--csv"], work, env)
    header, *rows = shown.splitlines()
    column = header.split(",").index("weights.depth_prior")
    assert "0.9" in {row.split(",")[column] for row in rows}

    # Reverting the weight trains nothing: the two bootstrapped stages come back from DVC's run cache (saved by
    # `dvc repro`), so only the evaluations rerun, and every metric is HEAD's again.
    committed = yaml.safe_load((ROOT / "profiles" / "tiny.yaml").read_text())["weights"]["depth_prior"]
    output = _run(["dvc", "exp", "run", "-S", f"weights.depth_prior={committed}"], work, env)
    assert _stages_run(output) == {"eval_sn2sn", "eval_cs2cs", "tabulate"}
    assert set(re.findall(r"Stage '([^']+)' is cached", output)) >= {"bootstrap_sn2sn", "bootstrap_cs2cs"}
    assert not any(json.loads(_run(["dvc", "metrics", "diff", "--json"], work, env)).get(f"reports/metrics/{exp}.json")
                   for exp in ("sn2sn", "cs2cs"))


def test_every_prepare_and_training_stage_is_saved_to_the_run_cache(project):
    """DVC saves a run to its run cache only when each uncached file of the stage is a metric or a plot; the
    `dvc repro` above must have saved every stage that takes longer than its evaluation."""
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    slow = {name for name, stage in stages.items()
            if stage["cmd"].split()[2] in ("stages.prepare", "stages.supervise", "stages.freeze", "stages.bootstrap",
                                            "stages.selfsup")}
    for name in slow:
        uncached = [path for out in stages[name]["outs"] if isinstance(out, dict)
                    for path, opts in out.items() if opts.get("cache") is False]
        assert not uncached, f"{name}: uncached outs {uncached} keep it out of the run cache; declare them as plots"
    saved = {yaml.safe_load(entry.read_text())["cmd"] for entry in (project["dir"] / ".dvc/cache/runs").rglob("*")
             if entry.is_file()}
    launch = yaml.safe_load((project["dir"] / "params.yaml").read_text())["launch"]  # as DVC interpolates it
    assert {stages[name]["cmd"].replace("${launch}", launch) for name in slow} <= saved


def _status_after(project, change) -> dict:
    """`dvc status --json` of the committed tiny run after `change(params)` edits params.yaml (then restored)."""
    work, env = project["dir"], project["env"]
    _run(["git", "checkout", "-q", "--", "."], work, env)
    _run(["dvc", "checkout", "-q"], work, env)
    params = yaml.safe_load((work / "params.yaml").read_text())
    change(params)
    (work / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    try:
        return json.loads(_run(["dvc", "status", "--json"], work, env))
    finally:
        _run(["git", "checkout", "-q", "--", "params.yaml"], work, env)


def test_experiment_weight_change_reruns_only_that_experiment(project):
    """What `-S experiments.cs2k.weights.depth_prior=0.5` changes, as `dvc status` sees it: bootstrap_cs2k alone
    (its evaluation and the tables follow it through their deps). The -S runs above ran a real experiment."""
    status = _status_after(project, lambda p: p["experiments"]["cs2k"]["weights"].update(depth_prior=0.5))
    assert status == {"bootstrap_cs2k": [{"changed deps": {"params.yaml": {"experiments.cs2k.weights": "modified"}}}]}


def test_experiment_schedule_change_reruns_only_that_experiments_stage(project):
    """`-S experiments.cs2k.bootstrap.steps=...` changes bootstrap_cs2k alone (eval_cs2k and tabulate follow
    through their deps), `-S experiments.cs2k.selfsup.steps=...` selfsup_k alone."""
    status = _status_after(project, lambda p: p["experiments"]["cs2k"]["bootstrap"].update(steps=3))
    assert status == {"bootstrap_cs2k": [{"changed deps": {"params.yaml": {"experiments.cs2k.bootstrap": "modified"}}}]}
    status = _status_after(project, lambda p: p["experiments"]["cs2k"]["selfsup"].update(steps=3))
    assert status == {"selfsup_k": [{"changed deps": {"params.yaml": {"experiments.cs2k.selfsup": "modified"}}}]}


def test_top_level_schedule_change_reruns_the_experiments_that_inherit_it(project):
    """cs2k sets its own pose warm-up: `-S bootstrap.pose_warmup_steps=...` changes the other three bootstraps;
    `-S bootstrap.steps=...`, inherited by all, changes all four."""
    status = _status_after(project, lambda p: p["bootstrap"].update(pose_warmup_steps=3))
    assert set(status) == {"bootstrap_sn2sn", "bootstrap_sun2sn", "bootstrap_cs2cs"}
    status = _status_after(project, lambda p: p["bootstrap"].update(steps=3))
    assert set(status) == {"bootstrap_sn2sn", "bootstrap_sun2sn", "bootstrap_cs2cs", "bootstrap_cs2k"}


from tests.pipeline_own_video import *  # noqa: E402,F401,F403  the user's own video, on this module's tiny run
