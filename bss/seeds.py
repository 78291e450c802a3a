"""Seed spread: does a gain hold over seeds? From `dvc exp show --json` to reports/seeds.{csv,md}.

A record is one (seed, experiment) result: `{"seed": int, "exp": "cs2k", "run": "seed1", "metrics": {...}}`,
`metrics` being that run's reports/metrics/<exp>.json. `records_from_exp_show` reads them from the JSON of
`dvc exp show --json`: HEAD's committed run (params.yaml's seed) and every finished experiment, of HEAD or
of a commit before it, that is a replicate of HEAD's run: the same params but `seed`, and the same code (the
hashes of the stages' source dependencies, those no stage writes). So the seeds survive a commit that changes
no dependency (the seed tables themselves, the README), and an experiment of other code or params is left
out. `run_seeds` runs the seeds that have no such run yet as DVC experiments (`make seeds`, stages/seeds.py);
the rest are pure functions of the records.

A claimed gain holds when the mean over >= 3 seeds of the per-seed gain exceeds the gains' standard
deviation (the sample one, n - 1): on this project's short default schedule, changing only one stage's seed
moved cs2k's mean IoU by 0.78, as much as some of the paper's gains.
"""
from __future__ import annotations

import csv
import io
import json
import math
import statistics
import subprocess
import sys
from dataclasses import dataclass
from pathlib import PurePosixPath
from typing import Any, Iterable

PARAMS_FILE = "params.yaml"
SEED_PARAM = "seed"
MIN_SEEDS = 3  # fewer cannot tell a gain from the spread it is compared with

# The numbers reported, in table order, as reports/metrics/<exp>.json names them (prefix: which predictor).
# Absent ones are left out: only cs2k and sn2sn have a self-supervised run, only cs2k has odometry.
KEYS = (
    "sup_miou", "adabn_miou", "boot_miou",
    "sup_abs_rel", "self_abs_rel", "boot_abs_rel", "const_abs_rel",
    "sup_scale", "self_scale", "boot_scale",
    "self_ate09_mean", "boot_ate09_mean", "zero_ate09_mean", "cv_ate09_mean",
    "self_ate10_mean", "boot_ate10_mean", "zero_ate10_mean", "cv_ate10_mean",
    "self_rpe_rot_deg", "boot_rpe_rot_deg", "zero_rpe_rot_deg", "cv_rpe_rot_deg",
    "self_rpe_dir_deg", "boot_rpe_dir_deg", "cv_rpe_dir_deg",
    "self_rpe_rot_spread_deg", "boot_rpe_rot_spread_deg", "true_rpe_rot_spread_deg",
    "consistency_vote_gain", "consistency_vote_miou_gain", "consistency_clean_vote_miou_gain",
)
PREDICTORS = {"sup": "supervised", "adabn": "supervised with the video's BatchNorm statistics (AdaBN)",
              "self": "self-supervised", "boot": "bootstrapped",
              "const": "constant depth", "zero": "zero motion", "cv": "constant velocity", "true": "true motion",
              "consistency": "consistency diagnostic:"}
QUANTITIES = {"miou": "mean IoU (%)", "abs_rel": "AbsRel", "scale": "scale",
              "ate09_mean": "ATE 09", "ate10_mean": "ATE 10",
              "rpe_rot_deg": "probe rotation error (deg)", "rpe_dir_deg": "probe translation direction error (deg)",
              "rpe_rot_spread_deg": "probe rotation spread over snippets (deg)",
              "vote_gain": "where both neighbours outvote the target, how much more often they are right (pp)",
              "vote_miou_gain": "mean IoU gain of obeying every vote, the ceiling of L_sc here (points)",
              "clean_vote_miou_gain": "the same ceiling on the same snippets through a perfect camera (points)"}


@dataclass(frozen=True)
class Claim:
    """The claim that predictor `boot` beats `ref` on one number: the paper's (Tables I-IV), or a learned
    predictor's against a trivial baseline (`boot` may then name the self-supervised one)."""
    boot: str
    ref: str
    higher_is_better: bool


