"""The training loop every stage shares: seeded data order, checkpoint/resume, NaN guard, progress bar and
dvclive logging (the device, DDP, threads and deterministic kernels it runs under: bss.train.runtime).

Reproducibility rests on one rule: everything random in step k is a function of (seed, k, rank). The batch
of step k is positions [k*B, (k+1)*B) of an endless stream of per-epoch permutations seeded by (seed, epoch);
the dataset's augmentation is seeded by (seed, epoch, index) (`SnippetDataset.set_epoch`); torch's global RNG
(dropout) is reseeded from (seed, k, rank) before each step. A checkpoint therefore needs only the weights,
the optimizer state and the step, and a resumed run repeats the uninterrupted one bit for bit on CPU.

Under `torchrun --nproc_per_node N` every rank takes its contiguous share B/N of the same global batch and
DistributedDataParallel averages the gradients, which equals the single-process gradient of the global
batch's mean loss (up to float summation order, and up to BatchNorm, whose batch statistics are per rank).

Bit-identical weights also need the same float summation order: the loop turns on torch's deterministic
algorithms (`set_deterministic`), and on CPU the order still depends on the thread count (oneDNN, MKL and
torch's reductions split work by thread), so a resume state saved under another count is not resumed
(docs/training.md, "Determinism").
"""
from __future__ import annotations

import copy
import hashlib
import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping

import numpy as np
import torch
import torch.distributed as dist
from torch import nn
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, Dataset, Sampler
from tqdm import tqdm

from bss.errors import NonFiniteLossError  # defined apart so that stages/cli.py need not import torch
from bss.io import atomic_write
from bss.io import file_record, file_sha256, write_json  # noqa: F401  (re-exported: the stages' trainers use them)
from bss.nets import to_device
from bss.report.timings import note_training
from bss.train.resume_state import (claim_state, finish_state, live_files, release_state,  # noqa: F401  (re-exported)
                                    restore_live, state_dir_for)
from bss.train.runtime import (Runtime, autocast, close_runtime, init_runtime,  # noqa: F401  (re-exported)
                               is_main_process, resolve_device, run_record, set_cpu_allocator, set_cpu_threads,
                               set_deterministic)

LossFn = Callable[[Mapping[str, nn.Module], dict], tuple[torch.Tensor, Mapping[str, torch.Tensor]]]
CHECKPOINT = "last.pt"
LR_DROP = 0.1  # monodepth2's step schedule: every rate times 0.1 for the last quarter of training (lr_drop_at)


def step_seed(seed: int, step: int, rank: int = 0) -> int:
    """The torch RNG seed of one step on one rank: a hash of (seed, step, rank)."""
    return int(np.random.SeedSequence([seed, step, rank]).generate_state(1)[0])


class StepSampler(Sampler):
    """Batch sampler: for steps start..steps-1, this rank's share of the global batch as (epoch, index) keys.

    Global position p = step * batch_size + j lies in epoch p // n at slot p % n of that epoch's permutation
    (seeded by (seed, epoch)), so the order depends on nothing but the seed and the step.
    """

    def __init__(self, num_items: int, batch_size: int, seed: int, steps: int, start: int = 0,
                 rank: int = 0, world_size: int = 1):
        if num_items < 1:
            raise ValueError("StepSampler: the dataset is empty")
        if batch_size % world_size:
            raise ValueError(f"batch_size {batch_size} must be divisible by the number of processes {world_size}")
        self.n, self.batch_size, self.seed = num_items, batch_size, seed
        self.steps, self.start, self.rank, self.world_size = steps, start, rank, world_size
        self._perms: dict[int, np.ndarray] = {}

    def _perm(self, epoch: int) -> np.ndarray:
        if epoch not in self._perms:
            self._perms = {epoch: np.random.default_rng([self.seed, epoch]).permutation(self.n)}
        return self._perms[epoch]

    def global_batch(self, step: int) -> list[tuple[int, int]]:
        """All B (epoch, index) keys of one step, in rank order."""
        keys = []
        for p in range(step * self.batch_size, (step + 1) * self.batch_size):
            epoch = p // self.n
            keys.append((epoch, int(self._perm(epoch)[p % self.n])))
        return keys

    def __iter__(self):
        share = self.batch_size // self.world_size
        for step in range(self.start, self.steps):
            yield self.global_batch(step)[self.rank * share:(self.rank + 1) * share]

    def __len__(self) -> int:
        return self.steps - self.start


