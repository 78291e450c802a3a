"""The training loop under `torchrun --nproc_per_node 2` (gloo, CPU) matches one process on the same global
batch. Tolerance: 1e-5 absolute on every weight after 10 Adam steps. The two runs differ only in float
summation order (each rank averages its half, DDP averages the halves); the toy model has no BatchNorm,
whose per-rank batch statistics would be a real difference."""
import os
import subprocess
import sys
from pathlib import Path

import torch
from torch import nn
from torch.utils.data import Dataset

from bss.train.loop import close_runtime, init_runtime, train

ROOT = Path(__file__).resolve().parents[1]
STEPS, BATCH = 10, 8


class Pairs(Dataset):
    def __init__(self, n: int = 20):
        g = torch.Generator().manual_seed(0)
        self.x = torch.randn(n, 4, generator=g)
        self.y = torch.sin(self.x.sum(1))

    def __len__(self):
        return len(self.x)

    def __getitem__(self, i):
        return {"x": self.x[i], "y": self.y[i]}


class TwoHeads(nn.Module):
    """A trunk with a head the loss ignores, as DispNet's outlier-mask head in the supervised stage."""

    def __init__(self):
        super().__init__()
        self.trunk = nn.Sequential(nn.Linear(4, 32), nn.Tanh())
        self.used, self.ignored = nn.Linear(32, 1), nn.Linear(32, 1)

    def forward(self, x):
        h = self.trunk(x)
        return self.used(h), self.ignored(h)


def loss(nets, batch):
    mse = ((nets["net"](batch["x"])[0].squeeze(1) - batch["y"]) ** 2).mean()
    return mse, {"mse": mse}


def toy() -> nn.Module:
    torch.manual_seed(0)
    return TwoHeads()


def fit(out: Path, runtime=None) -> nn.Module:
    model = toy()
    train({"net": model}, loss, Pairs(), steps=STEPS, batch_size=BATCH, lr=0.01, seed=5, state_dir=out / "state",
          checkpoint_every=5, log_every=5, runtime=runtime, progress=False)
    return model


def test_two_processes_match_one_on_the_same_global_batch(tmp_path):
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2", __file__,
           str(tmp_path / "ddp")]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    ddp = torch.load(tmp_path / "ddp/weights.pt", weights_only=True)
    single = fit(tmp_path / "single").state_dict()
    assert ddp.keys() == single.keys()
    for name in single:
        assert torch.allclose(ddp[name], single[name], rtol=0, atol=1e-5), name
    untrained = toy().state_dict()
    assert max((single[k] - untrained[k]).abs().max() for k in single) > 1e-2  # the tolerance is meaningful
    assert torch.equal(ddp["ignored.weight"], untrained["ignored.weight"])


if __name__ == "__main__":  # one torchrun rank
    rt = init_runtime("cpu")
    assert rt.world_size == 2
    trained = fit(Path(sys.argv[1]), rt)
    if rt.is_main:
        torch.save(trained.state_dict(), Path(sys.argv[1]) / "weights.pt")
    close_runtime(rt)