CLAIMS = (
    Claim("boot_miou", "sup_miou", True),          # Tables I, II
    Claim("boot_miou", "adabn_miou", True),        # more than the video's statistics alone?
    Claim("boot_abs_rel", "sup_abs_rel", False),   # Table III
    Claim("boot_abs_rel", "self_abs_rel", False),  # Table III
    Claim("boot_abs_rel", "const_abs_rel", False),
    Claim("boot_ate09_mean", "self_ate09_mean", False),  # Table IV
    Claim("boot_ate10_mean", "self_ate10_mean", False),
    Claim("boot_ate09_mean", "zero_ate09_mean", False),
    Claim("boot_ate10_mean", "zero_ate10_mean", False),
    Claim("boot_ate09_mean", "cv_ate09_mean", False),
    Claim("boot_ate10_mean", "cv_ate10_mean", False),
    Claim("self_ate09_mean", "cv_ate09_mean", False),  # on real motion, straight ahead is no longer enough
    Claim("self_ate10_mean", "cv_ate10_mean", False),
    Claim("self_abs_rel", "const_abs_rel", False),
    # the probe snippets: does a pose net read each snippet's own rotation and direction of travel?
    Claim("boot_rpe_rot_deg", "zero_rpe_rot_deg", False),
    Claim("self_rpe_rot_deg", "zero_rpe_rot_deg", False),
    Claim("boot_rpe_dir_deg", "cv_rpe_dir_deg", False),
    Claim("self_rpe_dir_deg", "cv_rpe_dir_deg", False),
)


@dataclass(frozen=True)
class Target:
    """A claim this project holds itself to on one experiment (`kept`), or one it reports without holding
    itself to it (a dropped target: its verdict is shown, no result depends on it)."""
    exp: str
    claim: Claim
    kept: bool = True


# The paper's segmentation claim (Tables I-II) on every experiment; cs2k's Table IV claims: the bootstrapped
# pose net beats straight ahead and the self-supervised net on both test drives, and reads each probe
# snippet's rotation and direction of travel better than the trivial predictors. Reported, not held: the
# self-supervised net against straight ahead (it tied on 09 over six seeds), and the bootstrapped mean IoU against
# the supervised net with the video's BatchNorm statistics (what stage 2 adds beyond them).
TARGETS = (
    *(Target(exp, Claim("boot_miou", "sup_miou", True)) for exp in ("sn2sn", "sun2sn", "cs2cs", "cs2k")),
    *(Target(exp, Claim("boot_miou", "adabn_miou", True), kept=False) for exp in ("sn2sn", "sun2sn", "cs2cs", "cs2k")),
    *(Target("cs2k", Claim(f"boot_ate{d}_mean", f"{ref}_ate{d}_mean", False)) for ref in ("cv", "self")
      for d in ("09", "10")),
    Target("cs2k", Claim("boot_rpe_rot_deg", "zero_rpe_rot_deg", False)),
    Target("cs2k", Claim("boot_rpe_dir_deg", "cv_rpe_dir_deg", False)),
    *(Target("cs2k", Claim(f"self_ate{d}_mean", f"cv_ate{d}_mean", False), kept=False) for d in ("09", "10")),
)


@dataclass(frozen=True)
class Spread:
    """Mean and sample standard deviation over n seeds (sd is None for one seed)."""
    n: int
    mean: float
    sd: float | None


def spread(values: Iterable[float]) -> Spread:
    """Mean and sample standard deviation (n - 1) of one number over seeds."""
    values = list(values)
    if not values:
        raise ValueError("spread of no values")
    sd = statistics.stdev(values) if len(values) > 1 else None
    return Spread(len(values), statistics.fmean(values), sd)


def verdict(gain: Spread) -> str:
    """Whether a gain (positive = boot better) holds: mean over >= MIN_SEEDS seeds above their sd."""
    if gain.n < MIN_SEEDS:
        return f"undecided: {gain.n} seed{'s' * (gain.n != 1)}, a gain needs >= {MIN_SEEDS}"
    return "holds: mean gain > sd" if gain.mean > gain.sd else "does not hold"


def label(key: str) -> str:
    """'boot_abs_rel' -> 'bootstrapped AbsRel'."""
    predictor, quantity = key.split("_", 1)
    return f"{PREDICTORS[predictor]} {QUANTITIES[quantity]}"


# ---------------------------------------------------------------- reading `dvc exp show --json`

def _params(entry: dict) -> dict:
    """{params file: its values} of one run."""
    return {path: body.get("data") for path, body in (entry["data"].get("params") or {}).items()}


def _seed(params: dict, where: str) -> int:
    seed = (params.get(PARAMS_FILE) or {}).get(SEED_PARAM)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ValueError(f"dvc exp show --json: {where}: {PARAMS_FILE} `{SEED_PARAM}` is {seed!r}, "
                         "expected an integer")
    return seed


