"""Where a training stage runs: the device, its precision, the DDP process group, CPU threads, the allocator,
deterministic kernels, and the record of these in a stage's config.json (split from bss.train.loop, which
re-exports them).
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys
import time
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import torch.distributed as dist

from bss.config import PRECISIONS
from bss.cpu_pins import machine_record
from bss.launcher import die_with_launcher


@dataclass(frozen=True)
class Runtime:
    """Where this process trains: its device, its precision ('fp32' or 'bf16', resolved: `resolve_precision`)
    and its place among the torchrun ranks (1 rank without DDP)."""

    device: torch.device
    rank: int = 0
    world_size: int = 1
    precision: str = "fp32"

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1


def is_main_process() -> bool:
    """True outside torchrun and on its rank 0: the one process that writes reports."""
    return int(os.environ.get("RANK", "0")) == 0


def resolve_device(name: str) -> torch.device:
    """'auto' -> CUDA when present, else CPU; 'cpu' / 'cuda' as given (a clear error if CUDA is missing)."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        # A ValueError like every bad params value: the stages print it as one line (stages.cli).
        raise ValueError("params device: 'cuda' requested but torch sees no CUDA device (use 'auto' or 'cpu')")
    if name not in ("cpu", "cuda"):
        raise ValueError(f"device: expected 'auto', 'cpu' or 'cuda', got {name!r}")
    return torch.device(name)


def resolve_precision(name: str, device: torch.device) -> str:
    """'auto' -> 'bf16' on a CUDA device with native bf16 (Ampere and later), else 'fp32'; 'fp32' as given;
    'bf16' on the CPU (its autocast has bf16) or on a CUDA device with native bf16, else a clear error.

    Emulated bf16 (torch.cuda.is_bf16_supported's default on older GPUs) does not count: it runs slower than fp32.
    """
    if name not in PRECISIONS:
        raise ValueError(f"precision: expected one of {list(PRECISIONS)}, got {name!r}")
    native_bf16 = device.type == "cuda" and torch.cuda.is_bf16_supported(including_emulation=False)
    if name == "auto":
        return "bf16" if native_bf16 else "fp32"
    if name == "bf16" and device.type == "cuda" and not native_bf16:
        raise ValueError(f"params precision: 'bf16' requested but {torch.cuda.get_device_name(device)} has no native "
                         f"bf16 (use 'auto' or 'fp32')")
    return name


def autocast(runtime: Runtime) -> AbstractContextManager:
    """The region of a training step's forward passes and loss: bf16 autocast on the runtime's device, or in
    fp32 no context at all (the same bits as before `precision` existed). The losses leave it with `in_fp32`."""
    if runtime.precision == "fp32":
        return nullcontext()
    return torch.autocast(runtime.device.type, dtype=torch.bfloat16)


def in_fp32(device: torch.device) -> AbstractContextManager:
    """Autocast off for the loss maths on `device` (geometry, SSIM, reductions) on the networks' float32 outputs
    (bss.nets): bf16 keeps 8 significant bits, so a pixel coordinate between 256 and 512 would round to a multiple
    of 2 px, and the fused CPU kernel takes float32 only. No context at all outside an autocast region."""
    if not torch.is_autocast_enabled(device.type):
        return nullcontext()
    return torch.autocast(device.type, enabled=False)


def init_runtime(device: str = "auto", precision: str = "auto") -> Runtime:
    """Set up the device and its precision (`resolve_precision`), and the process group when launched by
    torchrun (gloo on CPU, nccl on CUDA); a torchrun worker dies with its launcher (bss.launcher)."""
    die_with_launcher()  # again: a worker started without the stages package (tests, bench) is guarded first here
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    dev = resolve_device(device)
    set_deterministic(dev)  # before any CUDA work: cuBLAS reads its workspace setting once
    if world_size == 1:
        return Runtime(dev, precision=resolve_precision(precision, dev))
    rank, local_rank = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    if dev.type == "cuda":
        dev = torch.device("cuda", local_rank)
        torch.cuda.set_device(dev)
    if not dist.is_initialized():
        dist.init_process_group("nccl" if dev.type == "cuda" else "gloo")
    return Runtime(dev, rank=rank, world_size=world_size, precision=resolve_precision(precision, dev))


def close_runtime(runtime: Runtime) -> None:
    """Tear down the process group that `init_runtime` created (no-op for one process)."""
    if runtime.distributed and dist.is_initialized():
        dist.destroy_process_group()


def set_deterministic(device: torch.device) -> None:
    """Deterministic kernels wherever torch has them: same inputs, same bits (docs/training.md, "Determinism").

    On CPU every op of the stages already was deterministic for a fixed thread count (no bit of the networks' or
    snippet_loss's forward and backward changed when this was turned on); the mode keeps it so by refusing an
    op without a deterministic kernel, and fills memory from torch.empty with NaN, so that a read of memory left
    over from an earlier step (set_cpu_allocator keeps freed memory) stops the run with NonFiniteLossError
    instead of changing its result. On CUDA cuBLAS needs a fixed workspace (CUBLAS_WORKSPACE_CONFIG, read when
    its handle is created), and the backward of grid_sample, bilinear interpolate and reflection padding has no
    deterministic CUDA kernel (atomic adds): warn_only names those ops instead of refusing them.
    """
    if device.type == "cuda":
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    torch.use_deterministic_algorithms(True, warn_only=device.type == "cuda")


