"""bss.seeds (seed spread and verdicts) on hand-made records, its reading of a saved `dvc exp show --json`, and
stages.seeds (`make seeds`) end to end in a toy DVC repo.

tests/data/dvc_exp_show_seeds.json is `dvc exp show --json` (DVC 3.67) of `toy_repo` after
`dvc exp run --temp -n seed1 -S seed=1`, the same for seed 2, `dvc exp run --temp -n prior003
-S weights.depth_prior=0.03` (not a seed replicate) and `dvc exp run --queue -n seed3 -S seed=3` (left queued):
[0] is the workspace row, [1] HEAD (branch main) with those four experiments.
"""
from __future__ import annotations

import copy
import csv
import io
import json
import subprocess
import sys
from pathlib import Path

import pytest

from bss import seeds
from stages import seeds as seeds_stage

SAMPLE = Path(__file__).parent / "data" / "dvc_exp_show_seeds.json"

# The toy pipeline: `prepare` reads datasets.k (and logs each run of it), `train` reads seed and weights and
# writes the project's metrics files with numbers that are simple functions of the seed.
PREPARE = """\
import pathlib, sys
pathlib.Path("data").mkdir(exist_ok=True)
pathlib.Path("data/prepared.txt").write_text("world")
with open(sys.argv[1], "a") as log:
    log.write("prepared\\n")
"""
TRAIN = """\
import json, pathlib, yaml
p = yaml.safe_load(open("params.yaml"))
s, w = p["seed"], p["weights"]["depth_prior"]
pathlib.Path("reports/metrics").mkdir(parents=True, exist_ok=True)
cs2k = {"sup_miou": 19.0 + s, "boot_miou": 19.5 + 2 * s, "sup_abs_rel": 0.3, "boot_abs_rel": 0.29 + 0.01 * s,
        "self_abs_rel": 0.48, "boot_ate09_mean": 0.16, "self_ate09_mean": 0.13, "depth_prior": w}
sn2sn = {"sup_miou": 26.0, "boot_miou": 26.0 + 0.1 * s * s}
json.dump(cs2k, open("reports/metrics/cs2k.json", "w"))
json.dump(sn2sn, open("reports/metrics/sn2sn.json", "w"))
"""


def sh(*cmd, cwd) -> str:
    return subprocess.run(cmd, cwd=cwd, check=True, text=True, stdout=subprocess.PIPE).stdout


def dvc(*args, cwd) -> str:
    return sh(sys.executable, "-m", "dvc", *args, cwd=cwd)


def _commit_run(root: Path, message: str) -> None:
    dvc("repro", "-q", cwd=root)
    sh("git", "add", ".", cwd=root)
    sh("git", "commit", "-q", "-m", message, cwd=root)


def _toy(root: Path, files: dict[str, str]) -> Path:
    """A new git + DVC repo holding `files` ({name: text}, dvc.yaml among them), run and committed at seed 0."""
    root.mkdir(parents=True, exist_ok=True)
    sh("git", "init", "-q", "-b", "main", cwd=root)
    sh("git", "config", "user.email", "toy@example.com", cwd=root)
    sh("git", "config", "user.name", "toy", cwd=root)
    dvc("init", "-q", cwd=root)
    for name, text in files.items():
        (root / name).write_text(text)
    _commit_run(root, "seed 0")
    return root


def toy_repo(root: Path, prepare_log: Path) -> Path:
    """A git + DVC repo with the toy pipeline run and committed at seed 0 (about 3 s)."""
    py = sys.executable
    return _toy(root, {
        "params.yaml": "seed: 0\ndatasets:\n  k: {seed: 12}\nweights:\n  depth_prior: 0.08\n",
        "prepare.py": PREPARE, "train.py": TRAIN, "dvc.yaml": f"""\
stages:
  prepare:
    cmd: {py} prepare.py {prepare_log}
    deps: [prepare.py]
    params: [datasets.k]
    outs: [data/prepared.txt]
  train:
    cmd: {py} train.py
    deps: [train.py, data/prepared.txt]
    params: [seed, weights]
    metrics: [reports/metrics/cs2k.json: {{cache: false}}, reports/metrics/sn2sn.json: {{cache: false}}]
"""})