def _without_seed(params: dict) -> dict:
    rest = dict(params)
    rest[PARAMS_FILE] = {k: v for k, v in (params.get(PARAMS_FILE) or {}).items() if k != SEED_PARAM}
    return rest


def _code(entry: dict) -> dict:
    """{path: hash} of the run's source dependencies: its deps that are no stage's output or metrics file."""
    data = entry["data"]
    written = [PurePosixPath(p) for p in list(data.get("outs") or {}) + list(data.get("metrics") or {})]
    return {path: dep.get("hash") for path, dep in (data.get("deps") or {}).items()
            if not any(PurePosixPath(path) == w or w in PurePosixPath(path).parents for w in written)}


def _records(entry: dict, run: str, seed: int, metrics_dir: str) -> list[dict]:
    """One record per metrics file <metrics_dir>/<exp>.json that this run wrote (a file DVC could not
    read in this run, e.g. one the run predates, is left out)."""
    out = []
    for path, body in (entry["data"].get("metrics") or {}).items():
        path = PurePosixPath(path)
        if str(path.parent) != metrics_dir or path.suffix != ".json" or "data" not in body:
            continue
        out.append({"seed": seed, "exp": path.stem, "run": run, "metrics": body["data"]})
    return out


def records_from_exp_show(show: Any, metrics_dir: str = "reports/metrics") -> list[dict]:
    """The seed records of `dvc exp show --json` (HEAD first, as DVC lists it, then earlier commits): HEAD's
    run and the finished experiments that replicate it with another seed, one record per (seed, metrics
    file). A seed run more than once counts once: its first listed run (DVC lists the newest first)."""
    if not isinstance(show, list):
        raise ValueError(f"dvc exp show --json: expected a list of commits, got {type(show).__name__}")
    baselines = [e for e in show if isinstance(e, dict) and e.get("rev") != "workspace"]
    if not baselines:
        raise ValueError("dvc exp show --json: no commit in it (expected HEAD first)")
    head = baselines[0]
    if head.get("error") or not head.get("data"):
        raise ValueError(f"dvc exp show --json: HEAD ({head.get('rev')}) could not be read: {head.get('error')}")
    head_params = _params(head)
    head_seed = _seed(head_params, f"HEAD ({head['rev'][:7]})")
    head_key = (_without_seed(head_params), _code(head))
    records = _records(head, head.get("name") or head["rev"][:7], head_seed, metrics_dir)
    for baseline in baselines:
        for group in baseline.get("experiments") or []:
            executor = group.get("executor")
            if executor and executor.get("state") != "success":  # queued, running or failed in the queue
                continue
            for entry in group["revs"]:
                if entry.get("error") or not entry.get("data"):
                    continue
                run = entry.get("name") or entry["rev"][:7]
                params = _params(entry)
                if (_without_seed(params), _code(entry)) == head_key:
                    records += _records(entry, run, _seed(params, f"experiment {run}"), metrics_dir)
    first = {}
    for r in records:
        first.setdefault((r["seed"], r["exp"]), r)
    return sorted(first.values(), key=lambda r: (r["exp"], r["seed"]))


# ---------------------------------------------------------------- running the seeds (`make seeds`)

def dvc(*args: str, capture: bool = False) -> subprocess.CompletedProcess:
    """Run DVC from this interpreter's environment (the venv's DVC whatever PATH says)."""
    return subprocess.run([sys.executable, "-m", "dvc", *args], text=True,
                          stdout=subprocess.PIPE if capture else None)


def baselines(commits: int) -> list[str]:
    """HEAD and, newest first, each commit among the `commits` - 1 before it (first parents) that has a DVC
    experiment (DVC keeps them as refs/exps/<sha[:2]>/<sha[2:]>/<name>): so a run of commits that changed only
    the docs does not push the seeds out of sight, as `dvc exp show -n` would."""
    log = subprocess.run(["git", "rev-list", "--first-parent", "-n", str(commits), "HEAD"], text=True,
                         stdout=subprocess.PIPE)
    refs = subprocess.run(["git", "for-each-ref", "--format=%(refname)", "refs/exps"], text=True,
                          stdout=subprocess.PIPE)
    if log.returncode != 0 or refs.returncode != 0:
        raise ChildProcessError("git rev-list / for-each-ref failed (the message is above); run in the checkout")
    with_experiments = {"".join(ref.split("/")[2:4]) for ref in refs.stdout.split()}
    head, *before = log.stdout.split()
    return [head] + [rev for rev in before if rev in with_experiments]


