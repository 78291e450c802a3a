"""Same params, same bits (issue 15): a bootstrapped stage run twice in fresh processes writes bit-identical
weights, and a resume state saved under another CPU thread count is not resumed.

The comparison holds per thread count, not across counts: oneDNN's convolutions, MKL's batched matmuls and
torch's reductions split their sums by thread, so 1 and 2 threads give different float rounding (every
network's forward or backward differs in the last bits). Each count is therefore checked on its own
(docs/training.md, "Determinism"). The run is cs2k-shaped (supervised on cs, snippets of k at 32x96): the
stage whose weights changed on a fresh clone.
"""
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from torch import nn
from torch.utils.data import Dataset

from bss.nets import load_model
from bss.train.loop import train

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "profiles" / "tiny.yaml"
WEIGHTS = ("depth.pt", "seg.pt", "pose.pt")


def stage(name: str):
    import importlib

    return importlib.import_module(f"stages.{name}").main


@pytest.fixture(scope="module")
def teacher(tiny_data, tmp_path_factory):
    """supervise_cs -> freeze_cs on tiny data, and tiny k snippets: the inputs of a bootstrap_cs2k run."""
    work = tmp_path_factory.mktemp("determinism")
    cs, k = tiny_data("cs"), tiny_data("k", splits={"snippets": 4}, width=96)
    stage("supervise")(["--dataset", "cs", "--data", str(cs),
                        "--imported", str(ROOT / "models" / "imported" / "cs"), "--out", str(work / "sup"), "--live",
                        str(work / "live_sup"), "--params", str(TINY)])
    stage("freeze")(["--dataset", "cs", "--checkpoint", str(work / "sup"), "--out", str(work / "frz"),
                     "--params", str(TINY)])
    return {"work": work, "k": k}


def bootstrap_in_fresh_process(teacher: dict, out: Path, threads: int) -> dict[str, dict]:
    """Run stages.bootstrap (cs2k, tiny profile) in a new Python process with `threads` CPU threads; its weights."""
    work = teacher["work"]
    cmd = [sys.executable, "-m", "stages.bootstrap", "--exp", "cs2k", "--data", str(teacher["k"]),
           "--init", str(work / "sup"), "--teacher", str(work / "frz"), "--out", str(out),
           "--live", str(out.with_name(out.name + "_live")), "--params", str(TINY)]
    # Passive waiting: on a busy machine spinning OpenMP threads made the 2-thread run up to 10x slower; it
    # changes how threads wait, not how the work is split.
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "OMP_WAIT_POLICY": "PASSIVE"}
    done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return {name: load_model(out / name)[0].state_dict() for name in WEIGHTS}


@pytest.mark.parametrize("threads", [1, 2])
def test_bootstrap_gives_the_same_weights_in_fresh_processes(teacher, tmp_path, threads):
    first = bootstrap_in_fresh_process(teacher, tmp_path / "first", threads)
    second = bootstrap_in_fresh_process(teacher, tmp_path / "second", threads)
    for name in WEIGHTS:
        a, b = first[name], second[name]
        assert a.keys() == b.keys()
        differ = [k for k in a if not torch.equal(a[k], b[k])]
        assert not differ, f"{name}: {len(differ)} tensors differ, e.g. {differ[:3]}"


class Line(Dataset):
    """y = 2x + 1 on 8 points."""

    def __len__(self) -> int:
        return 8

    def __getitem__(self, i: int) -> dict:
        x = torch.tensor([i / 8.0])
        return {"x": x, "y": 2 * x + 1}


def line_loss(nets, batch):
    mse = ((nets["net"](batch["x"]) - batch["y"]) ** 2).mean()
    return mse, {"mse": mse}


def train_line(state_dir: Path, steps: int, threads: int):
    torch.manual_seed(0)
    net = nn.Linear(1, 1)
    before = torch.get_num_threads()
    torch.set_num_threads(threads)  # conftest's OMP_NUM_THREADS keeps set_cpu_threads from changing it
    try:
        result = train({"net": net}, line_loss, Line(), steps=steps, batch_size=4, lr=0.1, seed=0,
                       state_dir=state_dir, checkpoint_every=2, log_every=2, progress=False)
    finally:
        torch.set_num_threads(before)
    return result, net


def test_a_state_saved_under_another_thread_count_is_not_resumed(tmp_path, capsys):
    train_line(tmp_path / "state", steps=2, threads=2)
    assert torch.load(tmp_path / "state" / "last.pt", weights_only=True)["cpu_threads"] == 2
    result, net = train_line(tmp_path / "state", steps=4, threads=1)
    assert result.resumed_from == 0
    assert "saved by a run with 2 CPU threads, this one has 1; starting from step 0" in capsys.readouterr().err
    _, fresh = train_line(tmp_path / "fresh", steps=4, threads=1)
    assert torch.equal(net.weight, fresh.weight) and torch.equal(net.bias, fresh.bias)
    # The same count resumes.
    result, _ = train_line(tmp_path / "state", steps=6, threads=1)
    assert result.resumed_from == 4


def test_training_turns_on_torchs_deterministic_algorithms(tmp_path):
    torch.use_deterministic_algorithms(False)
    train_line(tmp_path / "state", steps=2, threads=1)
    assert torch.are_deterministic_algorithms_enabled()
    assert not torch.is_deterministic_algorithms_warn_only_enabled()  # on CPU an op without one is refused
