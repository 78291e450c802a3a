"""Where a training stage runs: the device, the DDP process group, CPU threads, the allocator, deterministic
kernels, and the record of these in a stage's config.json (split from bss.train.loop, which re-exports them).
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os
from dataclasses import dataclass
from typing import Any

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class Runtime:
    """Where this process trains: its device and its place among the torchrun ranks (1 rank without DDP)."""

    device: torch.device
    rank: int = 0
    world_size: int = 1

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


def init_runtime(device: str = "auto") -> Runtime:
    """Set up the device, and the process group when launched by torchrun (gloo on CPU, nccl on CUDA)."""
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    dev = resolve_device(device)
    set_deterministic(dev)  # before any CUDA work: cuBLAS reads its workspace setting once
    if world_size == 1:
        return Runtime(dev)
    rank, local_rank = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    if dev.type == "cuda":
        dev = torch.device("cuda", local_rank)
        torch.cuda.set_device(dev)
    if not dist.is_initialized():
        dist.init_process_group("nccl" if dev.type == "cuda" else "gloo")
    return Runtime(dev, rank=rank, world_size=world_size)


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


def set_cpu_threads(workers: int) -> int:
    """Give each process the cores left after its DataLoader workers, shared among the local ranks.

    Torch's default (every core) oversubscribes once a worker or another rank runs beside it, and on a small
    machine that is costly: OpenMP threads spin-wait for a descheduled sibling (measured on 2 cores: up to
    10x slower steps). Without a competitor the second thread pays: 0.54 s -> 0.32 s per bootstrapped step at
    the default sizes, hence `workers: 0` on 2 cores. An explicit OMP_NUM_THREADS (torchrun sets 1) is
    respected. Returns the thread count in use.
    """
    if "OMP_NUM_THREADS" not in os.environ:
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        local_world = int(os.environ.get("LOCAL_WORLD_SIZE", "1"))
        torch.set_num_threads(max(1, cores // local_world - workers))
    return torch.get_num_threads()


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
    """Where a stage ran, for its config.json: the device, and on CPU the thread count its weights depend on
    (oneDNN and torch split their sums by thread; docs/training.md, "Determinism")."""
    threads = set_cpu_threads(workers) if runtime.device.type == "cpu" else None
    return {"device": runtime.device.type, "cpu_threads": threads}