# The project's shape of a training stage: a cached model and an uncached curve declared as a plot (so DVC saves
# its runs to the run cache), logging each run; the evaluation writes the metrics from the model.
TRAIN_MODEL = """\
import pathlib, sys, yaml
s = yaml.safe_load(open("params.yaml"))["seed"]
pathlib.Path("model.txt").write_text(str(s))
pathlib.Path("reports").mkdir(exist_ok=True)
pathlib.Path("reports/curve.tsv").write_text(f"step\\tloss\\n0\\t{1 + s}\\n")
with open(sys.argv[1], "a") as log:
    log.write(f"trained seed {s}\\n")
"""
EVALUATE = """\
import json, pathlib
s = int(pathlib.Path("model.txt").read_text())
pathlib.Path("reports/metrics").mkdir(parents=True, exist_ok=True)
json.dump({"sup_miou": 19.0, "boot_miou": 19.5 + s}, open("reports/metrics/cs2k.json", "w"))
"""


def toy_repo_with_training(root: Path, train_log: Path) -> Path:
    """A git + DVC repo with a train stage (model + plot) and an evaluate stage, run and committed at seed 0."""
    py = sys.executable
    return _toy(root, {"params.yaml": "seed: 0\n", "train.py": TRAIN_MODEL, "evaluate.py": EVALUATE, "dvc.yaml": f"""\
stages:
  train:
    cmd: {py} train.py {train_log}
    deps: [train.py]
    params: [seed]
    outs: [model.txt]
    plots: [reports/curve.tsv: {{cache: false}}]
  evaluate:
    cmd: {py} evaluate.py
    deps: [evaluate.py, model.txt]
    metrics: [reports/metrics/cs2k.json: {{cache: false}}]
"""})


def record(seed, exp, **metrics):
    return {"seed": seed, "exp": exp, "run": f"seed{seed}", "metrics": metrics}


# ---------------------------------------------------------------- pure functions on hand-made records

class TestSpread:
    def test_mean_and_sample_sd(self):
        s = seeds.spread([10.0, 12.0, 14.0])  # mean 12; sd sqrt((4 + 0 + 4) / 2) = 2
        assert (s.n, s.mean, s.sd) == (3, pytest.approx(12.0), pytest.approx(2.0))

    def test_one_value_has_no_sd(self):
        assert seeds.spread([0.3]) == seeds.Spread(1, 0.3, None)

    def test_no_values(self):
        with pytest.raises(ValueError, match="no values"):
            seeds.spread([])


class TestVerdict:
    def test_holds_when_mean_gain_exceeds_sd(self):
        assert seeds.verdict(seeds.Spread(3, 3.0, 1.0)) == "holds: mean gain > sd"

    def test_mean_equal_to_sd_does_not_hold(self):
        assert seeds.verdict(seeds.Spread(3, 1.0, 1.0)) == "does not hold"

    def test_a_loss_does_not_hold(self):
        assert seeds.verdict(seeds.Spread(4, -2.0, 0.5)) == "does not hold"

    def test_fewer_than_three_seeds_is_undecided(self):
        assert seeds.verdict(seeds.Spread(2, 5.0, 0.1)) == "undecided: 2 seeds, a gain needs >= 3"
        assert seeds.verdict(seeds.Spread(1, 5.0, None)) == "undecided: 1 seed, a gain needs >= 3"


# Three seeds of cs2k. mean IoU: sup 10, 12, 14; boot 13, 14, 18 -> boot - sup = 3, 2, 4: mean 3, sd 1, holds.
# AbsRel (lower is better): sup 0.30, 0.32, 0.34; boot 0.29, 0.33, 0.31 -> boot - sup = -0.01, +0.01, -0.03:
# gain 0.01, -0.01, 0.03: mean 0.01, sd 0.02, does not hold. self AbsRel only at seeds 0 and 1: 0.5, 0.4 ->
# boot - self = -0.21, -0.07: mean -0.14, sd 0.099, two seeds: undecided.
CS2K = [
    record(0, "cs2k", sup_miou=10.0, boot_miou=13.0, sup_abs_rel=0.30, boot_abs_rel=0.29, self_abs_rel=0.5,
           n_test=64),
    record(1, "cs2k", sup_miou=12.0, boot_miou=14.0, sup_abs_rel=0.32, boot_abs_rel=0.33, self_abs_rel=0.4,
           n_test=64),
    record(2, "cs2k", sup_miou=14.0, boot_miou=18.0, sup_abs_rel=0.34, boot_abs_rel=0.31, n_test=64),
]
SN2SN = [record(0, "sn2sn", sup_miou=26.0, boot_miou=26.5), record(1, "sn2sn", sup_miou=27.0, boot_miou=27.1)]