def busy_cores(cores: set[int], seconds: float = 0.3) -> float:
    """How many of `cores` other processes keep busy: the cores' non-idle share over `seconds`, from
    /proc/stat, less this process's own CPU time (its spinning OpenMP threads). 0.0 where /proc/stat is
    unreadable (not Linux)."""
    def sample() -> dict[int, tuple[int, int]]:
        ticks = {}
        for line in Path("/proc/stat").read_text().splitlines():
            name, *fields = line.split()
            if name.startswith("cpu") and name[3:].isdigit() and int(name[3:]) in cores:
                values = [int(v) for v in fields]
                ticks[int(name[3:])] = (sum(values), values[3] + values[4])  # (all, idle + iowait)
        return ticks
    try:
        before, own_before, t0 = sample(), _own_cpu_seconds(), time.perf_counter()
        time.sleep(seconds)
        after, own, elapsed = sample(), _own_cpu_seconds() - own_before, time.perf_counter() - t0
    except (OSError, ValueError, IndexError):
        return 0.0
    busy = 0.0
    for cpu, (total, idle) in after.items():
        d_total, d_idle = total - before.get(cpu, (0, 0))[0], idle - before.get(cpu, (0, 0))[1]
        busy += 1.0 - d_idle / d_total if d_total > 0 else 0.0
    return max(0.0, busy - own / elapsed)


def _own_cpu_seconds() -> float:
    times = os.times()
    return times.user + times.system


_chosen_threads: int | None = None  # one choice per process: the weights depend on it (run_record repeats it)


def set_cpu_threads(workers: int) -> int:
    """Give each process the cores that are free, less its DataLoader workers, shared among the local ranks.

    A busy core costs far more than it gives: OpenMP threads spin-wait at every parallel region for a sibling
    the OS has descheduled, so a bootstrapped step with 2 threads beside one other busy process took 1.46 s
    against 0.34 s alone, and 0.54 s on 1 thread (bench/loaded.py). So the cores another process keeps busy
    (`busy_cores`, sampled once when the stage starts) are left to it, as are the workers' (`workers: 0` on 2
    cores: a worker's core made the step 1.7x slower). The count is chosen once per process, printed when it is
    below the cores, and recorded in config.json, because the weights depend on it (docs/training.md,
    "Determinism"); an explicit OMP_NUM_THREADS (torchrun sets 1) is respected and fixes it. Returns the count.
    """
    global _chosen_threads
    if "OMP_NUM_THREADS" in os.environ:
        return torch.get_num_threads()
    if _chosen_threads is None:
        cores = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else set(range(os.cpu_count() or 1))
        local_world = int(os.environ.get("LOCAL_WORLD_SIZE", "1"))
        busy = busy_cores(cores) if local_world == 1 else 0.0  # ranks beside each other would count each other
        free = len(cores) - int(busy + 0.5)
        _chosen_threads = max(1, free // local_world - workers)
        if _chosen_threads < len(cores) // local_world - workers:
            print(f"bss: {busy:.1f} of {len(cores)} cores busy with other processes: training on {_chosen_threads} "
                  f"thread(s); the weights differ from a run on more (OMP_NUM_THREADS fixes the count)",
                  file=sys.stderr)
    torch.set_num_threads(_chosen_threads)
    return _chosen_threads


# glibc mallopt parameters (malloc.h) and the values set_cpu_allocator gives them.
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3
_ALLOCATOR_SETTINGS = ((_M_MMAP_THRESHOLD, 32 << 20), (_M_TRIM_THRESHOLD, 1 << 30), (_M_TOP_PAD, 64 << 20))


def set_cpu_allocator() -> bool:
    """Keep freed tensor memory in the process instead of returning it to the OS (glibc only).

    By default glibc serves the many multi-MB activations of a step with fresh mmap pages and trims the heap
    when they are freed, so every step pays page faults on memory it used a moment ago (the reason PyTorch's
    CPU tuning guide suggests jemalloc). Raising the mmap and trim thresholds made the bootstrapped step about
    10% faster on 2 cores (bench/train_steps.py). Returns False where glibc's mallopt is not available.
    """
    libc_name = ctypes.util.find_library("c")
    if libc_name is None:
        return False
    try:
        mallopt = ctypes.CDLL(libc_name).mallopt
    except (OSError, AttributeError):  # a libc without mallopt (macOS, musl)
        return False
    return all(mallopt(param, value) == 1 for param, value in _ALLOCATOR_SETTINGS)


def run_record(runtime: Runtime, workers: int) -> dict[str, Any]:
    """Where a stage ran, for its config.json: the device and the precision it trained in, on CPU the thread
    count its weights depend on (oneDNN and torch split their sums by thread; docs/training.md, "Determinism"),
    and the machine: CPU model, numpy's and torch's SIMD levels and the CPU pins in force (bss.cpu_pins)."""
    threads = set_cpu_threads(workers) if runtime.device.type == "cpu" else None
    return {"device": runtime.device.type, "precision": runtime.precision, "cpu_threads": threads,
            "machine": machine_record()}
