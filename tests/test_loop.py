"""bss.train.loop on a toy regression: seeded data order, loss falls, exact resume (also after SIGKILL),
NaN guard, dvclive logs; a resume state that is unreadable, from other code, or cut short by a full disk."""
import csv
import errno
import importlib
import os
import pickle
import platform
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from torch import nn
from torch.utils.data import Dataset

from bss.io import DiskFullError
from bss.train import loop
from bss.train.loop import NonFiniteLossError, StepSampler, code_fingerprint, set_cpu_allocator, train

ROOT = Path(__file__).resolve().parents[1]


class ToyData(Dataset):
    """y = x·w + noise; `set_epoch` changes a per-item jitter, like SnippetDataset's augmentation."""

    def __init__(self, n: int = 24):
        g = torch.Generator().manual_seed(0)
        self.x = torch.randn(n, 4, generator=g)
        self.y = self.x @ torch.tensor([1.0, -2.0, 0.5, 3.0]) + 0.01 * torch.randn(n, generator=g)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.x)

    def __getitem__(self, i: int) -> dict:
        jitter = torch.randn(4, generator=torch.Generator().manual_seed(1000 * self.epoch + i))
        return {"x": self.x[i] + 0.01 * jitter, "y": self.y[i]}


def toy_model() -> nn.Module:
    torch.manual_seed(0)
    # Dropout makes the result depend on torch's RNG, which resume must reproduce too.
    return nn.Sequential(nn.Linear(4, 16), nn.ReLU(), nn.Dropout(0.2), nn.Linear(16, 1))


def toy_loss(nets, batch):
    error = nets["net"](batch["x"]).squeeze(1) - batch["y"]
    mse = (error ** 2).mean()
    return mse, {"mse": mse, "abs": error.abs().mean().detach()}


def run(tmp: Path, loss=toy_loss, steps: int = 12, lr: float = 0.03, **kw):
    model = toy_model()
    result = train({"net": model}, loss, ToyData(), steps=steps, batch_size=4, lr=lr, seed=3,
                   state_dir=tmp / "state", checkpoint_every=4, log_every=2, live_dir=tmp / "live",
                   progress=False, **kw)
    return model, result


def crashing_at(call: int):
    """toy_loss, but its `call`-th call raises KeyboardInterrupt: a run killed during that step."""
    calls = {"n": 0}

    def loss(nets, batch):
        calls["n"] += 1
        if calls["n"] == call:
            raise KeyboardInterrupt
        return toy_loss(nets, batch)

    return loss


def same_weights(a: nn.Module, b: nn.Module) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values()))


def test_data_order_depends_only_on_seed_and_step_and_ranks_partition_the_batch():
    s = StepSampler(10, 4, seed=1, steps=10)
    again = StepSampler(10, 4, seed=1, steps=10, start=3)
    assert list(s)[3:] == list(again)
    first_epoch = [k for step in range(3) for k in s.global_batch(step)][:10]
    assert sorted(i for _, i in first_epoch) == list(range(10)) and {e for e, _ in first_epoch} == {0}
    ranks = [list(StepSampler(10, 4, seed=1, steps=10, rank=r, world_size=2)) for r in range(2)]
    assert [a + b for a, b in zip(*ranks)] == list(s)
    with pytest.raises(ValueError, match="divisible"):
        StepSampler(10, 3, seed=1, steps=2, world_size=2)


def test_loss_falls_and_every_term_is_logged(tmp_path, bound):
    _, result = run(tmp_path, steps=40)
    rows = list(csv.DictReader(open(tmp_path / "live/plots/metrics/mse.tsv"), delimiter="\t"))
    assert [int(r["step"]) for r in rows] == list(range(2, 41, 2))
    bound("mse", float(rows[-1]["mse"]), 0.3 * float(rows[0]["mse"]))
    assert {p.stem for p in (tmp_path / "live/plots/metrics").glob("*.tsv")} == {"loss", "mse", "abs"}
    assert result.last_terms["mse"] == pytest.approx(float(rows[-1]["mse"]))


def test_rerun_is_bitwise_identical_and_a_finished_run_is_not_repeated(tmp_path):
    a, _ = run(tmp_path / "a")
    b, _ = run(tmp_path / "b")
    assert same_weights(a, b)
    c, result = run(tmp_path / "a")  # state/last.pt is at the final step
    assert result.resumed_from == 12 and same_weights(a, c)


