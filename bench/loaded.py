"""The bootstrapped training step beside one other busy process on the same cores.

The competitor is `python -c "while True: pass"`: one core kept busy, as by another user's single-threaded
job. The benchmark starts it, measures the step (bench/train_steps.py, "bootstrap") in a fresh process,
stops it, and does so for the thread count the training loop chooses (`set_cpu_threads`: the free cores) and
for 1 and 2 threads forced by OMP_NUM_THREADS; the quiet step is measured in the same run, first.
`slowdown` = loaded / quiet seconds per step of the loop's own choice.
"""
from __future__ import annotations

import subprocess
import sys
import time

from bench.common import run_in_subprocess

COMPETITOR = [sys.executable, "-c", "while True: pass"]


def _step_seconds(env: dict[str, str] | None = None, loaded: bool = False) -> dict:
    competitor = subprocess.Popen(COMPETITOR) if loaded else None
    try:
        if competitor:
            time.sleep(0.5)  # let it take its core before the step's process starts and counts free cores
        result = run_in_subprocess("train_steps", "bootstrap", env)
    finally:
        if competitor:
            competitor.kill()
            competitor.wait()
    return {"seconds_per_step": result["seconds_per_step"], "threads": result["threads"]}


def run() -> dict:
    quiet = _step_seconds()
    loaded = _step_seconds(loaded=True)
    forced = {n: _step_seconds({"OMP_NUM_THREADS": str(n)}, loaded=True) for n in (1, 2)}
    return {"competitor": " ".join(COMPETITOR[1:]), "quiet": quiet, "loaded": loaded,
            "loaded_1_thread": forced[1], "loaded_2_threads": forced[2],
            "slowdown": loaded["seconds_per_step"] / quiet["seconds_per_step"]}