class EpochIndexed(Dataset):
    """Dataset view keyed by (epoch, index): sets the epoch (augmentation seed) before reading the item."""

    def __init__(self, dataset: Dataset):
        self.dataset = dataset

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, key: tuple[int, int]):
        epoch, index = key
        if hasattr(self.dataset, "set_epoch"):
            self.dataset.set_epoch(epoch)
        return self.dataset[index]


@dataclass
class TrainResult:
    """What a finished run reports: steps done, where it resumed from, the last logged means, speed."""

    steps: int
    resumed_from: int
    last_terms: dict[str, float] = field(default_factory=dict)
    seconds: float = 0.0
    steps_per_s: float = float("nan")


def config_fingerprint(config: Mapping) -> str:
    """sha256 of a run's resolved config (JSON, sorted keys): the resume fingerprint of `train`."""
    return hashlib.sha256(json.dumps(config, sort_keys=True, default=str).encode()).hexdigest()


def _to_device(batch, device: torch.device):
    if isinstance(batch, torch.Tensor):
        return batch.to(device, non_blocking=True)
    if isinstance(batch, Mapping):
        return {k: _to_device(v, device) for k, v in batch.items()}
    if isinstance(batch, (list, tuple)):
        return type(batch)(_to_device(v, device) for v in batch)
    return batch


def _save_atomic(obj, path: Path) -> None:
    # Through a Python file object, so that running out of disk space surfaces as OSError(ENOSPC) (torch's own
    # file writer reports it as "unexpected pos ..."), which atomic_write turns into DiskFullError.
    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            torch.save(obj, f)

    atomic_write(path, write)


def _open_live(live_dir: Path | None, resume_step: int, kept: dict[str, str] | None):
    """dvclive's logger of `live_dir`, resumed at `resume_step` from the files its checkpoint kept (`kept`)."""
    if live_dir is None:
        return None
    from dvclive import Live  # imported here: dvclive pulls in DVC, which only the main rank needs

    if resume_step > 0 and kept is not None:
        restore_live(live_dir, kept)
    # save_dvc_exp=False: a stage must not create git/DVC experiments as a side effect.
    return Live(str(live_dir), resume=resume_step > 0, dvcyaml=False, save_dvc_exp=False)


PACKAGE_DIR = Path(__file__).resolve().parents[1]  # the bss package
UNREADABLE_SUFFIX = ".unreadable"  # last.pt -> last.pt.unreadable: set aside, kept for a post-mortem


def _source_file(fn) -> Path | None:
    """The .py file defining `fn` (through functools.partial), or None for builtins."""
    fn = getattr(fn, "func", fn)
    module = sys.modules.get(getattr(fn, "__module__", None) or "")
    name = getattr(module, "__file__", None)
    return Path(name).resolve() if name and name.endswith(".py") else None


def code_fingerprint(loss_fn: Callable | None = None) -> dict[str, str]:
    """{file: sha256} of every source file of the bss package and of the file defining `loss_fn`.

    Part of the resume fingerprint: a state saved before the loss (or any bss code) changed would otherwise be
    resumed as if the killed run had used the new code. Every bss file counts, not only the imported ones, so
    that the fingerprint does not depend on what else the process happened to import; an edit anywhere in bss
    therefore restarts a killed run from step 0 (safe, and only the interrupted run pays).
    """
    files = sorted(PACKAGE_DIR.rglob("*.py"))
    extra = _source_file(loss_fn)
    if extra is not None and PACKAGE_DIR not in extra.parents:
        files.append(extra)
    base = PACKAGE_DIR.parent
    return {(str(f.relative_to(base)) if base in f.parents else str(f)): file_sha256(f) for f in files}


