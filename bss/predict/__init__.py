"""Apply a trained model folder to a user's own images, folders of frames and videos (docs/predict.md).

  python -m bss.predict MODEL_DIR INPUT... --out DIR [--batch N] [--device auto|cpu|cuda]
      [--height H --width W] [--depth-format png|npy]

MODEL_DIR: a supervise_, bootstrap_ or selfsup_ output folder, or an imported checkpoint's (bss.predict.model);
its depth.pt and seg.pt, whichever it holds, run on each frame resized to the size they trained at. Writes, per
frame, DIR/<input>/<frame>_seg.png, _depth.png and _depth16.png (or _depth.npy) at the frame's own size, and for
a video DIR/<video>.mp4 (bss.predict.outputs). Inputs are all checked before any network runs; the files are
written into a staging folder beside DIR and moved into DIR when every input is done, so a failed run leaves
DIR as it was.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator, Sequence

import torch
from tqdm import tqdm

from bss.config import ConfigError
from bss.predict.inputs import Source, frames, open_source
from bss.predict.model import ModelFolder, check_size, load_folder
from bss.predict.outputs import DEPTH_FORMATS, SideBySide, Staging, write_frame
from bss.train.runtime import resolve_device

DEFAULT_BATCH = 8


@dataclass(frozen=True)
class Summary:
    """What one run did: `frames` frames of `inputs` inputs in `seconds` (after the model loaded)."""

    frames: int
    inputs: int
    seconds: float
    out: Path
    device: torch.device
    size: tuple[int, int]
    size_from: str

    def line(self) -> str:
        rate = self.frames / self.seconds if self.seconds > 0 else float("inf")
        h, w = self.size
        return (f"predict: {self.frames} frames of {self.inputs} inputs in {self.seconds:.1f} s ({rate:.1f} frames/s "
                f"on {self.device}, networks at {w}x{h} from {self.size_from}); written to {self.out}/")


def device_named(name: str) -> torch.device:
    """--device: auto (CUDA when present), cpu or cuda; ConfigError for cuda without a CUDA device."""
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("--device cuda: torch sees no CUDA device (use auto or cpu)")
    return resolve_device(name)


def open_sources(paths: Iterable[str | Path]) -> list[Source]:
    """Each INPUT opened (bss.predict.inputs.open_source); ConfigError where two would write one output folder."""
    sources, seen = [], {}
    for path in paths:
        source = open_source(path)
        if source.name in seen:
            raise ConfigError(f"inputs {seen[source.name]} and {source.path} would both write <out>/{source.name}/; "
                              f"rename one")
        seen[source.name] = source.path
        sources.append(source)
    return sources


def _batches(items: Iterator, size: int) -> Iterator[list]:
    batch = []
    for item in items:
        batch.append(item)
        if len(batch) == size:
            yield batch
            batch = []
    if batch:
        yield batch


def _predict_source(model: ModelFolder, source: Source, root: Path, batch: int, depth_format: str,
                    bar: tqdm) -> int:
    """Write one input's files under `root` (the staging folder); returns its frame count."""
    folder = root / source.name
    folder.mkdir()
    count = 0
    with SideBySide(root / f"{source.name}.mp4", source.fps) as video:  # opens a file at its first frame only
        for chunk in _batches(frames(source), batch):
            for (stem, rgb), (labels, depth) in zip(chunk, model.run([rgb for _, rgb in chunk])):
                panels = write_frame(folder, stem, labels, depth, model.palette, depth_format)
                if source.kind == "video":
                    video.add([rgb] + panels)
            count += len(chunk)
            bar.update(len(chunk))
    return count


def predict(model_dir: str | Path, inputs: Sequence[str | Path], out: str | Path, *, batch: int = DEFAULT_BATCH,
            device: str = "auto", size: tuple[int, int] | None = None, depth_format: str = "png",
            progress: bool = True) -> Summary:
    """Run the networks of `model_dir` on every frame of `inputs` and write their files into `out` (module
    docstring); `size` (height, width) overrides the size they trained at."""
    if batch < 1:
        raise ConfigError(f"--batch {batch}: expected a positive number of frames")
    if depth_format not in DEPTH_FORMATS:
        raise ConfigError(f"--depth-format {depth_format!r}: expected one of {list(DEPTH_FORMATS)}")
    if size is not None:
        size = check_size(*size)
    if not inputs:
        raise ConfigError("no INPUT given (expected images, folders of frames or videos)")
    model = load_folder(model_dir, device_named(device), size)
    sources = open_sources(inputs)
    out = Path(out)
    start, total = time.perf_counter(), 0
    with Staging(out) as staging, tqdm(total=sum(s.count for s in sources), unit="frame", desc="predict",
                                       disable=not progress) as bar:
        for source in sources:
            total += _predict_source(model, source, staging.root, batch, depth_format, bar)
        staging.commit()
    return Summary(total, len(sources), time.perf_counter() - start, out, model.device, model.size, model.size_from)


