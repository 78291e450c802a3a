"""Training-step throughput at the default profile (params.yaml): the supervised, bootstrapped and
self-supervised-only steps, each with its FLOPs counted by torch's FlopCounterMode (forward + backward).

The networks are set up as the training stages set them up (bss.nets.to_device's memory format, the loop's
allocator settings, the student's BatchNorm statistics frozen, frozen teachers, the loop's fused Adam), on random frames of the default size.
Model FLOP utilisation is computed by bench/__main__.py against the matmul rate measured in the same run.
"""
from __future__ import annotations

import torch
from torch.utils.flop_counter import FlopCounterMode

from bench.common import peak_rss_mib, seconds_per_call
from bss.config import load_params
from bss.data.classes import CLASSES
from bss.nets import build_model, to_device
from bss.train.bootstrap import SELFSUP_TERMS, BootstrapLoss, freeze, freeze_batchnorm_statistics
from bss.train.loop import make_optimizer, set_cpu_allocator, set_cpu_threads
from bss.train.supervised import supervised_loss

DEVICE = torch.device("cpu")


def _frames(b: int, t: int, h: int, w: int, g: torch.Generator) -> dict:
    f = 0.6 * w
    K = torch.tensor([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1.0]]).expand(b, 3, 3).clone()
    return {"images": torch.rand(b, t, 3, h, w, generator=g), "K": K}


def _measure(nets: dict, loss_fn, batch: dict, items: int, unit: str) -> dict:
    optimizer = make_optimizer(nets, lr=1e-4)

    def step():
        optimizer.zero_grad(set_to_none=True)
        total, _ = loss_fn(nets, batch)
        total.backward()
        optimizer.step()

    step()
    with FlopCounterMode(display=False) as counter:
        step()
    seconds = seconds_per_call(step, warmup=2, repeats=15)
    return {"seconds_per_step": seconds, "gflop_per_step": counter.get_total_flops() / 1e9,
            "items_per_second": items / seconds, "unit": unit, "batch": items}


def run(kind: str) -> dict:
    """kind: supervised | bootstrap | selfsup (one per process, so that each peak memory is its own)."""
    threads = set_cpu_threads(workers=0)  # as the training loop does on CPU: the free cores
    set_cpu_allocator()
    params = load_params("params.yaml")
    g = torch.Generator().manual_seed(0)
    m = params.models
    if kind == "supervised":
        return {**_supervised(params, m, g), "threads": threads, "peak_rss_mib": peak_rss_mib()}
    k = params.datasets["k"]  # cs2k: the bootstrapped run at the largest default resolution
    b = params.bootstrap.batch_size
    batch = _frames(b, 3, k.height, k.width, g)
    depth = lambda: to_device(build_model("dispnet", width=m.dispnet.width), DEVICE)  # noqa: E731
    pose = to_device(build_model("posenet", width=m.posenet.width, output_scale=m.posenet.output_scale), DEVICE)
    if kind == "bootstrap":
        seg_cfg = {"num_classes": len(CLASSES["cs"]), "width": m.adapnet.width, "dropout": m.adapnet.dropout}
        seg = to_device(build_model("adapnet", **seg_cfg), DEVICE)
        seg.set_dropout(False)
        freeze_batchnorm_statistics(seg)
        nets = {"depth": depth(), "seg": seg, "pose": pose}
        loss = BootstrapLoss(params.resolved_weights("cs2k"), freeze(depth()),
                             freeze(to_device(build_model("adapnet", **seg_cfg), DEVICE)))
    elif kind == "selfsup":
        nets = {"depth": depth(), "pose": pose}
        loss = BootstrapLoss(params.resolved_weights("cs2k", only=SELFSUP_TERMS), at_input_resolution=False)
    else:
        raise ValueError(f"kind: expected supervised, bootstrap or selfsup, got {kind!r}")
    return {**_measure(nets, loss, batch, b, "snippets"), "resolution": f"{k.width}x{k.height}",
            "threads": threads, "peak_rss_mib": peak_rss_mib()}


def _supervised(params, m, g) -> dict:
    cs = params.datasets["cs"]
    b = params.supervise.batch_size
    batch = _frames(b, 1, cs.height, cs.width, g)
    batch["depth"] = torch.rand(b, 1, 1, cs.height, cs.width, generator=g) * 50 + 1
    batch["labels"] = torch.randint(0, len(CLASSES["cs"]), (b, 1, cs.height, cs.width), generator=g)
    nets = {"depth": to_device(build_model("dispnet", width=m.dispnet.width), DEVICE),
            "seg": to_device(build_model("adapnet", num_classes=len(CLASSES["cs"]), width=m.adapnet.width,
                                         dropout=m.adapnet.dropout), DEVICE)}
    return {**_measure(nets, supervised_loss, batch, b, "frames"), "resolution": f"{cs.width}x{cs.height}"}
