"""Reading a prepared folder: random access to a split's items (PreparedSplit), the torch Dataset the training
and evaluation read (SnippetDataset), per-frame maps beside it (FrameMaps), and frame batches for BatchNorm
statistics."""
from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Callable, Iterator

import h5py
import numpy as np
import torch
from torch.utils.data import Dataset

from bss.data.snippets.augment import mirror, scale_crop
from bss.data.snippets.layout import (CHECKSUMS, MANIFEST, DamagedItem, PreparedDataError, Sample, checksummed,
                                      crc32, damaged, read_item, read_manifest)


class PreparedSplit:
    """Random access to one split: `len`, `[i] -> Sample` reading only item i's chunks, each field checked
    against its checksum; a damaged item raises PreparedDataError naming the shard, the split, the index and the
    field."""

    def __init__(self, directory, split: str):
        self.dir = Path(directory)
        self.manifest = read_manifest(directory)
        if split not in self.manifest["splits"]:
            raise KeyError(f"{self.dir / MANIFEST}: no split {split!r}; it has {sorted(self.manifest['splits'])}")
        info = self.manifest["splits"][split]
        self.split, self.kind, self.frames, self.fields = split, info["kind"], info["frames"], info["fields"]
        self.shards = info["shards"]
        sizes, full = [], bool(self.fields["depth"])
        for name in self.shards:
            with self._reading(name, sum(sizes)):
                with h5py.File(self.dir / name, "r") as f:
                    if self.fields["depth"]:
                        full = full and bool((self._checked(f, "depth_size") == self.manifest["resolution"]).all())
                    sizes.append(f["images"].shape[0])
        self.depth_at_image_size = full  # every item's depth matches its images (so it can be batched)
        self.offsets = np.cumsum([0] + sizes)
        self._files = {}
        self._pid = None

    def __len__(self) -> int:
        return int(self.offsets[-1])

    @contextlib.contextmanager
    def _reading(self, shard: str, first: int = 0):
        """h5py's errors for a truncated or damaged shard (OSError, KeyError, ...) become PreparedDataError; a
        DamagedItem (item j of the shard) is named as item first + j of the split."""
        dataset = self.manifest.get("dataset", "<dataset>")
        try:
            yield
        except DamagedItem as exc:
            raise damaged(self.dir / shard, dataset, f"split {self.split!r} item {first + exc.item} (item "
                                                     f"{exc.item} of this shard), field {exc.field!r}: "
                                                     f"{exc.cause}") from exc
        except (OSError, KeyError, ValueError, RuntimeError) as exc:
            raise damaged(self.dir / shard, dataset, f"{type(exc).__name__}: {exc}") from exc

    def _checked(self, f, name: str) -> np.ndarray:
        """Dataset `name` ((N, ...), a fixed-size field) of the open shard f, every item checked against its
        checksum: what the split reads of every item at once (intrinsics, depth sizes) without the images."""
        values = f[name][:]
        sums = f[CHECKSUMS][:, checksummed(self.fields).index(name)]
        for j, (value, crc) in enumerate(zip(values, sums)):
            if crc32([value]) != crc:
                raise DamagedItem(j, name, f"CRC-32 {crc32([value]):08x} of the stored bytes, {crc:08x} when written")
        return values

    def _file(self, k) -> tuple[h5py.File, list]:
        """Shard k open, and its checksums ((N, F) as lists of ints: read once, not once per item)."""
        if self._pid != os.getpid():  # HDF5 handles must not cross a fork (DataLoader workers)
            self._files, self._pid = {}, os.getpid()
        if k not in self._files:
            f = h5py.File(self.dir / self.shards[k], "r")
            self._files[k] = f, f[CHECKSUMS][:].tolist()
        return self._files[k]

    def focal_lengths(self) -> np.ndarray:
        """fx (pixels, at the prepared resolution) of every item, (N,) float32, read without the images."""
        parts = []
        for k, name in enumerate(self.shards):
            with self._reading(name, int(self.offsets[k])):
                parts.append(self._checked(self._file(k)[0], "intrinsics")[:, 0, 0])
        return np.concatenate(parts)

    def median_focal(self) -> float:
        """The median fx (pixels) of the split: the camera a depth net trained on it is metric for."""
        return float(np.median(self.focal_lengths()))

    def __getitem__(self, i: int) -> Sample:
        if not 0 <= i < len(self):
            raise IndexError(f"{self.split}: index {i} out of range [0, {len(self)})")
        k = int(np.searchsorted(self.offsets, i, side="right") - 1)
        j = i - int(self.offsets[k])
        with self._reading(self.shards[k], int(self.offsets[k])):
            f, sums = self._file(k)
            return read_item(f, j, self.fields, sums[j])

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_files"], state["_pid"] = {}, None
        return state


