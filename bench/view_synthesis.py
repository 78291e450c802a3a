"""The view-synthesis path alone (warp + photometric + SSIM + semantic consistency, every scale, all four
directed pairs, forward and backward) against the plain per-scale, per-pair reference in the same run: the fused
path with its C++ kernels (bss.fused_losses), the same path in torch ops (what runs off the CPU), the reference."""
import os

import torch

from bench.common import interleaved_seconds, peak_rss_mib
from bench.reference_view_synthesis import reference_view_synthesis
from bss.fused_losses import ENV_SWITCH, pixel_loss_path
from bss.losses import SnippetTerms, view_synthesis_terms
from bss.train.loop import set_cpu_allocator


def make_batch(b: int = 4, h: int = 64, w: int = 192, classes: int = 11, seed: int = 0) -> SnippetTerms:
    """A default-profile batch (k: 64x192, 11 classes) with plausible values and gradients enabled."""
    g = torch.Generator().manual_seed(seed)
    sizes = [(h >> s, w >> s) for s in range(4)]
    K = torch.tensor([[0.6 * w, 0, w / 2], [0, 0.6 * w, h / 2], [0, 0, 1.0]]).expand(b, 3, 3).clone()

    def leaf(*shape, low=0.0, high=1.0):
        return (low + (high - low) * torch.rand(*shape, generator=g)).requires_grad_()

    disp = [leaf(b, 3, 1, *hw, low=0.1, high=1.0) for hw in sizes]
    mask = [leaf(b, 3, 1, *hw, low=0.5, high=1.0) for hw in sizes]
    probs = [torch.softmax(leaf(b, 3, classes, *sizes[s]), dim=2) for s in (0, 2, 3)]
    poses = (0.01 * torch.randn(b, 2, 6, generator=g)).requires_grad_()
    return SnippetTerms(images=torch.rand(b, 3, 3, h, w, generator=g), K=K, disp=disp, mask=mask, poses=poses,
                        probs=probs)


def _step(fn, batch: SnippetTerms) -> None:
    # A fresh SnippetTerms per call, as in training: its image pyramid is not carried over from the last call.
    fresh = SnippetTerms(images=batch.images, K=batch.K, disp=batch.disp, mask=batch.mask, poses=batch.poses,
                         probs=batch.probs)
    terms = fn(fresh)
    sum(terms.values()).backward(retain_graph=True)


def _with_kernels(on: bool, batch: SnippetTerms):
    """One step of the fused path, with its C++ kernels or in torch ops (bss.fused_losses' switch)."""
    def step():
        os.environ[ENV_SWITCH] = "1" if on else "0"
        _step(view_synthesis_terms, batch)

    return step


def run() -> dict:
    set_cpu_allocator()  # as the training loop does on CPU
    batch = make_batch()
    kernels = pixel_loss_path("cpu")
    seconds = interleaved_seconds({"fast": _with_kernels(True, batch), "torch_path": _with_kernels(False, batch),
                                   "reference": lambda: _step(reference_view_synthesis, batch)})
    return {"fast_seconds": seconds["fast"], "torch_path_seconds": seconds["torch_path"],
            "reference_seconds": seconds["reference"], "fast_path": kernels,
            "batch": "4 snippets, 64x192, 11 classes", "threads": torch.get_num_threads(),
            "peak_rss_mib": peak_rss_mib()}
