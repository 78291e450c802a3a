"""The prepared-snippet format shared by the synthetic worlds and every real adapter, and its torch Dataset.

Layout of a prepared folder::

    manifest.json            source, dataset, classes, resolution, splits (count, kind, frames, shards, fields)
    <split>_<k:03d>.h5       one HDF5 shard per split per <= shard_size items, datasets (N = items in shard):
        images      (N, T, H, W, 3) uint8 RGB      chunk = one item, so one item is read without the shard
                    or (N, T) encoded bytes        one PNG or JPEG per frame (storage png, jpeg)
        intrinsics  (N, 3, 3) float32              for (H, W)
        poses       (N, T, 4, 4) float32           camera-to-world, when known
        depth       (N, T, Hd, Wd) float32 metres  0 = no measurement, padded; depth_size (N, 2) its true size;
                                                   float16 under storage jpeg
        labels      (N, T, H, W) uint8             class index, 255 void; or (N, T) PNG bytes (png, jpeg)

Storage (`datasets.<ds>.storage`, STORAGE; recorded in the manifest and in each shard's attributes):
- raw: every field a gzip-4 array. Lossless, and on the stand-ins' 64x128 frames the fastest to read (a PNG
  decode made the default graph ~4% slower).
- png: images and labels PNG (zlib level 1), depth float32 byte-shuffled before gzip. Lossless: a prepared item
  reads back bit for bit, and trains and evaluates to the same numbers as raw.
- jpeg: images JPEG quality 95, labels PNG, depth float16 byte-shuffled (relative error <= 2^-11 = 4.9e-4, so an
  Eigen metric moves by < 1e-4). Lossy within those bounds; at 768x384 a sixth of raw's bytes per snippet, and
  the loader reads it faster than raw (bench/storage.py, reports/scale.md).

Writing is resumable (finished shards in ``<out_dir>.partial/`` are reused when their items match and every
item reads back whole) and atomic (``out_dir`` appears only when complete; each shard is written under a name
unique to its writer and renamed when verified), and byte-deterministic: no HDF5 timestamps, fixed chunks,
gzip. A killed `prepare` takes its worker processes with it (Linux), and a full disk stops it at the first
failed write with DiskFullError naming the shard; the old ``out_dir`` stays as it was. A shard that cannot be
read later raises PreparedDataError naming it.
"""
from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import hashlib
import json
import math
import multiprocessing as mp
import os
import shutil
import signal
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Sequence

import cv2
import h5py
import numpy as np
import torch
from torch.utils.data import Dataset
from tqdm import tqdm

from bss.io import atomic_write, read_json, write_text_atomic

FORMAT_VERSION = 2  # 2: shards record their storage and resolution (1: raw arrays only)
KINDS = ("frames", "snippets", "sequence")
FIELDS = ("poses", "depth", "labels")
MANIFEST = "manifest.json"
# default shard sizes: >= 500 frames per file (few files keep DVC fast), one item per HDF5 chunk
FRAMES_PER_SHARD = 500
SNIPPETS_PER_SHARD = 170
_COMPRESSION = dict(compression="gzip", compression_opts=4, shuffle=False)
# How each storage holds images, labels and depth (module docstring; bss.config.STORAGES names them).
STORAGE = {"raw": {"images": "raw", "labels": "raw", "depth": "float32"},
           "png": {"images": "png", "labels": "png", "depth": "float32 shuffled"},
           "jpeg": {"images": "jpeg", "labels": "png", "depth": "float16 shuffled"}}
DEFAULT_STORAGE = "raw"
JPEG_QUALITY = 95
PNG_LEVEL = 1  # zlib level of the PNGs: level 3 saved 0.3% of the bytes at 768x384 (bench/storage.py)
_SHUFFLED = dict(compression="gzip", compression_opts=4, shuffle=True)  # shuffle groups the floats' bytes
_ENCODED = h5py.vlen_dtype(np.uint8)


