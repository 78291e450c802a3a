"""`python -m bss.nets [--params params.yaml] [--time]`: parameter counts at width 1 and at the params widths.

--time also measures one forward + backward pass per network at the params widths (batch 4, 64x128, train mode,
the median of a few runs after a warm-up) on this machine's CPU threads.
"""
from __future__ import annotations

import argparse
import statistics
import time

import torch

from bss.config import load_params
from bss.nets import DepthOutput, build_model

SEG_CLASSES = {"cs, k": 11, "sn": 20, "sun": 37}
PUBLISHED = {"dispnet": "SfMLearner DispNetS 31.6M + mask heads", "posenet": "SfMLearner pose net 1.6M",
             "adapnet": "AdapNet++ paper 30.2M"}


def count(model: torch.nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def _configs(params) -> list[tuple[str, str, dict]]:
    m = params.models
    rows = [("dispnet", "", {"width": m.dispnet.width}), ("posenet", "", {"width": m.posenet.width})]
    rows += [("adapnet", f"C={c} ({ds})", {"num_classes": c, "width": m.adapnet.width,
                                             "dropout": m.adapnet.dropout}) for ds, c in SEG_CLASSES.items()]
    return rows


def _step_seconds(arch: str, cfg: dict, batch: int = 4, height: int = 64, width: int = 128, runs: int = 5) -> float:
    model = build_model(arch, **cfg).train()
    shape = (batch, 3, 3, height, width) if arch == "posenet" else (batch, 3, height, width)
    x = torch.rand(*shape, generator=torch.Generator().manual_seed(0))
    times = []
    for _ in range(runs + 1):
        start = time.perf_counter()
        out = model(x)
        if isinstance(out, DepthOutput):
            out = out.disps + out.masks
        sum(t.mean() for t in (out if isinstance(out, list) else [out])).backward()
        times.append(time.perf_counter() - start)
        model.zero_grad(set_to_none=True)
    return statistics.median(times[1:])


def main(argv: list[str] | None = None) -> None:
    """Print the parameter table (and timings with --time)."""
    ap = argparse.ArgumentParser(prog="python -m bss.nets", description=__doc__.splitlines()[0])
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("--time", action="store_true", help="also time forward+backward at the params widths")
    args = ap.parse_args(argv)
    params = load_params(args.params)
    print(f"{'network':<9} {'classes':<14} {'width 1.0':>12} {'params width':>13} {'params':>10}   published")
    for arch, note, cfg in _configs(params):
        full = count(build_model(arch, **{**cfg, "width": 1.0}))
        small = count(build_model(arch, **cfg))
        print(f"{arch:<9} {note:<14} {full:>12,} {cfg['width']:>13g} {small:>10,}   {PUBLISHED[arch]}")
    if args.time:
        print(f"forward+backward, batch 4, 64x128, train mode, {torch.get_num_threads()} threads:")
        for arch, note, cfg in _configs(params)[:3]:
            print(f"  {arch:<9} width {cfg['width']:g} {note:<14} {_step_seconds(arch, cfg) * 1000:8.1f} ms")


if __name__ == "__main__":
    main()
