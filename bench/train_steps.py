"""Training-step throughput at the default profile (params.yaml): the supervised, bootstrapped and
self-supervised-only steps, each with its FLOPs counted by torch's FlopCounterMode (forward + backward).

The networks are set up as the training stages set them up (bss.nets.to_device's memory format, the loop's
allocator settings, the student's BatchNorm statistics frozen, frozen teachers, the loop's fused Adam), on random frames of the default size.
Model FLOP utilisation is computed by bench/__main__.py against the matmul rate measured in the same run. The
bootstrapped step is timed in turns with its own networks alone (`networks_fn`), so that their ratio, the step's
overhead beyond its networks, is measured side by side.
`build` (with `shape`, `widths`, `compiled`) and `step_fn` are shared with bench/gpu_check.py, which times the
same steps on a GPU.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from bench.common import interleaved_seconds, peak_rss_mib, seconds_per_call
from bench.networks import outputs_sum
from bss.config import Params, load_params
from bss.data.classes import CLASSES
from bss.nets import build_model, to_device
from bss.train.bootstrap import SELFSUP_TERMS, BootstrapLoss, freeze, freeze_batchnorm_statistics
from bss.train.loop import LossFn, Runtime, autocast, make_optimizer, set_cpu_allocator, set_cpu_threads
from bss.train.supervised import supervised_loss

DEVICE = torch.device("cpu")
KINDS = ("supervised", "bootstrap", "selfsup")
EXPERIMENT = "cs2k"  # the bench's steps: cs2k's, whose bootstrapped run is at the largest default resolution


@dataclass
class Step:
    """One training kind's step, set up as its stage sets it up: nets {name: module} (trained), the loss (with its
    frozen teachers), a random batch of `items` frames or snippets at `resolution` (W x H)."""

    nets: dict[str, nn.Module]
    loss: LossFn
    batch: dict
    items: int
    unit: str
    resolution: str


def _frames(b: int, t: int, h: int, w: int, g: torch.Generator) -> dict:
    f = 0.6 * w
    K = torch.tensor([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1.0]]).expand(b, 3, 3).clone()
    return {"images": torch.rand(b, t, 3, h, w, generator=g), "K": K}


def shape(kind: str, params: Params, exp: str) -> tuple[int, int, int]:
    """(H, W, batch size) of the `kind` step (supervised | bootstrap | selfsup) of experiment `exp`: the supervised
    one at the size of the experiment's labeled dataset, the others at its snippets' size."""
    if kind not in KINDS:
        raise ValueError(f"kind: expected one of {list(KINDS)}, got {kind!r}")
    cfg = params.experiment(exp)
    dataset = params.datasets[cfg.supervised if kind == "supervised" else cfg.video]
    schedule = {"supervised": lambda: params.supervise, "bootstrap": lambda: params.resolved_bootstrap(exp),
                "selfsup": lambda: params.resolved_selfsup(exp)}[kind]()
    return dataset.height, dataset.width, schedule.batch_size


def widths(params: Params, width: float | None = None) -> dict[str, float]:
    """{network: width}: the profile's, or `width` for every network."""
    return {name: width or getattr(params.models, name).width for name in ("dispnet", "posenet", "adapnet")}