@dataclass
class Sample:
    """One prepared item.

    images: (T, H, W, 3) uint8; intrinsics: (3, 3) float32 for (H, W); poses: (T, 4, 4) float32 camera-to-world
    or None; depth: (T, Hd, Wd) float32 metres, 0 = no measurement, or None; labels: (T, H, W) uint8 or None.
    """

    images: np.ndarray
    intrinsics: np.ndarray
    poses: np.ndarray | None = None
    depth: np.ndarray | None = None
    labels: np.ndarray | None = None


@dataclass(frozen=True)
class SplitSource:
    """What a source offers for one split: `load(items[i]) -> Sample` (both picklable, for worker processes)."""

    kind: str
    items: Sequence
    load: Callable


class PreparedDataError(ValueError):
    """A prepared folder whose files cannot be read (truncated or damaged); the message names the file and the
    stage that rewrites it."""


def _damaged(path: Path, dataset: str, exc: BaseException) -> PreparedDataError:
    return PreparedDataError(f"{path}: damaged prepared data ({type(exc).__name__}: {exc}); rerun "
                             f"prepare_{dataset} (dvc repro -f prepare_{dataset}) to write it again")


# prctl(2) option: the signal the kernel sends this process when its parent dies (Linux only).
_PR_SET_PDEATHSIG = 1


