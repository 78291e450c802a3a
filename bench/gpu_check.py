"""`make gpu-check`: what a GPU user needs to know before the paper profile, sized for 8 minutes on one H100
(BUDGET_S), written to reports/gpu.json.

- `machine` and `cuda` (torch's CUDA version, null without a CUDA device).
- `tiny_stages`: every stage of dvc.yaml on the tiny profile with `device: cuda`, in dvc.yaml's order, each
  stage script's main() called in a temporary folder: ok or its error, and its wall time.
- `paper_scale`: training steps at profiles/paper.yaml's resolutions, widths and batch sizes (bench.train_steps:
  the steps as the stages set them up and the loop takes them), in fp32 and bf16 autocast, and at each kind's
  largest resolution in bf16 under torch.compile (or the error that stopped it): steps/s and peak GPU memory
  (torch.cuda.max_memory_allocated). One entry per training-stage kind and resolution: keyed by the kind
  (supervise, bootstrap, selfsup) for its largest resolution, by a stage's name for a stage at another one
  (bootstrap_cs2k at KITTI's 416x128); each lists the stages it stands for. bench/paper_dryrun.py reads
  `paper_scale.<kind>.<bf16 | fp32>.steps_per_s`.
- `ddp_nccl`: a few supervised steps through DistributedDataParallel under torchrun on one GPU (NCCL).
- `nondeterministic_ops`: the warnings of torch's deterministic mode (set as the training loop sets it: on CUDA
  it names the ops without a deterministic kernel instead of refusing them) during the eager steps.

Each GPU measurement runs in its own process (bench.common.run_in_subprocess: its own peak memory, killed past
its time limit) within a budget of BUDGET_S. Without a CUDA device one line says so and the CPU path runs one
step of each kind at a small size and width (--cpu-size, --cpu-width), in this process, and writes the same
structure with the GPU fields null or "not measured".

    python -m bench.gpu_check [--out reports/gpu.json] [--cpu-size 64x32] [--cpu-width 0.125]
"""
from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import platform
import shlex
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable

import torch
import torch.distributed as dist
import yaml

from bench.common import BenchmarkFailed, run_in_subprocess, seconds_per_call
from bench.train_steps import build, compiled, shape, step_fn, widths
from bss.config import Params, load_params
from bss.io import write_json
from bss.train.loop import ddp_wrapped, init_runtime
from bss.train.runtime import Runtime, resolve_precision, set_deterministic

ROOT = Path(__file__).resolve().parents[1]
PAPER, TINY, DVC_YAML = ROOT / "profiles" / "paper.yaml", ROOT / "profiles" / "tiny.yaml", ROOT / "dvc.yaml"
OUT = Path("reports/gpu.json")
NOT_MEASURED = "not measured"
# The training stage scripts (stages.<name>, also their stages' prefix) and their kind in bench.train_steps.
KINDS = {"supervise": "supervised", "bootstrap": "bootstrap", "selfsup": "selfsup"}
PRECISIONS = ("fp32", "bf16")
COMPILED = "bf16_compiled"  # torch.compile in the precision `auto` picks on a GPU with native bf16
WARMUP, REPEATS = 2, 8  # steps per measurement on the GPU: the median of REPEATS after WARMUP
DDP_STEPS = 3
# Seconds: the whole check (8 minutes on one H100, less a margin for starting processes), and each job's limit.
BUDGET_S = 450
LIMIT_S = {"tiny_stages": 180, "eager": 90, "ddp": 90, "compiled": 180}
MIN_JOB_S = 20  # a job is skipped, not started, with less of the budget left


@dataclass(frozen=True)
class Case:
    """A training step to measure: bench.train_steps `kind` of experiment `exp`, standing for `stages` (those of
    that kind at that resolution), reported under `key`."""

    key: str
    kind: str
    exp: str
    stages: tuple[str, ...]


def stage_command(cmd: str) -> tuple[str, list[str]]:
    """dvc.yaml's `python -m stages.<name> args...` or `${launch} -m ...` -> ("stages.<name>", args)."""
    parts = shlex.split(cmd)
    if parts[0] not in ("python", "${launch}") or parts[1:2] != ["-m"]:
        raise ValueError(f"dvc.yaml: expected a `python -m stages.<name> ...` or `${{launch}} -m ...` command, "
                         f"got {cmd!r}")
    return parts[2], parts[3:]


def _flag(argv: list[str], name: str) -> str:
    return argv[argv.index(name) + 1]