class FrameMaps:
    """A float16 (N, T, H, W) array of one map per frame of a split (e.g. a frozen teacher's inverse depth),
    in a file opened read-only on first use in each process, so DataLoader workers share it whatever their start
    method; `write` fills it once. float16 keeps 3 significant digits, ample for inverse depth."""

    def __init__(self, path: str | Path, shape: tuple[int, int, int, int]):
        self.path, self.shape, self._map = Path(path), tuple(shape), None

    def write(self, fill: Callable[[np.ndarray], None]) -> "FrameMaps":
        """fill(out) writes every map into the (N, T, H, W) float16 array `out`; then the file is complete."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        out = np.lib.format.open_memmap(self.path, mode="w+", dtype=np.float16, shape=self.shape)
        fill(out)
        out.flush()
        del out
        self._map = None
        return self

    def __getitem__(self, index: int) -> np.ndarray:
        """(T, H, W) float32 of item `index`."""
        if self._map is None:
            self._map = np.load(self.path, mmap_mode="r")
            if self._map.shape != self.shape:
                raise PreparedDataError(f"{self.path}: holds maps {self._map.shape}, expected {self.shape}")
        return np.asarray(self._map[index], np.float32)

    def __getstate__(self):
        return {**self.__dict__, "_map": None}


class SnippetDataset(Dataset):
    """Torch view of a prepared split, with random scale-and-crop augmentation (same for all T frames) and,
    with probability `flip`, the snippet's mirror image (:func:`mirror`).

    Item dict: images (T, 3, H, W) float in [0, 1]; K (3, 3); labels (T, H, W) long; depth (T, 1, H, W) (only
    when every item of the split stores it at image size); poses (T, 4, 4) — each when the split has it;
    teacher_disp (T, 1, H, W) when `teacher_disp` (a :class:`FrameMaps` of the unaugmented frames) is given: it
    is zoomed (bilinearly), cropped and mirrored with the frames (inverse depth does not change under a zoom).
    Randomness comes only from (seed, epoch, index), so any worker order gives the same batch contents.
    """

    def __init__(self, directory, split: str, augment: bool = False, scale_max: float = 1.15, seed: int = 0,
                 flip: float = 0.0, teacher_disp: FrameMaps | None = None):
        if scale_max < 1.0:
            raise ValueError(f"scale_max must be >= 1, got {scale_max}")
        if not 0.0 <= flip <= 1.0:
            raise ValueError(f"flip is a probability, got {flip}")
        self.data = PreparedSplit(directory, split)
        self.augment, self.scale_max, self.seed, self.epoch, self.flip = augment, scale_max, seed, 0, flip
        self.height, self.width = self.data.manifest["resolution"]
        if teacher_disp is not None and (self.data.depth_at_image_size or
                                         teacher_disp.shape[0] != len(self.data) or
                                         teacher_disp.shape[2:] != (self.height, self.width)):
            raise ValueError(f"teacher_disp: expected maps ({len(self.data)}, T, {self.height}, {self.width}) for "
                             f"split {split!r} of {directory} without depth of its own, got {teacher_disp.shape}")
        self.teacher_disp = teacher_disp

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.data)

    def __getitem__(self, index: int) -> dict:
        s = self.data[index]
        if self.teacher_disp is not None:  # rides as the sample's depth through the augmentation
            s = Sample(s.images, s.intrinsics, s.poses, self.teacher_disp[index], s.labels)
        if self.augment:
            rng = np.random.default_rng([self.seed, self.epoch, index])
            scale = rng.uniform(1.0, self.scale_max)
            h2, w2 = int(round(self.height * scale)), int(round(self.width * scale))
            s = scale_crop(s, scale, int(rng.integers(0, w2 - self.width + 1)),
                           int(rng.integers(0, h2 - self.height + 1)), smooth_depth=self.teacher_disp is not None)
            if self.flip > 0 and rng.uniform() < self.flip:  # no draw at flip 0: the crops stay as without it
                s = mirror(s)
        out = {"images": torch.from_numpy(np.ascontiguousarray(s.images)).permute(0, 3, 1, 2).float() / 255.0,
               "K": torch.from_numpy(np.asarray(s.intrinsics, np.float32))}
        if s.labels is not None:
            out["labels"] = torch.from_numpy(s.labels.astype(np.int64))
        if self.data.depth_at_image_size or self.teacher_disp is not None:
            name = "teacher_disp" if self.teacher_disp is not None else "depth"
            out[name] = torch.from_numpy(np.ascontiguousarray(s.depth, np.float32))[:, None]
        if s.poses is not None:
            out["poses"] = torch.from_numpy(np.asarray(s.poses, np.float32))
        return out


# Snippets whose frames a re-estimate of BatchNorm statistics averages over (bootstrap.batchnorm `reestimate` and
# the evaluation's supervised-with-the-video's-statistics baseline): evenly spaced over the split.
STATISTICS_SNIPPETS = 200


def snippet_frame_batches(data_dir, snippets: int = STATISTICS_SNIPPETS, batch_frames: int = 24
                          ) -> Iterator[torch.Tensor]:
    """Batches (<= batch_frames, 3, H, W) in [0, 1] of every frame of `snippets` evenly spaced, unaugmented
    snippets of `data_dir`'s "snippets" split (all of them where it holds fewer)."""
    data = SnippetDataset(data_dir, "snippets")
    picks = np.unique(np.linspace(0, len(data) - 1, min(snippets, len(data))).round().astype(int))
    frames = [data[int(i)]["images"] for i in picks]  # each (T, 3, H, W)
    per_batch = max(1, batch_frames // frames[0].shape[0])
    for start in range(0, len(frames), per_batch):
        yield torch.cat(frames[start:start + per_batch])