class TestTables:
    def test_summary(self):
        s = seeds.summary(CS2K)
        assert list(s) == ["sup_miou", "boot_miou", "sup_abs_rel", "self_abs_rel", "boot_abs_rel"]  # KEYS order
        assert (s["boot_miou"].mean, s["boot_miou"].sd) == (pytest.approx(15.0), pytest.approx(2.6457513))
        assert (s["self_abs_rel"].n, s["self_abs_rel"].mean) == (2, pytest.approx(0.45))

    def test_gains_are_paired_per_seed_and_signed_by_direction(self):
        got = {(c.boot, c.ref): (diff, gain) for c, diff, gain in seeds.gains(CS2K)}
        assert set(got) == {("boot_miou", "sup_miou"), ("boot_abs_rel", "sup_abs_rel"),
                            ("boot_abs_rel", "self_abs_rel")}
        diff, gain = got["boot_miou", "sup_miou"]
        assert (diff.mean, diff.sd, gain.mean) == (pytest.approx(3.0), pytest.approx(1.0), pytest.approx(3.0))
        diff, gain = got["boot_abs_rel", "sup_abs_rel"]
        assert (diff.mean, gain.mean, gain.sd) == (pytest.approx(-0.01), pytest.approx(0.01), pytest.approx(0.02))
        diff, gain = got["boot_abs_rel", "self_abs_rel"]
        assert (diff.n, diff.mean, diff.sd) == (2, pytest.approx(-0.14), pytest.approx(0.14 / 2 ** 0.5))

    def test_markdown(self):
        md = seeds.seeds_markdown(CS2K + SN2SN)
        cs2k, sn2sn = md.split("## cs2k (seeds 0, 1, 2)")[1].split("## sn2sn (seeds 0, 1)")
        assert "| supervised mean IoU (%) | 12.00 ± 2.00 | 3 |" in cs2k
        assert "| self-supervised AbsRel | 0.4500 ± 0.0707 | 2 |" in cs2k
        assert ("| bootstrapped mean IoU (%) vs supervised (higher is better) | +3.00 ± 1.00 | 3 "
                "| holds: mean gain > sd |") in cs2k
        assert ("| bootstrapped AbsRel vs supervised (lower is better) | -0.0100 ± 0.0200 | 3 "
                "| does not hold |") in cs2k
        assert ("| bootstrapped AbsRel vs self-supervised (lower is better) | -0.1400 ± 0.0990 | 2 "
                "| undecided: 2 seeds, a gain needs >= 3 |") in cs2k
        assert "| bootstrapped mean IoU (%) | 26.80 ± 0.42 | 2 |" in sn2sn
        assert "AbsRel" not in sn2sn

    def test_the_vote_ceiling_is_reported_beside_the_gain_it_bounds(self):
        # consistency_vote_miou_gain: what obeying every vote of the neighbours would add to the teacher's mean IoU
        group = [record(s, "cs2k", sup_miou=20.0, boot_miou=20.0 + g, consistency_vote_miou_gain=c)
                 for s, (g, c) in enumerate([(0.1, 0.3), (0.0, 0.2), (-0.1, 0.4)])]
        md = seeds.seeds_markdown(group)
        assert ("| consistency diagnostic: mean IoU gain of obeying every vote, the ceiling of L_sc here (points) "
                "| 0.3000 ± 0.1000 | 3 |") in md
        assert "| bootstrapped mean IoU (%) vs supervised (higher is better) | +0.00 ± 0.10 | 3 | does not hold |" in md

    def test_targets_come_first_with_their_verdicts_and_the_dropped_ones_marked(self):
        # cs2k's pose targets over 3 seeds: boot ATE 09 0.03, 0.02, 0.04 against straight ahead's 0.04 (gain
        # 0.01, 0.02, 0: mean 0.01 = sd: does not hold); the self-supervised net 0.05, 0.06, 0.07 (a dropped target)
        group = [record(s, "cs2k", sup_miou=20.0, boot_miou=21.0 + s, boot_ate09_mean=b, self_ate09_mean=f,
                        cv_ate09_mean=0.04) for s, (b, f) in enumerate([(0.03, 0.05), (0.02, 0.06), (0.04, 0.07)])]
        md = seeds.seeds_markdown(group)
        table = md.split("## Targets")[1].split("## cs2k")[0]
        assert ("| cs2k | bootstrapped mean IoU (%) vs supervised (higher is better) | +2.00 ± 1.00 | 3 "
                "| holds: mean gain > sd | target |") in table
        assert ("| cs2k | bootstrapped ATE 09 vs constant velocity (lower is better) | -0.0100 ± 0.0100 | 3 "
                "| does not hold | target |") in table
        assert ("| cs2k | bootstrapped ATE 09 vs self-supervised (lower is better) | -0.0300 ± 0.0100 | 3 "
                "| holds: mean gain > sd | target |") in table
        assert ("| cs2k | self-supervised ATE 09 vs constant velocity (lower is better) | +0.0200 ± 0.0100 | 3 "
                "| does not hold | reported, not a target |") in table
        assert "ATE 10" not in table and "sn2sn" not in table  # no numbers, no row

    def test_markdown_needs_records(self):
        with pytest.raises(ValueError, match="no seed records"):
            seeds.seeds_markdown([])

    def test_csv(self):
        rows = list(csv.reader(io.StringIO(seeds.seeds_csv(SN2SN + CS2K))))
        assert rows[0] == ["exp", "seed", "run", "sup_miou", "boot_miou", "sup_abs_rel", "self_abs_rel",
                           "boot_abs_rel"]
        assert rows[1] == ["cs2k", "0", "seed0", "10.0", "13.0", "0.3", "0.5", "0.29"]
        assert rows[3] == ["cs2k", "2", "seed2", "14.0", "18.0", "0.34", "", "0.31"]  # no self run at seed 2
        assert rows[4] == ["sn2sn", "0", "seed0", "26.0", "26.5", "", "", ""]
        assert len(rows) == 6