def cases(params: Params, dvc: dict) -> list[Case]:
    """One Case per training kind and resolution among dvc.yaml's training stages under `params`, the kind's
    largest resolution (its slowest step) keyed by the kind's stage prefix, any other by its first stage's name."""
    groups: dict[tuple[str, int, int], list[tuple[str, str]]] = {}
    for name, stage in dvc["stages"].items():
        module, argv = stage_command(stage["cmd"])
        prefix = module.removeprefix("stages.")
        if prefix not in KINDS:
            continue
        if prefix == "supervise":  # any experiment supervised on the stage's dataset builds its step
            dataset = _flag(argv, "--dataset")
            exp = next(e for e, cfg in params.experiments.items() if cfg.supervised == dataset)
        else:
            exp = _flag(argv, "--exp")
        h, w, _ = shape(KINDS[prefix], params, exp)
        groups.setdefault((prefix, h, w), []).append((name, exp))
    found = []
    for prefix, kind in KINDS.items():
        largest_first = sorted((g for g in groups if g[0] == prefix), key=lambda g: -g[1] * g[2])
        for i, group in enumerate(largest_first):
            names, exps = zip(*groups[group])
            found.append(Case(prefix if i == 0 else names[0], kind, exps[0], names))
    return found


# --- the jobs: each a function of a JSON-able dict, run in its own process on a GPU ---------------------------

def _deterministic_warnings(seen: list[warnings.WarningMessage]) -> list[str]:
    """The first line of each warning of torch's deterministic mode among `seen`, once each."""
    lines = {str(w.message).splitlines()[0] for w in seen if "deterministic" in str(w.message)}
    return sorted(lines)


def _synced(fn: Callable[[], Any], device: torch.device) -> Callable[[], None]:
    """`fn` that returns only when the device has finished its work (GPU kernels run asynchronously)."""
    def call() -> None:
        fn()
        if device.type == "cuda":
            torch.cuda.synchronize(device)
    return call


def measure(case: dict, precision: str, compile_: bool, size: tuple[int, int] | None, width: float | None,
            warmup: int, repeats: int) -> dict:
    """Steps/s of one Case (as a dict) in `precision`, optionally compiled, on the GPU when there is one: the
    median of `repeats` steps after `warmup` (whose first, with a compilation, is timed apart), peak GPU memory
    in MiB (None on the CPU), and the deterministic mode's warnings."""
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    set_deterministic(device)  # as the training loop runs
    if device.type == "cuda":
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats(device)
    step = build(case["kind"], load_params(PAPER), case["exp"], device, size, width)
    runtime = Runtime(device, precision=resolve_precision(precision, device))  # bf16 without native bf16: its error
    one = _synced(step_fn(compiled(step) if compile_ else step, runtime), device)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        start = time.perf_counter()
        one()
        first = time.perf_counter() - start
        seconds = seconds_per_call(one, warmup=max(warmup - 1, 0), repeats=repeats)
    peak = torch.cuda.max_memory_allocated(device) / 2**20 if device.type == "cuda" else None
    return {"steps_per_s": 1.0 / seconds, "first_step_s": first, "peak_gpu_mib": peak,
            "nondeterministic_ops": _deterministic_warnings(seen)}


def steps_job(job: dict) -> dict:
    """{precision or COMPILED: measure(...) or {"error": ...}} for job["case"], one precision after another."""
    results = {}
    for name in job["precisions"]:
        precision, compile_ = ("bf16", True) if name == COMPILED else (name, False)
        try:
            results[name] = measure(job["case"], precision, compile_, job.get("size"), job.get("width"),
                                    job["warmup"], job["repeats"])
        except Exception as error:  # out of memory, a compiler error: the error text is the measurement
            results[name] = {"error": f"{type(error).__name__}: {str(error)[:2000]}"}
    return results


def _inside(path: str, folders: list[str]) -> bool:
    return any(path == f or path.startswith(f + "/") for f in folders)