def exp_show(commits: int) -> list:
    """`dvc exp show --json` of the finished experiments of HEAD and of the commits before it that have any
    (:func:`baselines`; queued and failed ones left out), HEAD first."""
    revs = [arg for rev in baselines(commits) for arg in ("--rev", rev)]
    done = dvc("exp", "show", "--json", *revs, "--hide-queued", "--hide-failed", "--hide-workspace", capture=True)
    if done.returncode != 0:
        raise ChildProcessError(f"dvc exp show --json failed (exit {done.returncode}); its message is above")
    return json.loads(done.stdout)


def check_committed(outputs: list[str]) -> None:
    """Refuse to run seeds unless HEAD holds the code, params and results of seed 0: an experiment runs the
    working tree's tracked files, so an uncommitted change would differ between seed 0 and the others."""
    git = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], text=True,
                         stdout=subprocess.PIPE)
    if git.returncode != 0:
        raise ValueError("`git status` failed (its message is above); run it in the project's checkout")
    status = git.stdout.splitlines()
    # The seed tables themselves may be committed and rewritten; no stage reads them.
    changed = [line[3:] for line in status if line[3:] not in outputs]
    if changed:
        raise ValueError(f"uncommitted changes to {', '.join(changed[:5])}"
                         f"{' ...' if len(changed) > 5 else ''}; the other seeds would run them while seed 0 is "
                         "HEAD's committed run: commit first")
    if dvc("status", "--quiet").returncode != 0:
        raise ValueError("`dvc status` says the pipeline is not up to date with HEAD, so HEAD's "
                         "reports/metrics are not seed 0's results of this code: run `make repro`, commit "
                         "dvc.lock and reports/, then rerun")


def run_seeds(new: list[int], commits: int, outputs: list[str]) -> list[dict]:
    """Run each seed of `new` that HEAD's code and params have no run of yet as the DVC experiment `seedN`
    (`dvc exp run --temp -n seedN -S seed=N`), one at a time; then the records of every seed found
    (:func:`records_from_exp_show` of HEAD and the `commits` - 1 commits before it). `outputs`: the seed
    tables, the only files that may differ from HEAD.

    Sequential `--temp` runs rather than `dvc exp run --queue` + `dvc queue start`: they stop at the first
    failing seed with its log on the terminal, where the queue's background workers need polling and log
    fetching.
    """
    if new:
        check_committed(outputs)
    have = records_from_exp_show(exp_show(commits))
    if not have:
        raise ValueError("dvc exp show: HEAD has no reports/metrics/<exp>.json; run `make repro` and commit")
    done = {r["seed"] for r in have}
    for seed in new:
        if seed in done:
            print(f"seeds: seed {seed} has a run of this code and params already: kept")
            continue
        if dvc("exp", "run", "--temp", "-n", f"seed{seed}", "-S", f"seed={seed}").returncode != 0:
            raise ChildProcessError(f"dvc exp run for seed {seed} failed; its log is above (the seeds done "
                                    "before it are kept: rerunning the same command resumes)")
    return records_from_exp_show(exp_show(commits))


# ---------------------------------------------------------------- tables

def _present(records: list[dict]) -> list[str]:
    return [k for k in KEYS if any(k in r["metrics"] for r in records)]


def seeds_csv(records: list[dict]) -> str:
    """reports/seeds.csv: one row per (experiment, seed), the KEYS present anywhere (empty where absent)."""
    keys = _present(records)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["exp", "seed", "run"] + keys)
    for r in sorted(records, key=lambda r: (r["exp"], r["seed"])):
        writer.writerow([r["exp"], r["seed"], r["run"]] + [r["metrics"].get(k, "") for k in keys])
    return buf.getvalue()


def records_from_csv(text: str) -> list[dict]:
    """The records of a reports/seeds.csv (:func:`seeds_csv`'s text): its blank cells left out."""
    rows = list(csv.DictReader(io.StringIO(text)))
    return [{"seed": int(r["seed"]), "exp": r["exp"], "run": r["run"],
             "metrics": {k: float(v) for k, v in r.items() if k not in ("exp", "seed", "run") and v != ""}}
            for r in rows]


