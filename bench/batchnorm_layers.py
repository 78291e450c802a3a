"""Which AdapNet++ BatchNorm layers' running statistics, re-estimated on an experiment's video snippets, raise or
lower the supervised net's test mean IoU (no weight changes): the probe behind `bootstrap.batchnorm`
(docs/training.md, "Segmentation in stage 2"). It reads the committed run's data/prepared/ and models/supervise_*;
`python -m bench.batchnorm_layers` from the project root (about 2 min on 2 cores) prints, per experiment:
- the supervised mean IoU, its change with every layer re-estimated, and with one group of layers re-estimated;
- per group, how far the re-estimated statistics moved: the mean shift of the means in supervised sd, and the mean
  |log| of the variance ratio.
"""
from __future__ import annotations

import copy

import numpy as np
import torch
from torch import nn

from bss.data.snippets import PreparedSplit, snippet_frame_batches
from bss.evaluate.segmentation import SegmentationMeter, eval_spec
from bss.nets import load_model

EXPERIMENTS = {"cs2k": ("cs", "k"), "sun2sn": ("sun", "sn"), "sn2sn": ("sn", "sn"), "cs2cs": ("cs", "cs")}
GROUPS = {"stem+layer1": ("bn1", "layer1"), "layer2": ("layer2",), "layer3": ("layer3",), "layer4": ("layer4",)}


def video_frames(dataset: str) -> torch.Tensor:
    """(n * 3, 3, H, W) frames of the STATISTICS_SNIPPETS evenly spaced snippets of data/prepared/<dataset> that
    `bootstrap.batchnorm: reestimate` averages over, unaugmented."""
    return torch.cat(list(snippet_frame_batches(f"data/prepared/{dataset}")))


def test_miou(net: nn.Module, supervised: str, test: str) -> float:
    """Mean IoU (%) of `net` on data/prepared/<test>'s test split, as the evaluation stage scores it."""
    meter = SegmentationMeter(eval_spec(supervised, test))
    split = PreparedSplit(f"data/prepared/{test}", "test")
    with torch.no_grad():
        for i in range(len(split)):
            sample = split[i]
            images = torch.from_numpy(sample.images).permute(0, 3, 1, 2).float() / 255.0
            meter.update(net(images)[0].argmax(dim=1), torch.from_numpy(sample.labels).long())
    return meter.result().miou


def reestimated(net: nn.Module, frames: torch.Tensor, layers: set[str]) -> nn.Module:
    """A copy of `net` whose BatchNorm `layers` (module names) hold the cumulative statistics of `frames`; the
    other layers keep the supervised ones."""
    net = copy.deepcopy(net).eval()
    for name, module in net.named_modules():
        if name in layers:
            module.train()
            module.reset_running_stats()
            module.momentum = None  # cumulative average
    with torch.no_grad():
        for chunk in frames.split(16):
            net(chunk)
    return net.eval()


def groups(net: nn.Module) -> dict[str, list[str]]:
    """The BatchNorm layers by depth: GROUPS, and eASPP plus the decoder for the rest."""
    names = [n for n, m in net.named_modules() if isinstance(m, nn.BatchNorm2d)]
    out = {group: [n for n in names if n.startswith(prefixes)] for group, prefixes in GROUPS.items()}
    out["eASPP+decoder"] = [n for n in names if not any(n in layers for layers in out.values())]
    return out


def shift(old: nn.Module, new: nn.Module, layers: list[str]) -> tuple[float, float]:
    """(mean |mu_new - mu_old| / sd_old, mean |log var_new / var_old|) over the channels of `layers`."""
    old_m, new_m = dict(old.named_modules()), dict(new.named_modules())
    means, variances = [], []
    for n in layers:
        a, b = old_m[n], new_m[n]
        means.append(((b.running_mean - a.running_mean).abs() / (a.running_var + a.eps).sqrt()).mean().item())
        variances.append((b.running_var / a.running_var.clamp_min(1e-8)).log().abs().mean().item())
    return float(np.mean(means)), float(np.mean(variances))


def main() -> None:
    for exp, (supervised, video) in EXPERIMENTS.items():
        net, _ = load_model(f"models/supervise_{supervised}/seg.pt", "adapnet")
        net.eval()
        frames = video_frames(video)
        layers = groups(net)
        base = test_miou(net, supervised, video)
        everything = reestimated(net, frames, {n for names in layers.values() for n in names})
        changes = [f"all re-estimated {test_miou(everything, supervised, video) - base:+.2f}"]
        changes += [f"{group} only {test_miou(reestimated(net, frames, set(names)), supervised, video) - base:+.2f}"
                    for group, names in layers.items()]
        moved = ", ".join(f"{group} {m:.2f} / {v:.2f}" for group, names in layers.items()
                          for m, v in [shift(net, everything, names)])
        print(f"{exp}: supervised {base:.2f}; " + "; ".join(changes))
        print(f"    moved (mean shift in sd / |log var ratio|): {moved}")


if __name__ == "__main__":
    main()