# ---------------------------------------------------------------- reading `dvc exp show --json`

class TestExpShow:
    def test_saved_sample(self):
        records = seeds.records_from_exp_show(json.loads(SAMPLE.read_text()))
        # the baseline (branch main, seed 0) and seed1, seed2; not prior003 (other params) nor queued seed3
        assert [(r["exp"], r["seed"], r["run"]) for r in records] == [
            ("cs2k", 0, "main"), ("cs2k", 1, "seed1"), ("cs2k", 2, "seed2"),
            ("sn2sn", 0, "main"), ("sn2sn", 1, "seed1"), ("sn2sn", 2, "seed2")]
        assert records[2]["metrics"]["boot_miou"] == 23.5  # 19.5 + 2 * 2
        assert records[5]["metrics"] == {"sup_miou": 26.0, "boot_miou": pytest.approx(26.4)}

    def test_unfinished_experiments_are_left_out(self):
        # A running queue task shows whatever metrics files its temp copy holds so far.
        show = json.loads(SAMPLE.read_text())
        seed3 = next(g for g in show[1]["experiments"] if g["name"] == "seed3")
        seed3["executor"]["state"] = "running"
        seed3["revs"][0]["data"]["metrics"] = show[1]["data"]["metrics"]
        assert {r["seed"] for r in seeds.records_from_exp_show(show)} == {0, 1, 2}
        seed3["executor"]["state"] = "success"
        assert {r["seed"] for r in seeds.records_from_exp_show(show)} == {0, 1, 2, 3}

    def test_a_seed_run_twice_counts_once_the_newest(self):
        show = json.loads(SAMPLE.read_text())
        groups = show[1]["experiments"]
        twin = copy.deepcopy(next(g for g in groups if g["name"] == "seed1"))
        twin["revs"][0]["name"] = "seed1-older"  # listed after seed1, as DVC lists an older run
        twin["revs"][0]["data"]["metrics"]["reports/metrics/cs2k.json"]["data"]["boot_miou"] = -1.0
        groups.append(twin)
        runs = {(r["exp"], r["seed"]): r["run"] for r in seeds.records_from_exp_show(show)}
        assert runs["cs2k", 1] == runs["sn2sn", 1] == "seed1"

    def test_replicates_need_the_same_code(self):
        show = json.loads(SAMPLE.read_text())
        show[1]["data"]["deps"]["train.py"]["hash"] = "0" * 32  # HEAD's code differs from its experiments'
        assert {r["run"] for r in seeds.records_from_exp_show(show)} == {"main"}

    def test_outputs_and_metrics_are_not_code(self):
        # A stage's outputs and the metrics files (tabulate's deps) differ between seeds by design.
        show = json.loads(SAMPLE.read_text())
        seed1 = next(g for g in show[1]["experiments"] if g["name"] == "seed1")["revs"][0]["data"]
        seed1["deps"]["data/prepared.txt"]["hash"] = "1" * 32
        for entry in (show[1]["data"], seed1):
            entry["deps"]["reports/metrics/cs2k.json"] = {"hash": entry["rev"], "size": 1, "nfiles": None}
        assert {r["run"] for r in seeds.records_from_exp_show(show)} == {"main", "seed1", "seed2"}

    def test_experiments_of_an_earlier_commit_with_the_same_code(self):
        # HEAD is a new commit that changed no dependency (e.g. the seed tables); its experiments are in its parent.
        show = json.loads(SAMPLE.read_text())
        parent = copy.deepcopy(show[1])
        parent["rev"], parent["name"] = "f" * 40, None
        show[1]["experiments"] = None
        show.append(parent)
        assert {r["run"] for r in seeds.records_from_exp_show(show)} == {"main", "seed1", "seed2"}

    def test_other_params_are_another_experiment(self):
        # prior003 changes a weight (left out, as in the sample); an experiment without a seed is left out too.
        show = json.loads(SAMPLE.read_text())
        seed2 = next(g for g in show[1]["experiments"] if g["name"] == "seed2")["revs"][0]["data"]
        del seed2["params"]["params.yaml"]["data"]["seed"], seed2["params"]["params.yaml"]["data"]["weights"]
        assert {r["run"] for r in seeds.records_from_exp_show(show)} == {"main", "seed1"}

    def test_a_commit_expected(self):
        with pytest.raises(ValueError, match=r"no commit in it \(expected HEAD first\)"):
            seeds.records_from_exp_show(json.loads(SAMPLE.read_text())[:1])  # the workspace row alone
        with pytest.raises(ValueError, match="expected a list"):
            seeds.records_from_exp_show({"rev": "main"})

    def test_seed_must_be_an_integer(self):
        show = json.loads(SAMPLE.read_text())
        show[1]["data"]["params"]["params.yaml"]["data"]["seed"] = "0"
        with pytest.raises(ValueError, match=r"HEAD \(d248b57\): params.yaml `seed` is '0', expected an integer"):
            seeds.records_from_exp_show(show)