def build(kind: str, params: Params, exp: str, device: torch.device, size: tuple[int, int] | None = None,
          width: float | None = None) -> Step:
    """The `kind` step of experiment `exp` under `params` at its `shape` and the profile's network widths; `size`
    (H, W) and `width` (every network's) override those. Seeded: the same every call."""
    h, w, b = shape(kind, params, exp)
    h, w = size or (h, w)
    g = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    m, width_of = params.models, widths(params, width)
    classes = len(CLASSES[params.experiment(exp).supervised])

    def net(arch: str, **options) -> nn.Module:
        return to_device(build_model(arch, width=width_of[arch], **options), device)

    def seg() -> nn.Module:
        return net("adapnet", num_classes=classes, dropout=m.adapnet.dropout)

    def to(batch: dict) -> dict:
        return {k: v.to(device) for k, v in batch.items()}

    if kind == "supervised":
        batch = _frames(b, 1, h, w, g)
        batch["depth"] = torch.rand(b, 1, 1, h, w, generator=g) * 50 + 1
        batch["labels"] = torch.randint(0, classes, (b, 1, h, w), generator=g)
        return Step({"depth": net("dispnet"), "seg": seg()}, supervised_loss, to(batch), b, "frames", f"{w}x{h}")
    pose = net("posenet", output_scale=m.posenet.output_scale)
    if kind == "selfsup":
        loss = BootstrapLoss(params.resolved_weights(exp, only=SELFSUP_TERMS), at_input_resolution=False)
        return Step({"depth": net("dispnet"), "pose": pose}, loss, to(_frames(b, 3, h, w, g)), b, "snippets",
                    f"{w}x{h}")
    student = seg()
    student.set_dropout(False)
    freeze_batchnorm_statistics(student)
    loss = BootstrapLoss(params.resolved_weights(exp), freeze(net("dispnet")), freeze(seg()))
    return Step({"depth": net("dispnet"), "seg": student, "pose": pose}, loss, to(_frames(b, 3, h, w, g)), b,
                "snippets", f"{w}x{h}")


def compiled(step: Step) -> Step:
    """`step` with every network, the frozen teachers included, under torch.compile."""
    loss = step.loss
    if isinstance(loss, BootstrapLoss) and loss.teacher_depth is not None:
        loss = replace(loss, teacher_depth=torch.compile(loss.teacher_depth),
                       teacher_seg=torch.compile(loss.teacher_seg))
    return replace(step, nets={k: torch.compile(m) for k, m in step.nets.items()}, loss=loss)


def step_fn(step: Step, runtime: Runtime) -> Callable[[], torch.Tensor]:
    """One optimiser step as the training loop takes it (bss.train.loop.train: zero_grad, forward and loss under
    the runtime's `autocast`, backward, fused Adam), as a function of nothing; returns the loss."""
    optimizer = make_optimizer(step.nets, lr=1e-4)

    def one() -> torch.Tensor:
        optimizer.zero_grad(set_to_none=True)
        with autocast(runtime):
            total, _ = step.loss(step.nets, step.batch)
        total.backward()
        optimizer.step()
        return total.detach()

    return one


def networks_fn(step: Step) -> Callable[[], None]:
    """What the bootstrapped `step` runs of its networks alone, as a function of nothing: each student's forward
    and the backward of all its outputs, each frozen teacher's forward, on the step's own batch and modules."""
    frames = step.batch["images"]
    flat = frames.flatten(0, 1)

    def one() -> None:
        for net in step.nets.values():
            net.zero_grad(set_to_none=True)
        total = sum(outputs_sum(step.nets[name](frames if name == "pose" else flat)) for name in step.nets)
        with torch.no_grad():
            step.loss.teacher_depth(flat)
            step.loss.teacher_seg(flat)
        total.backward()

    return one


def _measure(step: Step, kind: str) -> dict:
    one = step_fn(step, Runtime(DEVICE))
    one()
    with FlopCounterMode(display=False) as counter:
        one()
    if kind == "bootstrap":  # the step beside its networks, taking turns: a slow spell hits both alike
        times = interleaved_seconds({"step": one, "networks": networks_fn(step)}, warmup=2, repeats=15)
        seconds, extra = times["step"], {"networks_seconds": times["networks"],
                                         "step_over_networks": times["step"] / times["networks"]}
    else:
        seconds, extra = seconds_per_call(one, warmup=2, repeats=15), {}
    return {"seconds_per_step": seconds, "gflop_per_step": counter.get_total_flops() / 1e9,
            "items_per_second": step.items / seconds, "unit": step.unit, "batch": step.items,
            "resolution": step.resolution, **extra}


def run(kind: str) -> dict:
    """kind: supervised | bootstrap | selfsup (one per process, so that each peak memory is its own)."""
    threads = set_cpu_threads(workers=0)  # as the training loop does on CPU: the free cores
    set_cpu_allocator()
    step = build(kind, load_params("params.yaml"), EXPERIMENT, DEVICE)
    return {**_measure(step, kind), "threads": threads, "peak_rss_mib": peak_rss_mib()}
