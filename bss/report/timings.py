"""Where the time of a run goes: each stage's wall time and training speed, written by the run itself.

Under `dvc repro` (DVC gives every stage command DVC_STAGE, its name, and runs it in the project folder) each
stage script replaces its row of `reports/timings.csv` there when it finishes (`stages.cli.run_main`); a run
outside DVC (a test, a stage command typed by hand) writes nothing. The folder is the command's working
directory, not DVC_ROOT: `dvc exp run --temp` points DVC_ROOT at the parent project while the stage runs in
the experiment's own copy, whose timings belong to that experiment. The training loop notes its optimiser
steps, their seconds and its CPU thread count (`note_training`) so that training stages report steps/s beside the wall
time. The file is in git but no DVC output: its numbers change with every machine and every run, while the
stages' outputs do not (so after a faithful `dvc repro` it is the one file `git status` shows changed).
`python -m bss.report.timings` prints it as a table with the total and writes that to reports/timings.md
(`make repro` does so at the end).

Machines of one kind differ by up to 2.5x, so a run's total is also given scaled to the budget's machine: the
sum of the stage walls x supervise_cs's steps/s in this run / REFERENCE_STEPS_PER_S, the rate of supervise_cs
on the slower kind of the project's 2-core machines, where the default graph's budget (BUDGET_S) is set.
"""
from __future__ import annotations

import csv
import io
import os
import platform
import resource
import sys
import time
from pathlib import Path

from bss.cpu_pins import machine_record
from bss.io import write_text_atomic

TIMINGS = Path("reports/timings.csv")
TIMINGS_MD = Path("reports/timings.md")
REFERENCE_STAGE, REFERENCE_STEPS_PER_S = "supervise_cs", 3.87  # the slower machine kind (module docstring)
BUDGET_S = 2100  # the default graph's stage walls, scaled to that machine: 35 min
COLUMNS = ("stage", "finished_utc", "wall_s", "train_steps", "train_s", "steps_per_s", "cpu_threads", "peak_rss_mib",
           "worker_peak_rss_mib", "machine", "cpu_model", "numpy_simd", "torch_simd",
           "cpu_pins")  # the last four: bss.cpu_pins.machine_record
_training: list[tuple[int, float, int | None]] = []  # (steps, seconds, threads) of each training run here


def note_training(steps: int, seconds: float, threads: int | None) -> None:
    """The loop's report of one finished training run in this process (a stage may train twice: the
    bootstrapped stage's pose warm-up, then the joint stage)."""
    _training.append((steps, seconds, threads))


def stage_row(stage: str, wall_s: float) -> dict[str, str]:
    steps = sum(s for s, _, _ in _training)
    train_s = sum(t for _, t, _ in _training)
    threads = sorted({str(n) for _, _, n in _training if n is not None})
    return {"stage": stage, "finished_utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime()),
            "wall_s": f"{wall_s:.1f}", "train_steps": str(steps) if _training else "",
            "train_s": f"{train_s:.1f}" if _training else "",
            "steps_per_s": f"{steps / train_s:.2f}" if steps and train_s > 0 else "",
            "cpu_threads": "/".join(threads), **_peak_memory(), **_where()}


def _peak_memory() -> dict[str, str]:
    """Peak resident memory in MiB of this process and of its largest finished child (a prepare or DataLoader
    worker; getrusage keeps the maximum of the children, not their sum), blank for a stage without workers."""
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    child = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return {"peak_rss_mib": f"{own:.0f}", "worker_peak_rss_mib": f"{child:.0f}" if child else ""}


def _where() -> dict[str, str]:
    """The machine columns, from bss.cpu_pins.machine_record: torch's SIMD level is blank for a stage that never
    loaded torch."""
    record = machine_record()
    return {"machine": f"{platform.machine()} {record['cores']} cores", "cpu_model": record["cpu_model"],
            "numpy_simd": record["numpy_simd"], "torch_simd": record["torch_simd"],
            "cpu_pins": " ".join(f"{k}={v}" for k, v in record["cpu_pins"].items())}


def read_rows(path: str | os.PathLike = TIMINGS) -> list[dict[str, str]]:
    path = Path(path)
    if not path.exists():
        return []
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    if rows and not set(rows[0]) <= set(COLUMNS):
        raise ValueError(f"{path}: expected the columns {', '.join(COLUMNS)}, got {', '.join(rows[0])}; "
                         f"delete it and rerun")
    return [{column: row.get(column, "") for column in COLUMNS} for row in rows]  # a column added since: blank


