"""Which CPU kernels torch may use, and the record of the machine a stage ran on.

torch picks its CPU kernels once, when it loads, by the CPU it finds: ATen's vectorised kernels (AVX-512, AVX2
or plain), oneDNN's convolution JIT and MKL's BLAS branch. Each choice changes the float rounding of training,
so one seed's weights differ between an AVX2 and an AVX-512 machine. params' `reproducible: true` pins all
three to AVX2 (x86-64-v3: every x86-64 server CPU since 2013-2015 has it) and fixes the thread count to the
cores the process may use, however busy they are. The pins are environment variables torch reads when it loads,
so `pin_before_torch` runs first in every stage process (stages/__init__.py). What this does and does not make
identical across CPUs, and what each pin costs: docs/training.md, "What is the same on every CPU".

This module imports neither torch nor numpy at load time: it must run before them.
"""
from __future__ import annotations

import os
import platform
import sys
from pathlib import Path

import yaml

# variable -> value: ATen's dispatch level, oneDNN's instruction set, MKL's conditional numerical reproducibility
PINS = {"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2", "MKL_CBWR": "AVX2"}
PARAMS_KEY = "reproducible"


def params_path_from(argv: list[str]) -> Path:
    """The stage's --params file (params.yaml when not given), from its command line."""
    for i, arg in enumerate(argv):
        if arg == "--params" and i + 1 < len(argv):
            return Path(argv[i + 1])
        if arg.startswith("--params="):
            return Path(arg.split("=", 1)[1])
    return Path("params.yaml")


def reproducible_requested(params_path: Path) -> bool:
    """params' `reproducible`, read with yaml alone: the stage validates the file when it loads it (bss.config),
    and reports a missing or malformed one there, by name."""
    try:
        raw = yaml.safe_load(params_path.read_text())
    except (OSError, yaml.YAMLError):
        return False
    return isinstance(raw, dict) and raw.get(PARAMS_KEY) is True


def pin_before_torch(argv: list[str] | None = None) -> dict[str, str]:
    """Set the pins (and OMP_NUM_THREADS) when the stage's params ask for them; returns what it set.

    A variable the user already set wins. Does nothing once torch is loaded (its choices are made: a test
    process, or a stage imported by another program)."""
    if "torch" in sys.modules or not reproducible_requested(params_path_from(sys.argv if argv is None else argv)):
        return {}
    wanted = {**PINS, "OMP_NUM_THREADS": str(usable_cores())}
    chosen = {name: value for name, value in wanted.items() if name not in os.environ}
    os.environ.update(chosen)
    return chosen


def usable_cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo on Linux), e.g. 'AMD EPYC'; platform.processor() elsewhere."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def numpy_simd() -> str:
    """numpy's SIMD: its compiled-in baseline and the dispatch targets this CPU runs, e.g. 'X86_V2 +X86_V3'."""
    from numpy._core import _multiarray_umath as umath

    dispatched = [t for t in umath.__cpu_dispatch__ if umath.__cpu_features__.get(t)]
    return " ".join([*umath.__cpu_baseline__[-1:], *(f"+{t}" for t in dispatched)])


def torch_simd() -> str:
    """ATen's CPU capability in this process ('AVX2', 'AVX512', 'DEFAULT'), or '' where torch is not loaded."""
    if "torch" not in sys.modules:
        return ""
    import torch

    return torch.backends.cpu.get_cpu_capability()


def machine_record() -> dict[str, object]:
    """Where a stage ran, for config.json and reports/timings.csv: the CPU model, its cores, numpy's and torch's
    SIMD levels, and the pins in force (those of PINS that are set, whoever set them)."""
    return {"cpu_model": cpu_model(), "cores": usable_cores(), "numpy_simd": numpy_simd(),
            "torch_simd": torch_simd(), "cpu_pins": {k: os.environ[k] for k in PINS if k in os.environ}}


def warn_if_unpinned(reproducible: bool) -> bool:
    """One line on stderr when params ask for the pins but this process has none of them set: torch was loaded
    before stages/__init__.py could set them (a stage run inside another program) and nobody set them by hand.
    A pin set to another value by hand is the user's choice, recorded in config.json. Returns True if warned."""
    if not reproducible:
        return False
    missing = [name for name in PINS if name not in os.environ]
    if missing:
        print(f"bss: params reproducible: true, but {', '.join(missing)} are not set in this process: its CPU "
              f"kernels are torch's own choice (run the stage as `python -m stages.<name>`, or set "
              f"{' '.join(f'{k}={v}' for k, v in PINS.items())} before torch loads)", file=sys.stderr)
    return bool(missing)