def test_resume_after_an_interruption_gives_the_uninterrupted_weights(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        run(tmp_path / "cut", loss=crashing_at(7))  # dies during step 7: last checkpoint is step 4
    assert torch.load(tmp_path / "cut/state/last.pt", weights_only=True)["step"] == 4
    logged = [r["step"] for r in csv.DictReader(open(tmp_path / "cut/live/plots/metrics/mse.tsv"), delimiter="\t")]
    assert logged == ["2", "4", "6"]  # step 6 was logged after the checkpoint
    resumed, result = run(tmp_path / "cut")
    assert result.resumed_from == 4
    whole, _ = run(tmp_path / "whole")
    assert same_weights(resumed, whole)
    logged = [r["step"] for r in csv.DictReader(open(tmp_path / "cut/live/plots/metrics/mse.tsv"), delimiter="\t")]
    assert logged == [str(s) for s in range(2, 13, 2)]  # rows after the checkpoint were not duplicated
    assert live_files(tmp_path / "cut") == live_files(tmp_path / "whole")


def live_files(run_dir: Path) -> dict[str, bytes]:
    return {str(f.relative_to(run_dir)): f.read_bytes() for f in sorted((run_dir / "live").rglob("*")) if f.is_file()}


def test_a_run_resumed_after_dvc_removed_its_curve_writes_the_whole_curve(tmp_path):
    """`dvc repro` removes a stage's declared outputs, dvclive's metrics.json and TSVs among them, before it reruns
    the stage: the checkpoint's copy of them makes the resumed curve equal the uninterrupted one, byte for byte."""
    with pytest.raises(KeyboardInterrupt):
        run(tmp_path / "cut", loss=crashing_at(11))  # dies during step 11: last checkpoint is step 8
    shutil.rmtree(tmp_path / "cut/live/plots/metrics")
    (tmp_path / "cut/live/metrics.json").unlink()
    resumed, result = run(tmp_path / "cut")
    assert result.resumed_from == 8
    whole, _ = run(tmp_path / "whole")
    assert same_weights(resumed, whole)
    files = live_files(tmp_path / "whole")
    assert sorted(files) == ["live/metrics.json"] + [f"live/plots/metrics/{n}.tsv" for n in ("abs", "loss", "mse")]
    rows = files["live/plots/metrics/mse.tsv"].decode().splitlines()
    assert [r.split("\t")[0] for r in rows] == ["step"] + [str(s) for s in range(2, 13, 2)]
    assert live_files(tmp_path / "cut") == files


def test_lr_drop_multiplies_every_rate_from_its_step_and_a_resume_steps_at_the_same_rates(tmp_path, monkeypatch):
    seen = []  # the rates of each optimiser step
    make_optimizer = loop.make_optimizer

    def recording(models, lr):
        optimizer = make_optimizer(models, lr)
        step = optimizer.step

        def recorded_step(*args, **kwargs):
            seen.append([group["lr"] for group in optimizer.param_groups])
            return step(*args, **kwargs)

        optimizer.step = recorded_step
        return optimizer

    monkeypatch.setattr(loop, "make_optimizer", recording)
    whole, _ = run(tmp_path / "whole", lr_drop_at=0.75)  # 12 steps: steps 9-11 at a tenth of the rate
    assert seen == [[0.03]] * 9 + [[pytest.approx(0.003, rel=1e-12)]] * 3
    undropped, _ = run(tmp_path / "undropped")
    assert not same_weights(whole, undropped)

    with pytest.raises(KeyboardInterrupt):  # dies in the first dropped step: the last checkpoint, 8, is before it
        run(tmp_path / "cut", loss=crashing_at(10), lr_drop_at=0.75)
    seen.clear()
    resumed, result = run(tmp_path / "cut", lr_drop_at=0.75)
    assert result.resumed_from == 8 and seen == [[0.03]] + [[pytest.approx(0.003, rel=1e-12)]] * 3
    assert same_weights(resumed, whole)


def test_resume_after_sigkill_of_a_real_process(tmp_path):
    cut = tmp_path / "cut"
    proc = subprocess.Popen([sys.executable, __file__, str(cut)], cwd=ROOT,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    deadline = time.time() + 60
    while not (cut / "state/last.pt").exists():
        assert proc.poll() is None and time.time() < deadline, "the training process ended before a checkpoint"
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    step = torch.load(cut / "state/last.pt", weights_only=True)["step"]
    assert 0 < step < 12
    resumed, result = run(cut, loss=slow_loss)
    assert result.resumed_from == step
    whole, _ = run(tmp_path / "whole")
    assert same_weights(resumed, whole)


def test_nan_names_the_term_and_step_and_keeps_the_last_good_checkpoint(tmp_path):
    calls = {"n": 0}

    def nan_loss(nets, batch):
        calls["n"] += 1
        total, terms = toy_loss(nets, batch)
        if calls["n"] == 10:
            terms = {**terms, "abs": terms["abs"] * float("nan")}
            total = total + terms["abs"]
        return total, terms

    with pytest.raises(NonFiniteLossError, match=r"'abs' became nan at step 10 of 12.*last.pt \(step 8\)"):
        run(tmp_path, loss=nan_loss)
    state = torch.load(tmp_path / "state/last.pt", weights_only=True)
    assert state["step"] == 8 and all(torch.isfinite(v).all() for v in state["models"]["net"].values())


def test_worker_processes_load_the_batches_of_the_main_process(tiny_data, tmp_path):
    """`workers` > 0 (the paper profile's 8): each worker sets the epoch of its own copy of the dataset before
    reading an item, so the augmented batches are those of `workers: 0`, bit for bit."""
    from bss.data.snippets import SnippetDataset

    def batches(workers: int) -> list[dict]:
        seen = []

        def record(nets, batch):
            seen.append(batch)
            return (nets["net"].weight ** 2).sum(), {}

        data = SnippetDataset(tiny_data("cs"), "train", augment=True, scale_max=1.15, seed=3)
        train({"net": nn.Linear(1, 1)}, record, data, steps=6, batch_size=2, lr=0.1, seed=3, workers=workers,
              state_dir=tmp_path / f"workers{workers}", checkpoint_every=6, log_every=6, progress=False)
        return seen

    main, pooled = batches(0), batches(2)
    assert len(main) == len(pooled) == 6  # 3 epochs of the 4 frames
    for a, b in zip(main, pooled):
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert not torch.equal(main[0]["images"], main[2]["images"])  # not a comparison of constants


def test_state_saved_with_other_settings_is_not_resumed(tmp_path):
    run(tmp_path, fingerprint="a")
    _, result = run(tmp_path, fingerprint="b")
    assert result.resumed_from == 0


class Malicious:
    """A pickle that would run a command when loaded without weights_only."""

    def __reduce__(self):
        return (os.system, ("echo pwned",))


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")  # the malicious file is a plain pickle
@pytest.mark.parametrize("damage", ["truncated", "malicious", "other models"])
def test_an_unusable_resume_state_is_set_aside_and_training_restarts(tmp_path, capsys, damage):
    whole, _ = run(tmp_path / "whole")
    state = tmp_path / "cut/state/last.pt"
    state.parent.mkdir(parents=True)
    if damage == "truncated":
        good = (tmp_path / "whole/state/last.pt").read_bytes()
        state.write_bytes(good[: len(good) // 2])
    elif damage == "malicious":
        state.write_bytes(pickle.dumps(Malicious()))
    else:  # a readable state of this run's settings whose weights fit another model
        saved = torch.load(tmp_path / "whole/state/last.pt", weights_only=True)
        saved["models"]["net"] = nn.Linear(4, 2).state_dict()
        torch.save(saved, state)
    damaged = state.read_bytes()
    model, result = run(tmp_path / "cut")
    assert result.resumed_from == 0 and same_weights(model, whole)
    assert f"{state}: " in capsys.readouterr().err
    assert (state.parent / "last.pt.unreadable").read_bytes() == damaged
    assert torch.load(state, weights_only=True)["step"] == 12


def test_a_state_that_does_not_fit_restores_the_optimizer_with_a_rate_per_model(tmp_path, capsys):
    """The optimizer of per-model rates (one Adam group each) is restored as it was, groups and rates."""
    def two_nets():
        torch.manual_seed(0)
        return {"net": toy_model(), "gain": nn.Linear(1, 1)}

    def loss(nets, batch):
        mse = ((nets["gain"](nets["net"](batch["x"])).squeeze(1) - batch["y"]) ** 2).mean()
        return mse, {"mse": mse}

    def fit(tmp: Path):
        models = two_nets()
        result = train(models, loss, ToyData(), steps=12, batch_size=4, lr={"net": 0.03, "gain": 0.01}, seed=3,
                       state_dir=tmp / "state", checkpoint_every=4, log_every=2, progress=False)
        return models, result

    whole, _ = fit(tmp_path / "whole")
    saved = torch.load(tmp_path / "whole/state/last.pt", weights_only=True)
    saved["models"]["gain"] = nn.Linear(2, 1).state_dict()
    (tmp_path / "cut/state").mkdir(parents=True)
    torch.save(saved, tmp_path / "cut/state/last.pt")
    models, result = fit(tmp_path / "cut")
    assert result.resumed_from == 0 and "does not fit the models" in capsys.readouterr().err
    assert all(same_weights(models[k], whole[k]) for k in whole)


LOSS_MODULE = """
def loss(nets, batch):
    error = nets["net"](batch["x"]).squeeze(1) - batch["y"]
    mse = (error ** 2).mean() * {scale}
    return mse, {{"mse": mse}}
"""


def test_a_state_saved_before_the_loss_code_changed_is_not_resumed(tmp_path, monkeypatch, capsys):
    source = tmp_path / "code" / "fault_loss.py"
    source.parent.mkdir()
    source.write_text(LOSS_MODULE.format(scale=1.0))
    monkeypatch.syspath_prepend(str(source.parent))
    module = importlib.import_module("fault_loss")
    run(tmp_path, loss=module.loss, steps=8)
    _, same = run(tmp_path, loss=module.loss, steps=8)
    assert same.resumed_from == 8  # unchanged code: resumed (here: already finished)

    source.write_text(LOSS_MODULE.format(scale=2.0))  # the loss changed between the killed run and its rerun
    module = importlib.reload(module)
    _, changed = run(tmp_path, loss=module.loss, steps=8)
    assert changed.resumed_from == 0
    assert f"saved by a run of other code ({source} changed since)" in capsys.readouterr().err


def test_the_code_fingerprint_covers_every_bss_source_file():
    code = code_fingerprint(toy_loss)
    assert {"bss/losses.py", "bss/train/loop.py", "bss/data/snippets/readers.py", "tests/test_loop.py"} <= set(code)
    assert code["bss/losses.py"] == __import__("hashlib").sha256((ROOT / "bss/losses.py").read_bytes()).hexdigest()


def test_a_full_disk_at_a_checkpoint_names_it_and_keeps_the_last_good_one(tmp_path, monkeypatch):
    real_save, saves = torch.save, []

    def save_until_the_disk_fills(obj, f, *args, **kwargs):
        saves.append(obj["step"])
        if len(saves) == 2:  # the checkpoint of step 8
            f.write(b"PK\x03\x04 half an archive")
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_save(obj, f, *args, **kwargs)

    monkeypatch.setattr(torch, "save", save_until_the_disk_fills)
    state = tmp_path / "state/last.pt"
    with pytest.raises(DiskFullError, match=rf"{state}: the disk is full"):
        run(tmp_path)
    monkeypatch.undo()
    assert saves == [4, 8] and torch.load(state, weights_only=True)["step"] == 4
    assert [p.name for p in state.parent.iterdir()] == ["last.pt"]  # the half-written temporary file is gone


def slow_loss(nets, batch):
    """The toy loss, slowed down so that the SIGKILL test reliably lands between two checkpoints."""
    time.sleep(0.1)
    return toy_loss(nets, batch)


if __name__ == "__main__":  # the process that test_resume_after_sigkill_of_a_real_process kills
    run(Path(sys.argv[1]), loss=slow_loss)


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="mallopt is glibc's")
def test_cpu_allocator_settings_are_accepted_by_glibc():
    assert set_cpu_allocator() is True
    assert set_cpu_allocator() is True  # idempotent: every training stage calls it


def test_busy_cores_sees_another_process_keeping_a_core_busy():
    from bss.train.runtime import busy_cores
    spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.3)
        busy = busy_cores(os.sched_getaffinity(0), seconds=0.5)
    finally:
        spinner.kill()
        spinner.wait()
    assert busy >= 0.7  # the spinner's core (more if the machine is busier), never this process's own sleep


@pytest.mark.parametrize("busy, workers, expected", [(0.0, 0, 2), (0.4, 0, 2), (1.0, 0, 1), (1.9, 0, 1),
                                                     (0.0, 1, 1), (1.0, 1, 1)])
def test_threads_are_the_free_cores_less_the_workers_and_chosen_once(monkeypatch, busy, workers, expected):
    import bss.train.runtime as runtime
    monkeypatch.delenv("OMP_NUM_THREADS")
    monkeypatch.setattr(runtime, "_chosen_threads", None)
    monkeypatch.setattr(runtime.os, "sched_getaffinity", lambda pid: {0, 1})
    monkeypatch.setattr(runtime, "busy_cores", lambda cores: busy)
    try:
        assert runtime.set_cpu_threads(workers) == expected == torch.get_num_threads()
        monkeypatch.setattr(runtime, "busy_cores", lambda cores: 2.0 - busy)  # the load changed meanwhile
        assert runtime.set_cpu_threads(workers) == expected  # the weights depend on the count: it stays
    finally:
        torch.set_num_threads(1)  # as conftest set it for the rest of the tests


def test_an_explicit_omp_num_threads_fixes_the_count(monkeypatch):
    import bss.train.runtime as runtime
    monkeypatch.setattr(runtime, "_chosen_threads", None)
    monkeypatch.setattr(runtime, "busy_cores", lambda cores: pytest.fail("OMP_NUM_THREADS was set: no sampling"))
    assert runtime.set_cpu_threads(0) == torch.get_num_threads() == 1
