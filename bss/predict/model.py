"""The networks of a model folder for `python -m bss.predict`: which of depth.pt and seg.pt it holds, the image
size they trained at, their classes' palette; and one batch of frames through them.

A supervise_, bootstrap_ or selfsup_ folder records its training data in config.json ("data", with the sha256 of
that folder's manifest.json), whose manifest gives the size the networks saw ("resolution"); an imported public
AdapNet++ (bss.nets.import_adapnet: seg.pt alone, no config.json) saw the public releases' 768x384.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from matplotlib.colors import hsv_to_rgb
from torch import nn

from bss import not_run
from bss.config import ConfigError
from bss.data.classes import CLASSES
from bss.data.realio import resize_nearest
from bss.data.snippets import MANIFEST, read_manifest
from bss.evaluate.depth import disp_to_depth
from bss.io import file_sha256, read_json
from bss.nets import CheckpointError, load_model, preferred_memory_format, to_device
from bss.report.figures import palette as dataset_palette

DEPTH_FILE, SEG_FILE, CONFIG_FILE = "depth.pt", "seg.pt", "config.json"
TEACHER_FILES = ("teacher_depth.pt", "teacher_seg.pt")  # a freeze_ folder's, named in the no-model error
PUBLIC_SIZE = (384, 768)  # (height, width) the public AdapNet++ releases take (REFERENCE.md §1)
SIZE_MULTIPLE = 32  # the networks downsample 32x (params.yaml's rule for height and width)


@dataclass
class ModelFolder:
    """The networks of one folder, in eval mode on `device`; `size` (height, width) is what they see."""

    folder: Path
    depth: nn.Module | None  # DispNet
    seg: nn.Module | None  # AdapNet++
    classes: tuple[str, ...] | None  # seg's class names, where its checkpoint records them
    palette: np.ndarray | None  # (C, 3) uint8 colour of each of seg's classes
    size: tuple[int, int]
    size_from: str  # where `size` came from, for the summary
    device: torch.device

    def run(self, frames: list[np.ndarray]) -> list[tuple[np.ndarray | None, np.ndarray | None]]:
        """(labels (h, w) uint8, depth (h, w) float32 metres) of each RGB frame (h, w, 3) uint8, at the frame's
        own size: the frames are area-resized to `size` (as the prepare stages resize), the labels come back by
        nearest neighbour and the depth (1 / DispNet's scale-0 inverse depth) bilinearly, as the evaluation
        resizes them (bss.evaluate.depth.disp_to_depth). None for a network the folder does not hold."""
        height, width = self.size
        resized = [f if f.shape[:2] == (height, width) else cv2.resize(f, (width, height), interpolation=cv2.INTER_AREA)
                   for f in frames]
        x = torch.from_numpy(np.stack(resized)).permute(0, 3, 1, 2).float().div(255.0)  # (B, 3, H, W) in [0, 1]
        x = x.to(self.device, memory_format=preferred_memory_format(self.device))
        with torch.inference_mode():  # labels (B, H, W) uint8, disp (B, 1, H, W)
            labels = self.seg(x)[0].argmax(dim=1).to(torch.uint8).cpu().numpy() if self.seg is not None else None
            disp = self.depth(x).disps[0] if self.depth is not None else None
        out = []
        for j, frame in enumerate(frames):
            h, w = frame.shape[:2]
            frame_labels = None
            if labels is not None:
                frame_labels = labels[j] if (h, w) == (height, width) else resize_nearest(labels[j], h, w)
            out.append((frame_labels, None if disp is None else disp_to_depth(disp[j:j + 1], (h, w))[0]))
        return out


def check_size(height: int, width: int) -> tuple[int, int]:
    """(height, width) when both are positive multiples of SIZE_MULTIPLE, else ConfigError naming the flags."""
    for flag, value in (("--height", height), ("--width", width)):
        if value <= 0 or value % SIZE_MULTIPLE:
            raise ConfigError(f"{flag} {value}: expected a positive multiple of {SIZE_MULTIPLE} (the networks "
                              f"downsample {SIZE_MULTIPLE}x)")
    return height, width


def trained_size(folder: Path, seg_extra: dict | None) -> tuple[tuple[int, int], str]:
    """((height, width), where it was read) of the images the folder's networks trained at; ConfigError, asking
    for --height and --width, where no record of it is found."""
    ask = "pass --height H --width W (the size the networks trained at)"
    config_path = folder / CONFIG_FILE
    if not config_path.is_file():
        if seg_extra is not None and seg_extra.get("variant") == "public":
            return PUBLIC_SIZE, "the public AdapNet++ releases' input size"
        raise ConfigError(f"{folder}: no {CONFIG_FILE} records the size its networks trained at (a supervise_, "
                          f"bootstrap_ or selfsup_ folder has one); {ask}")
    config = read_json(config_path, "training config")
    data = config.get("data") if isinstance(config, dict) else None
    if not data:
        raise ConfigError(f"{config_path}: records no training data (key 'data'); {ask}")
    # DVC runs the stages at the repository root, so a relative path there is relative to models/'s parent too.
    candidates = [Path(data)] if Path(data).is_absolute() else [Path.cwd() / data,
                                                                folder.resolve().parent.parent / data]
    found = [c for c in candidates if (c / MANIFEST).is_file()]
    if not found:
        raise ConfigError(f"{config_path}: its training data {data} is not here (looked for {MANIFEST} in "
                          f"{', '.join(str(c) for c in dict.fromkeys(candidates))}); {ask}")
    manifest = found[0] / MANIFEST
    if file_sha256(manifest) != config.get("data_manifest_sha256"):
        raise ConfigError(f"{manifest}: changed since {config_path} was written (its sha256 differs from "
                          f"data_manifest_sha256), so it no longer says the size the networks trained at; {ask}")
    height, width = read_manifest(found[0])["resolution"]
    return (int(height), int(width)), str(manifest)


def class_palette(classes: tuple[str, ...] | None, num_classes: int) -> np.ndarray:
    """(num_classes, 3) uint8: the dataset palette of the figures where the classes are one dataset's list
    (Cityscapes' official colours for the 11 classes of cs and k, ScanNet's for sn), else distinct hues
    spaced by the golden ratio, the same for every run."""
    for dataset, names in CLASSES.items():
        if classes == names:
            return dataset_palette(dataset)
    hues = (np.arange(num_classes) * 0.618033988749895) % 1.0
    hsv = np.stack([hues, np.full(num_classes, 0.65), np.full(num_classes, 0.95)], axis=1)
    return (hsv_to_rgb(hsv) * 255).round().astype(np.uint8)


def _no_model(folder: Path) -> CheckpointError:
    found = sorted(p.name for p in folder.iterdir())
    hint = (" (a freeze_ folder holds the teacher: use the supervise_ folder it was frozen from)"
            if any(name in found for name in TEACHER_FILES) else "")
    shown = ", ".join(found[:8]) + (f", ... ({len(found)} entries)" if len(found) > 8 else "")
    return CheckpointError(f"{folder}: holds no model: looked for {DEPTH_FILE} (DispNet) and {SEG_FILE} (AdapNet++), "
                           f"as the supervise_, bootstrap_ and selfsup_ stages and bss.nets.import_adapnet write "
                           f"them; found {shown or 'nothing'}{hint}")


def load_folder(folder: str | Path, device: torch.device, size: tuple[int, int] | None = None) -> ModelFolder:
    """The networks of `folder` on `device`, seeing `size` (height, width), or the size they trained at."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such model folder (expected a supervise_, bootstrap_ or selfsup_ "
                                f"output, or an imported checkpoint's folder)")
    reason = not_run.reason(folder)
    if reason is not None:
        raise ConfigError(f"{folder}: holds no model, its stage was not run ({reason})")
    nets, metas = {}, {}
    for name, file, arch in (("depth", DEPTH_FILE, "dispnet"), ("seg", SEG_FILE, "adapnet")):
        if (folder / file).is_file():
            model, metas[name] = load_model(folder / file, arch=arch, map_location="cpu")
            nets[name] = to_device(model, device).eval().requires_grad_(False)
    if not nets:
        raise _no_model(folder)
    seg_meta = metas.get("seg")
    size_from = "--height and --width"
    if size is None:
        size, size_from = trained_size(folder, None if seg_meta is None else seg_meta["extra"])
    classes = palette = None
    if seg_meta is not None:
        recorded = seg_meta["extra"].get("classes")
        classes = None if recorded is None else tuple(recorded)
        palette = class_palette(classes, int(seg_meta["cfg"]["num_classes"]))
    return ModelFolder(folder, nets.get("depth"), nets.get("seg"), classes, palette, tuple(size), size_from, device)