# ---------------------------------------------------------------- `make seeds` in a toy repo

def test_make_seeds_runs_experiments_and_writes_tables(tmp_path, monkeypatch):
    log = tmp_path / "prepare_runs.log"
    repo = toy_repo(tmp_path / "repo", log)
    monkeypatch.chdir(repo)
    seeds_stage.main(["--seeds", "1", "2"])
    assert sorted(dvc("exp", "list", "--name-only", cwd=repo).split()) == ["seed1", "seed2"]
    assert log.read_text() == "prepared\n"  # the seeds reused the prepare stage (its params did not change)
    rows = list(csv.DictReader(open(repo / "reports/seeds.csv")))
    assert [(r["exp"], r["seed"], r["run"]) for r in rows] == [
        ("cs2k", "0", "main"), ("cs2k", "1", "seed1"), ("cs2k", "2", "seed2"),
        ("sn2sn", "0", "main"), ("sn2sn", "1", "seed1"), ("sn2sn", "2", "seed2")]
    assert [float(r["boot_miou"]) for r in rows[:3]] == [19.5, 21.5, 23.5]
    md = (repo / "reports/seeds.md").read_text()
    # boot - sup mean IoU = 0.5 + s: 0.5, 1.5, 2.5 (mean 1.5, sd 1); AbsRel = -0.01 + 0.01 s (mean 0, sd 0.01)
    assert "| bootstrapped mean IoU (%) vs supervised (higher is better) | +1.50 ± 1.00 | 3 | holds" in md
    assert "| bootstrapped AbsRel vs supervised (lower is better) | +0.0000 ± 0.0100 | 3 | does not hold |" in md

    # Committing the tables changes no dependency, so the next call finds seeds 1 and 2 in HEAD's parent and
    # runs seed 3 alone; its own tables, committed and since changed, are not uncommitted changes to it.
    sh("git", "add", "reports/seeds.csv", "reports/seeds.md", cwd=repo)
    sh("git", "commit", "-q", "-m", "seed tables", cwd=repo)
    (repo / "reports/seeds.md").write_text("stale\n")
    seeds_stage.main(["--seeds", "1", "2", "3"])
    assert dvc("exp", "list", "--name-only", cwd=repo).split() == ["seed3"]  # HEAD's own experiments
    assert (repo / "reports/seeds.md").read_text().startswith("# Seed spread")
    rows = list(csv.DictReader(open(repo / "reports/seeds.csv")))
    assert [(r["seed"], r["run"]) for r in rows[:4]] == [("0", "main"), ("1", "seed1"), ("2", "seed2"),
                                                          ("3", "seed3")]

    # Twelve commits that change no dependency later, the seeds are still found (`dvc exp show -n 10` lost them).
    for n in range(12):
        (repo / "NOTES.md").write_text(f"note {n}\n")
        sh("git", "add", "NOTES.md", cwd=repo)
        sh("git", "commit", "-q", "-m", f"note {n}", cwd=repo)
    seeds_stage.main(["--seeds", "1", "2", "3"])
    assert dvc("exp", "list", "--name-only", cwd=repo).split() == []  # nothing ran
    assert len(list(csv.DictReader(open(repo / "reports/seeds.csv")))) == len(rows)


