"""A torchrun worker does not outlive its launcher.

torchrun starts each worker in a session of its own, so a SIGKILL to the process group of `dvc repro` (or to
torchrun alone) ends torchrun but not its workers: they trained on and wrote the resume state that the rerun
then read. So a worker asks the kernel for SIGKILL when its parent dies (Linux's parent-death signal, prctl
PR_SET_PDEATHSIG), and exits at once when its parent is no longer the one seen first, i.e. the launcher died
before the request. Both happen as early as a stage process can (stages/__init__.py, before torch loads, which
leaves the interpreter's start as the only window) and again in bss.train.runtime.init_runtime, for workers
started without the stages package. The signal follows the thread that started the worker: torchrun starts
them from its main thread, which lives as long as torchrun does.

This module imports neither torch nor numpy: it runs before them.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys

TORCHRUN_ENV = "TORCHELASTIC_RUN_ID"  # set by torchrun's agent in every worker's environment
_PR_SET_PDEATHSIG = 1  # prctl(2) option: the signal this process gets when its parent dies
_launcher: int | None = None  # the parent pid this process saw first


def die_with_launcher() -> bool:
    """Under torchrun, SIGKILL this process when its launcher dies, and exit (status 1) if it has died
    already; returns whether the process is a torchrun worker. Outside torchrun (one `python` process, whose
    group `dvc repro`'s signals reach) it does nothing."""
    global _launcher
    if TORCHRUN_ENV not in os.environ:
        return False
    if _launcher is None:
        _launcher = os.getppid()
        libc_name = ctypes.util.find_library("c") if sys.platform.startswith("linux") else None
        if libc_name is not None:
            ctypes.CDLL(libc_name, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != _launcher:
        print(f"bss: the launcher that started this torchrun worker (pid {_launcher}) has ended; stopping",
              file=sys.stderr)
        os._exit(1)
    return True