def _set_aside(ckpt_path: Path, reason: str, runtime: Runtime) -> int:
    """Rename an unusable resume state out of the way (main rank only) with a warning; returns step 0."""
    if runtime.is_main:
        aside = ckpt_path.with_name(ckpt_path.name + UNREADABLE_SUFFIX)
        os.replace(ckpt_path, aside)
        print(f"{ckpt_path}: {reason}; set aside as {aside.name}, starting from step 0", file=sys.stderr)
    return 0


def _resume(ckpt_path: Path, models: Mapping[str, nn.Module], optimizer: torch.optim.Optimizer,
            fingerprint: str, code: dict[str, str], threads: int | None, runtime: Runtime
            ) -> tuple[int, dict[str, str] | None]:
    """Load the resume state into `models` and `optimizer` and return its step and the dvclive files it kept
    (bss.train.resume_state.live_files), or return (0, None) leaving both as they were: when it was saved with
    other settings, code, CPU thread count or precision (ignored), or cannot be used (set aside)."""
    try:
        state = torch.load(ckpt_path, map_location=runtime.device, weights_only=True)
        step = int(state["step"])
        saved_models, saved_fingerprint, saved_code = state["models"], state["fingerprint"], state.get("code")
    except Exception as exc:  # truncated, not a torch file, refused by weights_only, or not a resume state
        return _set_aside(ckpt_path, f"unreadable resume state ({type(exc).__name__}: {exc})", runtime), None
    if saved_fingerprint != fingerprint:
        if runtime.is_main:
            print(f"{ckpt_path}: saved by a run with other settings; starting from step 0", file=sys.stderr)
        return 0, None
    if saved_code != code:
        if runtime.is_main:
            saved_code = saved_code if isinstance(saved_code, Mapping) else {}
            changed = sorted(k for k in set(code) | set(saved_code) if code.get(k) != saved_code.get(k))
            print(f"{ckpt_path}: saved by a run of other code ({', '.join(changed[:3])}"
                  f"{' ...' if len(changed) > 3 else ''} changed since); starting from step 0", file=sys.stderr)
        return 0, None
    if state.get("cpu_threads") != threads:
        # The weights depend on the thread count (module docstring): a resumed run would match neither count's.
        if runtime.is_main:
            print(f"{ckpt_path}: saved by a run with {state.get('cpu_threads')} CPU threads, this one has {threads}; "
                  "starting from step 0", file=sys.stderr)
        return 0, None
    if state.get("precision") != runtime.precision:  # the same reason: bf16 and fp32 steps round apart
        if runtime.is_main:
            print(f"{ckpt_path}: saved by a run in {state.get('precision')}, this one trains in {runtime.precision}; "
                  "starting from step 0", file=sys.stderr)
        return 0, None
    initial = {name: {k: v.clone() for k, v in m.state_dict().items()} for name, m in models.items()}
    initial_optimizer = copy.deepcopy(optimizer.state_dict())
    try:
        for name, m in models.items():
            m.load_state_dict(saved_models[name])
        optimizer.load_state_dict(state["optimizer"])
    except Exception as exc:  # weights of other shapes, a missing model: restore what the caller gave
        for name, m in models.items():
            m.load_state_dict(initial[name])
        optimizer.load_state_dict(initial_optimizer)
        return _set_aside(ckpt_path, f"does not fit the models ({type(exc).__name__}: {exc})", runtime), None
    return step, state.get("live")