def _die_with_parent(parent: int) -> None:
    """Pool initializer: a worker dies with the prepare process that started it.

    Without it, a SIGKILLed prepare leaves its workers rendering on and renaming shards into the .partial folder
    that the rerun is using. The pid check closes the window in which the parent died before prctl ran.
    """
    libc_name = ctypes.util.find_library("c") if sys.platform.startswith("linux") else None
    if libc_name is not None:
        ctypes.CDLL(libc_name, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent:
        os._exit(1)


def _check_sample(s: Sample, height: int, width: int, where: str) -> int:
    if s.images.dtype != np.uint8 or s.images.ndim != 4 or s.images.shape[1:] != (height, width, 3):
        raise ValueError(f"{where}: images must be (T, {height}, {width}, 3) uint8, got "
                         f"{s.images.shape} {s.images.dtype}")
    T = s.images.shape[0]
    if np.shape(s.intrinsics) != (3, 3):
        raise ValueError(f"{where}: intrinsics must be (3, 3), got {np.shape(s.intrinsics)}")
    if s.poses is not None and np.shape(s.poses) != (T, 4, 4):
        raise ValueError(f"{where}: poses must be ({T}, 4, 4), got {np.shape(s.poses)}")
    if s.depth is not None and (s.depth.ndim != 3 or s.depth.shape[0] != T):
        raise ValueError(f"{where}: depth must be ({T}, Hd, Wd), got {s.depth.shape}")
    if s.labels is not None and s.labels.shape != (T, height, width):
        raise ValueError(f"{where}: labels must be ({T}, {height}, {width}), got {s.labels.shape}")
    return T


def _describe(fn) -> str:
    """A stable description of a load function (repr of a function includes its address)."""
    if hasattr(fn, "func"):
        return f"{_describe(fn.func)}{fn.args!r}{sorted(fn.keywords.items())!r}"
    return f"{getattr(fn, '__module__', '')}.{getattr(fn, '__qualname__', repr(fn))}"


def _shard_key(split, kind, items, load, height, width, storage) -> str:
    text = json.dumps([FORMAT_VERSION, split, kind, height, width, storage, _describe(load),
                       [repr(i) for i in items]])
    return hashlib.sha256(text.encode()).hexdigest()


def _create(f, name, data_shape, dtype, maxshape, compression=_COMPRESSION):
    return f.create_dataset(name, shape=data_shape, maxshape=maxshape, dtype=dtype, chunks=(1,) + data_shape[1:],
                            track_times=False, **compression)


def encode_image(a: np.ndarray, codec: str) -> np.ndarray:
    """(H, W, 3) RGB or (H, W) uint8 -> its PNG or JPEG bytes as a uint8 (n,) array."""
    if a.ndim == 3:
        a = cv2.cvtColor(a, cv2.COLOR_RGB2BGR)  # the files hold RGB; cv2 encodes from BGR
    ext, flags = (".png", [cv2.IMWRITE_PNG_COMPRESSION, PNG_LEVEL]) if codec == "png" else \
        (".jpg", [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    ok, buf = cv2.imencode(ext, np.ascontiguousarray(a), flags)
    if not ok:
        raise ValueError(f"cv2 could not encode a {a.shape} {a.dtype} array as {codec}")
    return buf.reshape(-1)


def decode_image(buf: np.ndarray, shape: tuple) -> np.ndarray:
    """Encoded bytes -> the uint8 array of `shape` ((H, W, 3) RGB or (H, W)); ValueError when they are not one."""
    flag = cv2.IMREAD_COLOR if len(shape) == 3 else cv2.IMREAD_UNCHANGED
    a = cv2.imdecode(np.asarray(buf, np.uint8), flag)
    if a is None or a.shape != tuple(shape) or a.dtype != np.uint8:
        got = "undecodable bytes" if a is None else f"{a.shape} {a.dtype}"
        raise ValueError(f"stored image: expected a {tuple(shape)} uint8 image, got {got}")
    return cv2.cvtColor(a, cv2.COLOR_BGR2RGB) if a.ndim == 3 else a


def _frames_dataset(f, name, n, T, shape, codec):
    """The images or labels dataset of a shard: a gzip array (raw), or one encoded image per frame."""
    if codec == "raw":
        return _create(f, name, (n, T) + shape, np.uint8, None)
    return f.create_dataset(name, shape=(n, T), dtype=_ENCODED, track_times=False)


def _put_frames(data, i: int, frames: np.ndarray, codec: str) -> None:
    if codec == "raw":
        data[i] = frames
    else:
        for t, frame in enumerate(frames):
            data[i, t] = encode_image(frame, codec)


def _read_frames(data, j: int, shape: tuple) -> np.ndarray:
    if h5py.check_vlen_dtype(data.dtype) is None:
        return data[j]
    return np.stack([decode_image(buf, shape) for buf in data[j]])


def _read_item(f, j: int, fields: dict) -> Sample:
    """Item j of the open shard `f`, every field decoded to the arrays it was written from."""
    images = f["images"]
    H, W = int(f.attrs["height"]), int(f.attrs["width"])
    depth = None
    if fields["depth"]:
        hd, wd = f["depth_size"][j]
        depth = f["depth"][j, :, :hd, :wd].astype(np.float32, copy=False)
    return Sample(images=_read_frames(images, j, (H, W, 3)), intrinsics=f["intrinsics"][j],
                  poses=f["poses"][j] if fields["poses"] else None, depth=depth,
                  labels=_read_frames(f["labels"], j, (H, W)) if fields["labels"] else None)


def _write_shard(job) -> tuple[str, int]:
    """Worker: render/load every item of one shard into a temporary file unique to this writer, read it back
    whole (verify_shard), then rename it to the shard's name (bss.io.atomic_write)."""
    path, split, kind, items, load, height, width, storage, key = job

    def write(tmp: Path) -> None:
        _fill_shard(tmp, split, items, load, height, width, storage, key)
        verify_shard(tmp, key, len(items))

    atomic_write(path, write)
    return path, len(items)


def _fill_shard(path: Path, split, items, load, height, width, storage, key) -> None:
    """Write the HDF5 datasets of one shard to `path`, each field as STORAGE[storage] says.

    No chunk cache (rdcc_nbytes=0): each item's chunks reach the file as it is written, so a failed write (full
    disk) raises at that item instead of at close, after rendering every other item into an incomplete file.
    """
    codecs = STORAGE[storage]
    depth_dtype = np.float16 if codecs["depth"].startswith("float16") else np.float32
    depth_compression = _SHUFFLED if codecs["depth"].endswith("shuffled") else _COMPRESSION
    with h5py.File(path, "w", libver="earliest", track_order=False, rdcc_nbytes=0) as f:
        fields = None
        n = len(items)
        for i, ref in enumerate(items):
            s = load(ref)
            where = f"split {split!r} item {i} ({ref!r})"
            T = _check_sample(s, height, width, where)
            has = tuple(getattr(s, k) is not None for k in FIELDS)
            if fields is None:
                fields, frames = has, T
                _frames_dataset(f, "images", n, T, (height, width, 3), codecs["images"])
                f.create_dataset("intrinsics", shape=(n, 3, 3), dtype=np.float32, track_times=False)
                if has[0]:
                    f.create_dataset("poses", shape=(n, T, 4, 4), dtype=np.float32, track_times=False)
                if has[1]:
                    dmax = s.depth.shape[1:]
                    _create(f, "depth", (n, T) + dmax, depth_dtype, (n, T, None, None), depth_compression)
                    f.create_dataset("depth_size", shape=(n, 2), dtype=np.int32, track_times=False)
                if has[2]:
                    _frames_dataset(f, "labels", n, T, (height, width), codecs["labels"])
            elif has != fields or T != frames:
                raise ValueError(f"{where}: every item of a split must have the same frames and fields "
                                 f"({dict(zip(FIELDS, fields))}, T={frames}); got {dict(zip(FIELDS, has))}, T={T}")
            _put_frames(f["images"], i, s.images, codecs["images"])
            f["intrinsics"][i] = np.asarray(s.intrinsics, np.float32)
            if has[0]:
                f["poses"][i] = np.asarray(s.poses, np.float32)
            if has[1]:
                hd, wd = s.depth.shape[1:]
                if hd > dmax[0] or wd > dmax[1]:
                    dmax = (max(dmax[0], hd), max(dmax[1], wd))
                    f["depth"].resize((n, frames) + dmax)
                f["depth"][i, :, :hd, :wd] = s.depth.astype(depth_dtype)
                f["depth_size"][i] = (hd, wd)
            if has[2]:
                _put_frames(f["labels"], i, s.labels, codecs["labels"])
        f.attrs["key"] = key
        f.attrs["storage"] = storage
        f.attrs["height"], f.attrs["width"] = height, width
        f.attrs["frames"] = frames
        f.attrs["fields"] = json.dumps(dict(zip(FIELDS, fields)))


def _shard_meta(path) -> tuple[str, int, dict]:
    with h5py.File(path, "r") as f:
        return str(f.attrs["key"]), int(f.attrs["frames"]), json.loads(f.attrs["fields"])


def verify_shard(path, key: str, count: int) -> None:
    """Raise unless the shard at `path` was written for `key` and every item of every dataset decodes."""
    with h5py.File(path, "r") as f:
        if str(f.attrs["key"]) != key:
            raise ValueError(f"{path}: written for other items (key {f.attrs['key']!r})")
        for name, data in f.items():
            if data.shape[0] != count:
                raise ValueError(f"{path}: dataset {name!r} has {data.shape[0]} items, expected {count}")
        fields = json.loads(f.attrs["fields"])
        for i in range(count):  # one item at a time: gzip and image decoding catch damaged bytes
            _read_item(f, i, fields)


def write_prepared(out_dir, *, dataset: str, source: str, classes: Sequence[str], height: int, width: int,
                   splits: dict[str, SplitSource], workers: int = 2, shard_size: int | None = None,
                   progress: bool = True, extra_manifest: dict | None = None, storage: str = DEFAULT_STORAGE) -> dict:
    """Write a prepared folder (see the module docstring); returns the manifest.

    shard_size: items per shard; default FRAMES_PER_SHARD (T = 1 splits) or SNIPPETS_PER_SHARD.
    storage: a key of STORAGE, how the shards hold images, labels and depth.
    """
    out_dir = Path(out_dir)
    if storage not in STORAGE:
        raise ValueError(f"storage: expected one of {list(STORAGE)}, got {storage!r}")
    if height <= 0 or width <= 0:
        raise ValueError(f"height and width must be positive, got {height}x{width}")
    partial = out_dir.with_name(out_dir.name + ".partial")
    partial.mkdir(parents=True, exist_ok=True)
    jobs, plan = [], {}
    for split, src in splits.items():
        if src.kind not in KINDS:
            raise ValueError(f"split {split!r}: kind must be one of {KINDS}, got {src.kind!r}")
        items = list(src.items)
        if not items:
            raise ValueError(f"split {split!r} has no items")
        size = shard_size or (SNIPPETS_PER_SHARD if src.kind == "snippets" else FRAMES_PER_SHARD)
        nshards = math.ceil(len(items) / size)
        plan[split] = (src.kind, len(items), [])
        for k in range(nshards):
            chunk = items[k * size:(k + 1) * size]
            name = f"{split}_{k:03d}.h5"
            plan[split][2].append(name)
            key = _shard_key(split, src.kind, chunk, src.load, height, width, storage)
            path = partial / name
            if path.exists():
                try:
                    verify_shard(path, key, len(chunk))
                    continue  # finished by an earlier, interrupted run, and it reads back whole
                except (OSError, KeyError, ValueError):
                    pass  # other items, or cut short: render it again
                path.unlink()
            jobs.append((str(path), split, src.kind, chunk, src.load, height, width, storage, key))
    total = sum(len(j[3]) for j in jobs)
    bar = tqdm(total=total, desc=f"prepare {dataset}", unit="item", disable=not progress)
    if workers > 1 and len(jobs) > 1:
        ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
        with ctx.Pool(min(workers, len(jobs)), initializer=_die_with_parent, initargs=(os.getpid(),)) as pool:
            for _, n in pool.imap_unordered(_write_shard, jobs):
                bar.update(n)
    else:
        for job in jobs:
            bar.update(_write_shard(job)[1])
    bar.close()
    manifest = {"format_version": FORMAT_VERSION, "dataset": dataset, "source": source, "classes": list(classes),
                "resolution": [int(height), int(width)], "storage": {"name": storage, **STORAGE[storage]},
                "splits": {}}
    for split, (kind, count, shards) in plan.items():
        _, frames, fields = _shard_meta(partial / shards[0])
        manifest["splits"][split] = {"kind": kind, "count": count, "frames": frames, "shards": shards,
                                     "fields": fields}
    manifest.update(extra_manifest or {})
    for stale in partial.iterdir():  # shards of splits or sizes no longer asked for
        if stale.name != MANIFEST and stale.name not in {s for p in plan.values() for s in p[2]}:
            stale.unlink()
    # indent=1 (not bss.io.json_text's 2): the bytes of already prepared, DVC-cached folders stay the same.
    write_text_atomic(partial / MANIFEST, json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    old = out_dir.with_name(out_dir.name + ".old")
    if old.exists():
        shutil.rmtree(old)
    if out_dir.exists():
        os.replace(out_dir, old)
    os.replace(partial, out_dir)
    if old.exists():
        shutil.rmtree(old)
    return manifest


def read_manifest(directory) -> dict:
    """The manifest of a prepared folder, with a clear error when it is not one."""
    path = Path(directory) / MANIFEST
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not a prepared dataset (run stages/prepare.py for it first)")
    manifest = read_json(path, "prepared-data manifest")
    if not isinstance(manifest, dict):
        raise PreparedDataError(f"{path}: not a prepared-data manifest (expected a JSON object); prepare the "
                                "dataset again")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{path}: format_version {manifest.get('format_version')}, expected {FORMAT_VERSION}; "
                         "prepare the dataset again")
    return manifest


class PreparedSplit:
    """Random access to one split: `len`, `[i] -> Sample` reading only item i's chunks."""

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
            with self._reading(name):
                with h5py.File(self.dir / name, "r") as f:
                    sizes.append(f["images"].shape[0])
                    if self.fields["depth"]:
                        full = full and bool((f["depth_size"][:] == self.manifest["resolution"]).all())
        self.depth_at_image_size = full  # every item's depth matches its images (so it can be batched)
        self.offsets = np.cumsum([0] + sizes)
        self._files = {}
        self._pid = None

    def __len__(self) -> int:
        return int(self.offsets[-1])

    @contextlib.contextmanager
    def _reading(self, shard: str):
        """h5py's errors for a truncated or damaged shard (OSError, KeyError, ...) become PreparedDataError."""
        try:
            yield
        except (OSError, KeyError, ValueError, RuntimeError) as exc:
            raise _damaged(self.dir / shard, self.manifest.get("dataset", "<dataset>"), exc) from exc

    def _file(self, k):
        if self._pid != os.getpid():  # HDF5 handles must not cross a fork (DataLoader workers)
            self._files, self._pid = {}, os.getpid()
        if k not in self._files:
            self._files[k] = h5py.File(self.dir / self.shards[k], "r")
        return self._files[k]

    def focal_lengths(self) -> np.ndarray:
        """fx (pixels, at the prepared resolution) of every item, (N,) float32, read without the images."""
        parts = []
        for k, name in enumerate(self.shards):
            with self._reading(name):
                parts.append(self._file(k)["intrinsics"][:, 0, 0])
        return np.concatenate(parts)

    def median_focal(self) -> float:
        """The median fx (pixels) of the split: the camera a depth net trained on it is metric for."""
        return float(np.median(self.focal_lengths()))

    def __getitem__(self, i: int) -> Sample:
        if not 0 <= i < len(self):
            raise IndexError(f"{self.split}: index {i} out of range [0, {len(self)})")
        k = int(np.searchsorted(self.offsets, i, side="right") - 1)
        j = i - int(self.offsets[k])
        with self._reading(self.shards[k]):
            return _read_item(self._file(k), j, self.fields)

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_files"], state["_pid"] = {}, None
        return state


def scale_crop(sample: Sample, scale: float, x0: int, y0: int, smooth_depth: bool = False) -> Sample:
    """Zoom by `scale` >= 1 and crop back to (H, W) at (x0, y0), updating K (the paper's augmentation).

    cv2.resize maps pixel centres as u' = (u + 0.5) * s - 0.5, so c' = (c + 0.5) * s - 0.5 - offset, f' = f * s.
    Images are resized bilinearly, labels with pixel-centre-exact nearest neighbour (no invented values), and
    depth so too unless `smooth_depth` (a network's prediction, as the teacher's maps: bilinearly, as the
    network would have predicted it on the zoomed image).
    """
    T, H, W, _ = sample.images.shape
    h2, w2 = int(round(H * scale)), int(round(W * scale))
    sx, sy = w2 / W, h2 / H
    if not (0 <= x0 <= w2 - W and 0 <= y0 <= h2 - H):
        raise ValueError(f"crop offset ({x0}, {y0}) outside the zoomed image {w2}x{h2}")

    def zoom(a, interp):
        return np.stack([cv2.resize(x, (w2, h2), interpolation=interp)[y0:y0 + H, x0:x0 + W] for x in a])

    K = np.asarray(sample.intrinsics, np.float32).copy()
    K[0, 0] *= sx
    K[1, 1] *= sy
    K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5 - x0
    K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5 - y0
    depth = sample.depth
    if depth is not None and depth.shape[1:] == (H, W):
        depth = (zoom(np.asarray(depth, np.float32), cv2.INTER_LINEAR) if smooth_depth else
                 zoom(depth, cv2.INTER_NEAREST_EXACT))
    labels = zoom(sample.labels, cv2.INTER_NEAREST_EXACT) if sample.labels is not None else None
    return Sample(zoom(sample.images, cv2.INTER_LINEAR), K, sample.poses, depth, labels)


def mirror(sample: Sample) -> Sample:
    """The snippet seen in a mirror: every frame flipped left-right, with K and the poses of that world.

    Column u goes to W - 1 - u, so cx' = W - 1 - cx. The mirror world is the true one with x negated
    (M = diag(-1, 1, 1)): a camera-to-world pose [R | t] becomes [M R M | M t], which keeps R a rotation and
    turns every left turn into a right one. Depth is unchanged, only flipped.
    """
    W = sample.images.shape[2]
    K = np.asarray(sample.intrinsics, np.float32).copy()
    K[0, 2] = W - 1 - K[0, 2]
    poses = sample.poses
    if poses is not None:
        M = np.diag(np.array([-1.0, 1.0, 1.0, 1.0], dtype=np.asarray(poses).dtype))
        poses = M @ np.asarray(poses) @ M
    flip = lambda a: None if a is None else np.ascontiguousarray(np.flip(a, axis=2))  # axis 2 is W in all three
    return Sample(flip(sample.images), K, poses, flip(sample.depth), flip(sample.labels))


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