def record_stage(stage: str, wall_s: float, path: str | os.PathLike = TIMINGS) -> Path:
    """Replace `stage`'s row of `path` (or append it), keeping the other stages' rows in their order."""
    rows = read_rows(path)
    row = stage_row(stage, wall_s)
    stages = [r["stage"] for r in rows]
    if stage in stages:
        rows[stages.index(stage)] = row
    else:
        rows.append(row)
    text = io.StringIO()
    writer = csv.DictWriter(text, COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return write_text_atomic(path, text.getvalue())


def record_dvc_stage(wall_s: float) -> Path | None:
    """record_stage for the DVC stage this process runs as (rank 0 alone under torchrun); None outside
    `dvc repro`."""
    stage = os.environ.get("DVC_STAGE")
    if not stage or os.environ.get("RANK", "0") != "0":
        return None
    return record_stage(stage, wall_s, Path.cwd() / TIMINGS)


def total_s(rows: list[dict[str, str]]) -> float:
    return sum(float(r["wall_s"]) for r in rows)


def _reference_rate(rows: list[dict[str, str]]) -> str:
    """REFERENCE_STAGE's steps/s in this run, "" without a timed row of it (a graph run in part)."""
    return next((r["steps_per_s"] for r in rows if r["stage"] == REFERENCE_STAGE), "")


def scaled_total_s(rows: list[dict[str, str]]) -> float | None:
    """The stage walls' sum scaled to REFERENCE_STEPS_PER_S (module docstring); None without a timed
    REFERENCE_STAGE row."""
    rate = _reference_rate(rows)
    return total_s(rows) * float(rate) / REFERENCE_STEPS_PER_S if rate else None


def summary(rows: list[dict[str, str]]) -> str:
    """One paragraph: the measured total with its machine and reference rate, and the scaled total (only the
    measured one when the rows have no REFERENCE_STAGE to scale by)."""
    cpus = ", ".join(sorted({f"{r['cpu_model']} ({r['machine']})" for r in rows}))
    measured = f"The run took {total_s(rows):.0f} s ({total_s(rows) / 60:.1f} min) of stage walls on {cpus}"
    scaled = scaled_total_s(rows)
    if scaled is None:
        return f"{measured}; no {REFERENCE_STAGE} row to scale it to the budget's machine by."
    return (f"{measured}, where {REFERENCE_STAGE} trained at {_reference_rate(rows)} steps/s; scaled to "
            f"{REFERENCE_STEPS_PER_S} steps/s (the slower machine kind): {scaled:.0f} s ({scaled / 60:.1f} min), "
            f"against a budget of {BUDGET_S} s.")


def table(rows: list[dict[str, str]]) -> str:
    """Markdown table of the rows in the file's (pipeline) order, each stage's share of the total, the total."""
    lines = ["| stage | wall (s) | share | training steps | steps/s | CPU threads |", "|---|---:|---:|---:|---:|---:|"]
    total = sum(float(r["wall_s"]) for r in rows)
    for r in rows:
        share = float(r["wall_s"]) / total if total else 0.0
        lines.append(f"| {r['stage']} | {r['wall_s']} | {share:.0%} | {r['train_steps']} | {r['steps_per_s']} | "
                     f"{r['cpu_threads']} |")
    lines.append(f"| **total** | {total:.1f} ({total / 60:.1f} min) | 100% | | | |")
    scaled = scaled_total_s(rows)
    if scaled is not None:
        lines.append(f"| **total scaled to {REFERENCE_STAGE} at {REFERENCE_STEPS_PER_S} steps/s** | "
                     f"{scaled:.1f} ({scaled / 60:.1f} min) | | | | |")
    machines = sorted({f"{r['machine']}, {r['cpu_model']}, numpy {r['numpy_simd']}" for r in rows})
    torch_levels = sorted({r["torch_simd"] for r in rows if r["torch_simd"]})
    pins = sorted({r["cpu_pins"] for r in rows if r["torch_simd"]})
    return "\n".join(lines) + (f"\n\nmachine: {'; '.join(machines)}; torch {'/'.join(torch_levels) or '-'}; "
                                f"CPU pins: {' | '.join(p or 'none' for p in pins) or '-'}")


def markdown(rows: list[dict[str, str]]) -> str:
    """reports/timings.md: the summary and the table."""
    return (f"# Stage walls of the committed run\n\nWritten by `make repro` (bss/report/timings.py) from "
            f"reports/timings.csv.\n\n{summary(rows)}\n\n{table(rows)}\n")


if __name__ == "__main__":
    rows = read_rows(sys.argv[1] if len(sys.argv) > 1 else TIMINGS)
    if not rows:
        raise SystemExit(f"no stage timings yet in {TIMINGS} (`dvc repro` writes them)")
    print(table(rows))
    if len(sys.argv) == 1:
        write_text_atomic(TIMINGS_MD, markdown(rows))