def make_optimizer(models: Mapping[str, nn.Module], lr: float | Mapping[str, float]) -> torch.optim.Adam:
    """Adam over every trainable parameter of `models`, fused: one kernel for all parameters (on CPU about 4x
    faster than the per-tensor loop at the default sizes).

    lr: one rate for all, or {model name: rate} for one parameter group per model (a fresh pose net beside
    fine-tuned depth and segmentation nets needs a far larger rate than they do).
    """
    def trainable(m: nn.Module) -> list[nn.Parameter]:
        return [p for p in m.parameters() if p.requires_grad]

    if not isinstance(lr, Mapping):
        return torch.optim.Adam([p for m in models.values() for p in trainable(m)], lr=lr, fused=True)
    trained = sorted(name for name, m in models.items() if trainable(m))
    if sorted(set(lr) & set(trained)) != trained or set(lr) - set(models):
        raise ValueError(f"lr: expected a rate for each trainable model {trained}, got {sorted(lr)}")
    return torch.optim.Adam([{"params": trainable(models[name]), "lr": lr[name]} for name in trained], fused=True)


def ddp_wrapped(models: Mapping[str, nn.Module]) -> dict[str, nn.Module]:
    """`models` for a run in the process group: each one with trainable parameters in DistributedDataParallel,
    the frozen ones as they are."""
    # find_unused_parameters: some stages leave a head untrained (e.g. the outlier mask when supervised).
    return {k: DistributedDataParallel(m, find_unused_parameters=True) if any(p.requires_grad for p in
            m.parameters()) else m for k, m in models.items()}