def tiny_stages(device: str = "cuda", names: list[str] | None = None) -> list[dict]:
    """Every stage of dvc.yaml (or those `names`), in its order, on the tiny profile with `device`, each stage
    script's main() in one temporary folder: [{stage, ok, wall_s[, error]}]. A stage whose inputs a failed or
    skipped stage should have written is skipped."""
    stages = {name: stage for name, stage in yaml.safe_load(DVC_YAML.read_text())["stages"].items()
              if names is None or name in names}
    # imported before leaving the project folder, which is on sys.path only as the working directory
    mains = {name: importlib.import_module(stage_command(stage["cmd"])[0]).main for name, stage in stages.items()}
    params = {**yaml.safe_load(TINY.read_text()), "device": device, "reproducible": False}  # CPU pins: no use here
    rows, missing = [], []
    with tempfile.TemporaryDirectory(prefix="bss-gpu-check-") as work, contextlib.chdir(work):
        Path("params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
        for name, stage in stages.items():
            outs = [o if isinstance(o, str) else next(iter(o)) for o in stage.get("outs", [])]
            if any(_inside(dep, missing) for dep in stage.get("deps", [])):
                rows.append({"stage": name, "ok": False, "wall_s": 0.0, "error": "skipped: an input stage failed"})
                missing += outs
                continue
            start = time.perf_counter()
            try:
                mains[name](stage_command(stage["cmd"])[1])
                rows.append({"stage": name, "ok": True, "wall_s": time.perf_counter() - start})
            except (Exception, SystemExit) as error:  # argparse exits; the row records what stopped the stage
                rows.append({"stage": name, "ok": False, "wall_s": time.perf_counter() - start,
                             "error": f"{type(error).__name__}: {str(error)[:2000]}"})
                missing += outs
    return rows


def ddp_rank(result_file: str) -> None:
    """One torchrun rank of `ddp_job`: DDP_STEPS supervised steps at the tiny profile's size through
    DistributedDataParallel (as the training loop wraps its networks), the loss all-reduced each step."""
    runtime = init_runtime("cuda" if torch.cuda.is_available() else "cpu")
    if not dist.is_initialized():  # a single process: init_runtime leaves the process group out, this check wants it
        dist.init_process_group("nccl" if runtime.device.type == "cuda" else "gloo")
    step = build("supervised", load_params(TINY), "cs2k", runtime.device)
    one = step_fn(replace(step, nets=ddp_wrapped(step.nets)), runtime)
    for _ in range(DDP_STEPS):
        loss = one()
        dist.all_reduce(loss)
    dist.barrier()
    if dist.get_rank() == 0:
        Path(result_file).write_text(json.dumps({"ok": True, "backend": dist.get_backend(), "steps": DDP_STEPS,
                                                 "world_size": dist.get_world_size(), "loss": loss.item()}))
    dist.destroy_process_group()


def ddp_job(job: dict) -> dict:
    """`ddp_rank` under `torchrun --standalone --nproc_per_node 1`: its result, or {"ok": False, "error": ...}."""
    with tempfile.TemporaryDirectory() as work:
        result = Path(work) / "ddp.json"
        cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "1",
               "-m", "bench.gpu_check", "--ddp-rank", str(result)]
        try:
            done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=job["timeout"])
        except subprocess.TimeoutExpired:
            return {"ok": False, "error": f"timed out after {job['timeout']:.0f} s"}
        if done.returncode or not result.is_file():
            return {"ok": False, "error": done.stderr[-3000:]}
        return json.loads(result.read_text())


JOBS = {"steps": steps_job, "tiny_stages": lambda job: {"stages": tiny_stages(**job["args"])}, "ddp": ddp_job}


def run(arg: str) -> dict:
    """A job in JSON, {"job": name, ...} -> its result (bench.common.run_in_subprocess calls this)."""
    job = json.loads(arg)
    return JOBS[job["job"]](job)


# --- the check -------------------------------------------------------------------------------------------------

class Budget:
    """The check's seconds: each job gets its limit, or what is left of BUDGET_S if less."""

    def __init__(self, seconds: float):
        self.deadline = time.monotonic() + seconds

    def limit(self, job_s: float) -> float:
        return min(job_s, self.deadline - time.monotonic())


def _isolated(job: dict, budget: Budget, limit_s: float) -> dict:
    """run(job) in its own process within the budget; a failure, a timeout or a spent budget as {"error": ...}."""
    seconds = budget.limit(limit_s)
    if seconds < MIN_JOB_S:
        return {"error": f"skipped: {seconds:.0f} s of the check's {BUDGET_S} s budget left"}
    print(f"gpu-check: {job['job']} {job.get('case', {}).get('key', '')} (up to {seconds:.0f} s)...", flush=True)
    try:
        return run_in_subprocess("gpu_check", json.dumps({**job, "timeout": seconds}), timeout=seconds + 10)
    except BenchmarkFailed as failed:
        return {"error": str(failed)}


def machine() -> dict:
    """The GPU (or None), torch, its CUDA and cuDNN, the CPU and Python."""
    cuda = torch.cuda.is_available()
    return {"gpu": torch.cuda.get_device_name() if cuda else None, "torch": torch.__version__,
            "cuda": torch.version.cuda if cuda else None,
            "cudnn": torch.backends.cudnn.version() if cuda else None,
            "native_bf16": torch.cuda.is_bf16_supported(including_emulation=False) if cuda else None,
            "gpu_memory_gib": torch.cuda.get_device_properties(0).total_memory / 2**30 if cuda else None,
            "conv_tf32": torch.backends.cudnn.allow_tf32 if cuda else None,  # "fp32" convolutions run in TF32 then
            "cpu": platform.processor() or platform.machine(), "python": platform.python_version()}


