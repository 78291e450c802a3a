"""Small timing and memory helpers shared by the benchmarks."""
from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import time
from typing import Callable


# The loader's rate a GPU needs from one DataLoader worker: 25 steps/s of 4 snippets fed by 16 workers.
NEEDED_SNIPPETS_PER_S = 25 * 4 / 16


def peak_rss_mib() -> float:
    """Peak resident memory of this process so far, in MiB (ru_maxrss is KiB on Linux, bytes on macOS)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1024 * 1024) if sys.platform == "darwin" else peak / 1024


def _call_times(fn: Callable[[], object], warmup: int, repeats: int) -> list[float]:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return sorted(times)


def seconds_per_call(fn: Callable[[], object], warmup: int = 2, repeats: int = 5) -> float:
    """Median wall time of `fn` after a warm-up (the median resists the noise of a shared machine)."""
    times = _call_times(fn, warmup, repeats)
    return times[len(times) // 2]


def fastest_seconds(fn: Callable[[], object], warmup: int = 2, repeats: int = 15) -> float:
    """Shortest wall time of `fn`: for a peak rate, what the machine does when nothing else disturbs it."""
    return _call_times(fn, warmup, repeats)[0]


def interleaved_seconds(fns: dict[str, Callable[[], object]], warmup: int = 2, repeats: int = 15) -> dict[str, float]:
    """Median wall time of each function, the calls taking turns, so that a slow spell of a shared machine
    hits every function alike and their ratio stays fair."""
    for _ in range(warmup):
        for fn in fns.values():
            fn()
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            start = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - start)
    return {name: sorted(t)[len(t) // 2] for name, t in times.items()}


class BenchmarkFailed(SystemExit):
    """A benchmark process that failed or ran out of time; its message ends with the tail of its stderr. A
    SystemExit, so that `make bench` stops with the message alone; bench/gpu_check.py records it and goes on."""


def run_in_subprocess(name: str, arg: str | None = None, env: dict[str, str] | None = None,
                      timeout: float | None = None) -> dict:
    """bench.<name>.run(arg) in a fresh Python process (its own peak memory, threads and OpenMP runtime), with
    `env` added to the environment, killed after `timeout` seconds; returns its result or raises BenchmarkFailed."""
    call = "b.run()" if arg is None else f"b.run({arg!r})"
    code = f"import json, bench.{name} as b; print('BENCH-RESULT ' + json.dumps({call}))"
    try:
        result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                env={**os.environ, **(env or {})}, timeout=timeout)
    except subprocess.TimeoutExpired as expired:
        stderr = expired.stderr or b""  # bytes even under text=True: the process was killed mid-stream
        if isinstance(stderr, bytes):
            stderr = stderr.decode(errors="replace")
        raise BenchmarkFailed(f"benchmark {name} {arg or ''} timed out after {timeout:.0f} s:\n"
                              f"{stderr[-3000:]}") from None
    if result.returncode:
        raise BenchmarkFailed(f"benchmark {name} {arg or ''} failed:\n{result.stderr[-3000:]}")
    line = [l for l in result.stdout.splitlines() if l.startswith("BENCH-RESULT ")][-1]
    return json.loads(line.removeprefix("BENCH-RESULT "))