def by_experiment(records: list[dict]) -> dict[str, list[dict]]:
    """Records grouped by experiment, each group sorted by seed."""
    groups: dict[str, list[dict]] = {}
    for r in sorted(records, key=lambda r: (r["exp"], r["seed"])):
        groups.setdefault(r["exp"], []).append(r)
    return groups


def summary(records: list[dict]) -> dict[str, Spread]:
    """One experiment's records -> {key: Spread over the seeds that have it}."""
    return {k: spread(r["metrics"][k] for r in records if k in r["metrics"]) for k in _present(records)}


def gains(records: list[dict]) -> list[tuple[Claim, Spread, Spread]]:
    """One experiment's records -> (claim, spread of boot - ref, spread of the gain) for each claim whose
    two numbers some seed has; the difference is taken per seed, over the seeds that have both."""
    out = []
    for claim in CLAIMS:
        diffs = [r["metrics"][claim.boot] - r["metrics"][claim.ref] for r in records
                 if claim.boot in r["metrics"] and claim.ref in r["metrics"]]
        if diffs:
            sign = 1.0 if claim.higher_is_better else -1.0
            out.append((claim, spread(diffs), spread(sign * d for d in diffs)))
    return out


def _number(key: str, value: float, signed: bool = False) -> str:
    digits = 2 if key.endswith("miou") else 4
    return f"{value:{'+' if signed else ''}.{digits}f}" if math.isfinite(value) else str(value)


def _mean_sd(key: str, s: Spread, signed: bool = False) -> str:
    sd = "n/a" if s.sd is None else _number(key, s.sd)
    return f"{_number(key, s.mean, signed)} ± {sd}"


def _claim_name(claim: Claim) -> str:
    better = "higher" if claim.higher_is_better else "lower"
    return f"{label(claim.boot)} vs {PREDICTORS[claim.ref.split('_', 1)[0]]} ({better} is better)"


def targets(records: list[dict]) -> list[tuple[Target, Spread, Spread]]:
    """(target, spread of boot - ref, spread of the gain) of each TARGETS entry some seed has numbers for."""
    groups = by_experiment(records)
    out = []
    for target in TARGETS:
        found = [g for g in gains(groups.get(target.exp, [])) if g[0] == target.claim]
        out += [(target, diff, gain) for _, diff, gain in found]
    return out


def targets_markdown(records: list[dict]) -> str:
    """The targets table: each kept target's verdict over the seeds, then the dropped ones'."""
    lines = ["| experiment | claim | predictor − reference, mean ± sd | seeds | verdict | |", "|---|---|---|---|---|---|"]
    for target, diff, gain in targets(records):
        lines.append(f"| {target.exp} | {_claim_name(target.claim)} | {_mean_sd(target.claim.boot, diff, signed=True)} "
                     f"| {diff.n} | {verdict(gain)} | {'target' if target.kept else 'reported, not a target'} |")
    return "\n".join(lines)


def seeds_markdown(records: list[dict]) -> str:
    """reports/seeds.md: per experiment, mean ± sd of each number over the seeds, and a verdict per claim."""
    if not records:
        raise ValueError("no seed records: the baseline commit has no reports/metrics/<exp>.json")
    lines = ["# Seed spread", "",
             "Every number is the mean ± sample standard deviation (n - 1) over the seeds, from `make seeds`: "
             f"the committed run (params.yaml's seed) and one DVC experiment per other seed, which changes "
             f"`seed` alone. A claimed gain holds when its mean over >= {MIN_SEEDS} seeds exceeds the standard "
             "deviation of the per-seed gain. Per-seed values: reports/seeds.csv.", ""]
    if targets(records):
        lines += ["## Targets", "", targets_markdown(records), ""]
    for exp, group in by_experiment(records).items():
        seeds = ", ".join(str(r["seed"]) for r in group)
        lines += [f"## {exp} (seeds {seeds})", "", "| number | mean ± sd | seeds |", "|---|---|---|"]
        for key, s in summary(group).items():
            lines.append(f"| {label(key)} | {_mean_sd(key, s)} | {s.n} |")
        claims = gains(group)
        if claims:
            lines += ["", "| claimed gain | predictor − reference, mean ± sd | seeds | verdict |", "|---|---|---|---|"]
            for claim, diff, gain in claims:
                lines.append(f"| {_claim_name(claim)} | {_mean_sd(claim.boot, diff, signed=True)} | {diff.n} "
                             f"| {verdict(gain)} |")
        lines.append("")
    return "\n".join(lines)