def test_make_seeds_refuses_what_seed_0_does_not_hold(tmp_path, monkeypatch):
    repo = toy_repo(tmp_path / "repo", tmp_path / "prepare_runs.log")
    monkeypatch.chdir(repo)
    with open(repo / "train.py", "a") as f:
        f.write("# edited\n")
    with pytest.raises(ValueError, match=r"uncommitted changes to train.py.*commit first"):
        seeds_stage.main(["--seeds", "1"])
    sh("git", "commit", "-q", "-am", "edit without repro", cwd=repo)
    with pytest.raises(ValueError, match=r"dvc status.*not up to date.*make repro"):
        seeds_stage.main(["--seeds", "1"])
    with pytest.raises(ValueError, match="each seed once"):
        seeds_stage.main(["--seeds", "1", "1"])
    assert dvc("exp", "list", "--name-only", cwd=repo).split() == []


def test_make_seeds_after_a_change_reruns_only_what_it_changes(tmp_path, monkeypatch):
    """A commit that changes the evaluation alone makes every seed's run a new experiment, and yet no seed trains
    again: each seed's training comes from DVC's run cache, saved when that seed first ran."""
    log = tmp_path / "train_runs.log"
    repo = toy_repo_with_training(tmp_path / "repo", log)
    monkeypatch.chdir(repo)
    seeds_stage.main(["--seeds", "1", "2"])
    assert log.read_text() == "trained seed 0\ntrained seed 1\ntrained seed 2\n"
    with open(repo / "evaluate.py", "a") as f:
        f.write("# edited\n")
    _commit_run(repo, "another evaluation")
    seeds_stage.main(["--seeds", "1", "2"])
    assert log.read_text() == "trained seed 0\ntrained seed 1\ntrained seed 2\n"  # nothing trained again
    assert sorted(dvc("exp", "list", "--name-only", cwd=repo).split()) == ["seed1", "seed2"]  # HEAD's own
    rows = list(csv.DictReader(open(repo / "reports/seeds.csv")))
    assert [(r["seed"], r["run"], float(r["boot_miou"])) for r in rows] == [
        ("0", "main", 19.5), ("1", "seed1", 20.5), ("2", "seed2", 21.5)]
