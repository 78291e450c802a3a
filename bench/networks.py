"""Each network alone at the bootstrapped step's batch (cs2k: 4 snippets = 12 frames of 64x192, default
widths): the student's forward + backward and the frozen teacher's forward. Their FLOP utilisation is the
ceiling of the whole step's: what the convolutions of these narrow networks reach on this machine."""
from __future__ import annotations

import torch
from torch.utils.flop_counter import FlopCounterMode

from bench.common import peak_rss_mib, seconds_per_call
from bss.config import load_params
from bss.data.classes import CLASSES
from bss.nets import DepthOutput, build_model, to_device
from bss.train.bootstrap import freeze, freeze_batchnorm_statistics
from bss.train.loop import set_cpu_allocator


def outputs_sum(out) -> torch.Tensor:
    """A scalar of every output of a network (DispNet's disparities and masks, AdapNet++'s logits, the pose
    vectors), whose backward runs the network's whole backward pass."""
    tensors = out.disps + out.masks if isinstance(out, DepthOutput) else out if isinstance(out, list) else [out]
    return sum(t.float().mean() for t in tensors)


def _measure(fn) -> dict:
    fn()
    with FlopCounterMode(display=False) as counter:
        fn()
    seconds = seconds_per_call(fn, warmup=2, repeats=15)
    return {"seconds": seconds, "gflop": counter.get_total_flops() / 1e9}


def run() -> dict:
    set_cpu_allocator()
    params = load_params("params.yaml")
    m, k = params.models, params.datasets["k"]
    b = params.bootstrap.batch_size
    g = torch.Generator().manual_seed(0)
    frames = torch.rand(b, 3, 3, k.height, k.width, generator=g)
    nets = {"dispnet": build_model("dispnet", width=m.dispnet.width),
            "adapnet": build_model("adapnet", num_classes=len(CLASSES["cs"]), width=m.adapnet.width),
            "posenet": build_model("posenet", width=m.posenet.width, output_scale=m.posenet.output_scale)}
    results = {}
    for name, net in nets.items():
        to_device(net, "cpu")
        if name == "adapnet":
            net.set_dropout(False)
            freeze_batchnorm_statistics(net)  # as the bootstrapped student
        x = frames if name == "posenet" else frames.flatten(0, 1)
        results[f"{name}_train"] = _measure(lambda: outputs_sum(net(x)).backward())
        teacher = freeze(net)
        if name != "posenet":  # the pose net has no teacher

            def forward():
                with torch.no_grad():
                    teacher(x)

            results[f"{name}_teacher"] = _measure(forward)
    return {"networks": results, "batch": f"{b * 3} frames of {k.width}x{k.height}", "peak_rss_mib": peak_rss_mib()}