def _case_record(case: Case, params: Params, measured: dict, size: tuple[int, int] | None = None,
                 width: float | None = None) -> dict:
    """What a Case measured and what it is: its stages, experiment, resolution (W x H), the profile's network
    widths and its batch size, the profile's unless `size` (H, W) or `width` overrode them."""
    h, w, batch = shape(case.kind, params, case.exp)
    h, w = size or (h, w)
    return {"stages": list(case.stages), "experiment": case.exp, "resolution": f"{w}x{h}",
            "widths": widths(params, width), "batch": batch, **measured}


def gpu_report(params: Params, found: list[Case]) -> dict:
    """The GPU path: every job in its own process, the most telling first, within the budget."""
    budget = Budget(BUDGET_S)
    tiny = _isolated({"job": "tiny_stages", "args": {"device": "cuda"}}, budget, LIMIT_S["tiny_stages"])
    measured = {c.key: _isolated({"job": "steps", "case": vars(c), "precisions": list(PRECISIONS),
                                  "warmup": WARMUP, "repeats": REPEATS}, budget, LIMIT_S["eager"]) for c in found}
    ddp = _isolated({"job": "ddp"}, budget, LIMIT_S["ddp"])
    for c in found:  # compiled once per kind: at its largest resolution
        result = _isolated({"job": "steps", "case": vars(c), "precisions": [COMPILED], "warmup": WARMUP,
                            "repeats": REPEATS}, budget, LIMIT_S["compiled"]) if c.key in KINDS else {}
        measured[c.key] = {**measured[c.key], COMPILED: result.get(COMPILED, result or NOT_MEASURED)}
    return {"tiny_stages": tiny.get("stages", tiny), "ddp_nccl": ddp,
            "paper_scale": {c.key: _case_record(c, params, measured[c.key]) for c in found}}


def cpu_report(params: Params, found: list[Case], size: tuple[int, int], width: float) -> dict:
    """The CPU path: a step of each kind (its Case keyed by the kind) at `size` (H, W) and `width`, here."""
    paper_scale = {}
    for case in (c for c in found if c.key in KINDS):
        measured = steps_job({"case": vars(case), "precisions": list(PRECISIONS), "size": size, "width": width,
                              "warmup": 0, "repeats": 1})
        paper_scale[case.key] = _case_record(case, params, {**measured, COMPILED: NOT_MEASURED}, size, width)
    return {"tiny_stages": NOT_MEASURED, "ddp_nccl": NOT_MEASURED, "paper_scale": paper_scale}


def _nondeterministic_ops(paper_scale: dict) -> list[str]:
    """The deterministic mode's warnings of every measurement, once each."""
    found = {op for entry in paper_scale.values() for result in entry.values() if isinstance(result, dict)
             for op in result.get("nondeterministic_ops", [])}
    return sorted(found)


def check(out: Path, cpu_size: tuple[int, int], cpu_width: float) -> dict:
    """Run the check (the GPU path on a CUDA device, else the CPU path) and write its report to `out`."""
    params = load_params(PAPER)
    found = cases(params, yaml.safe_load(DVC_YAML.read_text()))
    cuda = torch.cuda.is_available()
    if not cuda:
        print(f"gpu-check: no CUDA device; running the CPU path only (one step of each training kind at "
              f"{cpu_size[1]}x{cpu_size[0]}, width {cpu_width}); the GPU fields are null or {NOT_MEASURED!r}")
    parts = gpu_report(params, found) if cuda else cpu_report(params, found, cpu_size, cpu_width)
    report = {"cuda": torch.version.cuda if cuda else None, "machine": machine(), **parts,
              "nondeterministic_ops": _nondeterministic_ops(parts["paper_scale"])}
    write_json(out, report)
    return report


def _size(text: str) -> tuple[int, int]:
    """'WxH' -> (H, W), as the reports write resolutions."""
    w, h = (int(v) for v in text.lower().split("x"))
    return h, w


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--cpu-size", type=_size, default="64x32", help="CPU path: W x H of its steps")
    parser.add_argument("--cpu-width", type=float, default=0.125, help="CPU path: every network's width")
    parser.add_argument("--ddp-rank", help=argparse.SUPPRESS)  # set by ddp_job: this process is a torchrun rank
    args = parser.parse_args(argv)
    if args.ddp_rank:
        ddp_rank(args.ddp_rank)
        return
    report = check(args.out, args.cpu_size, args.cpu_width)
    print(f"gpu-check: written to {args.out} (cuda: {report['cuda']})")


if __name__ == "__main__":
    main()
