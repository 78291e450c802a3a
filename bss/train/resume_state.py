"""A training stage's resume state, <out>.state/: where it lies, the one run that may use it at a time, and the
training curve kept with its checkpoint (split from bss.train.loop, which re-exports state_dir_for and
finish_state).

The curve: `dvc repro` removes a stage's declared outputs before it runs it, the dvclive files among them
(<live>/metrics.json, <live>/plots/metrics/*.tsv), so a run resumed under DVC would log only the steps after
its checkpoint. Each checkpoint therefore holds the dvclive files as they stand at its step (`live_files`), and
a resumed run writes them back (`restore_live`) before it logs on: the curve is whole, equal to the
uninterrupted run's byte for byte.
"""
from __future__ import annotations

import fcntl
import os
import shutil
from pathlib import Path

import torch.distributed as dist

from bss.train.runtime import Runtime

LOCK = "lock"  # in the state folder: the pid of the run that holds it
LIVE_FILES = ("metrics.json", "plots/metrics")  # what dvclive writes under a live folder (a file, a folder)


class StateInUseError(OSError):
    """Another live process holds a stage's resume state; the message names the folder and the process."""


_held: dict[str, int] = {}  # state folder (absolute) -> the descriptor of its flock-ed lock file


def state_dir_for(out_dir: str | Path) -> Path:
    """Where a stage keeps its resume state: beside its output folder, not in it, because `dvc repro`
    deletes a stage's outputs before running it and a killed run must still find its last checkpoint."""
    out_dir = Path(out_dir)
    return out_dir.with_name(out_dir.name + ".state")


def claim_state(state_dir: str | Path, runtime: Runtime) -> None:
    """Make this run the only user of `state_dir` until `release_state` (or the process's end, however it ends:
    the kernel drops the lock of a dead process). Raises StateInUseError while another run holds it.

    Two runs writing one resume state (a rerun beside a killed run's workers that lived on, two shells) would
    each resume from what the other wrote. The main rank holds an exclusive flock on <state_dir>/lock, which
    records its pid; the other ranks wait for its claim and raise the same error when it fails. Claiming a
    folder this process holds already does nothing.
    """
    key = os.path.abspath(state_dir)
    refused = [""]  # the main rank's error message, sent to every rank
    if runtime.is_main and key not in _held:
        try:
            _held[key] = _lock(Path(key))
        except StateInUseError as exc:
            refused = [str(exc)]
    if runtime.distributed:
        dist.broadcast_object_list(refused, src=0)
    if refused[0]:
        raise StateInUseError(refused[0])


def _lock(state_dir: Path) -> int:
    path = state_dir / LOCK
    while True:
        state_dir.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 32).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise StateInUseError(f"{state_dir}: this stage's resume state is in use by another run (pid {holder}); "
                                  "let it finish or stop it, then run the stage again") from None
        try:
            current = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            current = False
        if current:
            break
        os.close(fd)  # the holder's finish_state removed the folder while this waited: lock the new one
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    return fd


def release_state(state_dir: str | Path) -> None:
    """End this process's claim on `state_dir` (no-op without one)."""
    fd = _held.pop(os.path.abspath(state_dir), None)
    if fd is not None:
        os.close(fd)


def finish_state(state_dir: str | Path) -> None:
    """Drop the resume state of a run that completed (its weights are the stage's output now), then the claim."""
    shutil.rmtree(state_dir, ignore_errors=True)
    release_state(state_dir)


def live_files(live_dir: Path | None) -> dict[str, str]:
    """{path relative to `live_dir`: text} of the dvclive files (LIVE_FILES) as they stand; {} without a folder."""
    if live_dir is None:
        return {}
    files: dict[str, str] = {}
    for name in LIVE_FILES:
        path = live_dir / name
        for f in sorted(path.rglob("*")) if path.is_dir() else [path] if path.is_file() else []:
            if f.is_file():
                files[f.relative_to(live_dir).as_posix()] = f.read_bytes().decode()
    return files


def restore_live(live_dir: Path, files: dict[str, str]) -> None:
    """Put back the dvclive files of a checkpoint (`live_files`): the rows logged after it (by the run that was
    killed) go, the rows up to it return where `dvc repro` removed them."""
    for name in LIVE_FILES:
        path = live_dir / name
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink(missing_ok=True)
    for name, text in files.items():
        (live_dir / name).parent.mkdir(parents=True, exist_ok=True)
        (live_dir / name).write_bytes(text.encode())