def train(models: Mapping[str, nn.Module], loss_fn: LossFn, dataset: Dataset, *, steps: int, batch_size: int,
          lr: float | Mapping[str, float], seed: int, state_dir: str | Path, checkpoint_every: int, log_every: int,
          live_dir: str | Path | None = None, workers: int = 0, runtime: Runtime | None = None,
          fingerprint: str = "", desc: str = "train", progress: bool = True, lr_drop_at: float = 1.0) -> TrainResult:
    """Train `models` (in place) with Adam for `steps` steps of global batch `batch_size`.

    lr_drop_at: the fraction of `steps` from which every rate is `lr` x LR_DROP (1.0: never); the rate of a step
    is a function of the step alone, so a resumed run steps at the rates of the uninterrupted one.

    loss_fn(nets, batch) -> (total, terms): `nets` are the models (DDP-wrapped under torchrun), `batch` the
    collated items on the device; terms are unweighted scalars, logged by name. loss_fn runs under the
    runtime's precision (`autocast`: bf16 autocast, or no context in fp32) and computes its losses from the
    networks' float32 outputs under `in_fp32`. Modes (train/eval) are left as the caller set them.
    Resumes from `<state_dir>/last.pt` when its config fingerprint, its code fingerprint (code_fingerprint),
    its CPU thread count and its precision match; a state from other settings, code, thread count or precision
    is ignored, an unreadable one set aside (`_resume`). Checkpoints every `checkpoint_every` steps and at the
    end, each with the dvclive files of `live_dir` up to its step, which a resumed run puts back before it logs on
    (bss.train.resume_state); a full disk raises bss.io.DiskFullError and keeps the previous checkpoint.
    """
    runtime = runtime or Runtime(resolve_device("auto"))
    state_dir = Path(state_dir)
    state_dir.mkdir(parents=True, exist_ok=True)
    ckpt_path = state_dir / CHECKPOINT
    set_deterministic(runtime.device)
    threads = None  # the CPU thread count the weights depend on; None on CUDA
    if runtime.device.type == "cpu":
        threads = set_cpu_threads(workers)
        set_cpu_allocator()
    for m in models.values():
        to_device(m, runtime.device)
    optimizer = make_optimizer(models, lr)
    base_lrs = [group["lr"] for group in optimizer.param_groups]
    drop_step = round(lr_drop_at * steps)

    code = code_fingerprint(loss_fn)
    start, kept_live = (_resume(ckpt_path, models, optimizer, fingerprint, code, threads, runtime)
                        if ckpt_path.exists() else (0, None))

    nets = ddp_wrapped(models) if runtime.distributed else dict(models)

    sampler = StepSampler(len(dataset), batch_size, seed, steps, start, runtime.rank, runtime.world_size)
    loader = DataLoader(EpochIndexed(dataset), batch_sampler=sampler, num_workers=workers,
                        pin_memory=runtime.device.type == "cuda")
    live_dir = Path(live_dir) if live_dir is not None and runtime.is_main else None
    live = _open_live(live_dir, start, kept_live)
    bar = tqdm(total=steps, initial=start, desc=desc, disable=not (progress and runtime.is_main),
               dynamic_ncols=True, mininterval=1.0)
    result = TrainResult(steps=steps, resumed_from=start)
    names: list[str] = []
    buffer: list[torch.Tensor] = []  # per-step [total, *terms], kept on the device until the next sync
    last_good = start if ckpt_path.exists() and start > 0 else None
    t0 = time.perf_counter()

    def flush(done: int) -> None:
        """One host sync per log interval: average over ranks, check finiteness, log, update the bar."""
        values = torch.stack(buffer)
        buffer.clear()
        if runtime.distributed:
            dist.all_reduce(values)
            values /= runtime.world_size
        values = values.cpu().double()
        bad = ~torch.isfinite(values)
        if bad.any():
            row = int(bad.any(dim=1).nonzero()[0])
            cols = bad[row].nonzero().flatten().tolist()
            col = next((c for c in cols if c > 0), 0)  # name the term, not the weighted total, when one is bad
            term = names[col] if col > 0 else "total (weighted sum)"
            kept = f"{ckpt_path} (step {last_good})" if last_good else "none written yet"
            raise NonFiniteLossError(
                f"{desc}: loss term {term!r} became {values[row, col].item()} at step "
                f"{done - len(values) + row + 1} of {steps}; training stopped; last good checkpoint: {kept}")
        means = dict(zip(names, values.mean(dim=0).tolist()))
        result.last_terms = means
        if live is not None:
            live.step = done
            for name, value in means.items():
                live.log_metric(name, value)
            live.make_summary()
        elapsed = time.perf_counter() - t0
        bar.set_postfix(loss=f"{means['loss']:.4f}",
                        **{"snippets/s": f"{(done - start) * batch_size / max(elapsed, 1e-9):.1f}"})

    try:
        for step, batch in zip(range(start, steps), loader):
            torch.manual_seed(step_seed(seed, step, runtime.rank))
            for group, base in zip(optimizer.param_groups, base_lrs):
                group["lr"] = base * (LR_DROP if step >= drop_step else 1.0)
            batch = _to_device(batch, runtime.device)
            with autocast(runtime):  # backward runs outside it, in the dtypes the forward chose
                total, terms = loss_fn(nets, batch)
            if not names:
                names = ["loss", *terms]
            optimizer.zero_grad(set_to_none=True)
            total.backward()
            optimizer.step()
            buffer.append(torch.stack([total.detach().float()] + [
                torch.as_tensor(terms[k], device=runtime.device).detach().float() for k in names[1:]]))
            done = step + 1
            bar.update(1)
            checkpoint = done % checkpoint_every == 0 or done == steps
            if checkpoint or done % log_every == 0:
                flush(done)
            if checkpoint:
                if runtime.is_main:
                    _save_atomic({"step": done, "fingerprint": fingerprint, "code": code, "cpu_threads": threads,
                                  "precision": runtime.precision, "live": live_files(live_dir),
                                  "models": {k: m.state_dict() for k, m in models.items()},
                                  "optimizer": optimizer.state_dict()}, ckpt_path)
                if runtime.distributed:
                    dist.barrier()
                last_good = done
    finally:
        bar.close()
    result.seconds = time.perf_counter() - t0
    if steps > start:
        result.steps_per_s = (steps - start) / result.seconds
    note_training(steps - start, result.seconds, threads)
    return result
