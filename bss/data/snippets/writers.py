"""Writing a prepared folder: write_prepared and the worker processes that render, write and verify its shards
(resumable, atomic, byte-deterministic: the package docstring)."""
from __future__ import annotations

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
from pathlib import Path
from typing import Sequence

import h5py
import numpy as np
from tqdm import tqdm

from bss.data.snippets.layout import (CHECKSUMS, DEFAULT_STORAGE, ENCODED, FIELDS, FORMAT_VERSION, FRAMES_PER_SHARD,
                                      KINDS, MANIFEST, SNIPPETS_PER_SHARD, STORAGE, Sample, SplitSource,
                                      checksummed, crc32, encode_image, verify_shard)
from bss.io import atomic_write, write_text_atomic

_COMPRESSION = dict(compression="gzip", compression_opts=4, shuffle=False)
_SHUFFLED = dict(compression="gzip", compression_opts=4, shuffle=True)  # shuffle groups the floats' bytes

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
    if s.labels is not None and (s.labels.shape != (T, height, width) or s.labels.dtype != np.uint8):
        raise ValueError(f"{where}: labels must be ({T}, {height}, {width}) uint8, got {s.labels.shape} "
                         f"{s.labels.dtype}")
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


def _frames_dataset(f, name, n, T, shape, codec):
    """The images or labels dataset of a shard: a gzip array (raw), or one encoded image per frame."""
    if codec == "raw":
        return _create(f, name, (n, T) + shape, np.uint8, None)
    return f.create_dataset(name, shape=(n, T), dtype=ENCODED, track_times=False)


def _put(data, index, value: np.ndarray) -> int:
    """Store `value` (already of the dataset's dtype, so HDF5 converts nothing) at `index`; its CRC-32."""
    data[index] = value
    return crc32([value])


def _put_frames(data, i: int, frames: np.ndarray, codec: str) -> int:
    """Store item i's (T, ...) uint8 frames as `codec` says; the CRC-32 of the bytes stored."""
    if codec == "raw":
        return _put(data, i, np.ascontiguousarray(frames))
    encoded = [encode_image(frame, codec) for frame in frames]
    for t, buf in enumerate(encoded):
        data[i, t] = buf
    return crc32(encoded)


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
    """Write the HDF5 datasets of one shard to `path`, each field as STORAGE[storage] says, and each item's
    CRC-32s (layout.checksummed) of what was stored.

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
                columns = checksummed(dict(zip(FIELDS, has)))
                sums = f.create_dataset(CHECKSUMS, shape=(n, len(columns)), dtype=np.uint32, track_times=False)
                sums.attrs["columns"] = json.dumps(columns)
            elif has != fields or T != frames:
                raise ValueError(f"{where}: every item of a split must have the same frames and fields "
                                 f"({dict(zip(FIELDS, fields))}, T={frames}); got {dict(zip(FIELDS, has))}, T={T}")
            crc = {"images": _put_frames(f["images"], i, s.images, codecs["images"]),
                   "intrinsics": _put(f["intrinsics"], i, np.asarray(s.intrinsics, np.float32))}
            if has[0]:
                crc["poses"] = _put(f["poses"], i, np.asarray(s.poses, np.float32))
            if has[1]:
                hd, wd = s.depth.shape[1:]
                if hd > dmax[0] or wd > dmax[1]:
                    dmax = (max(dmax[0], hd), max(dmax[1], wd))
                    f["depth"].resize((n, frames) + dmax)
                crc["depth"] = _put(f["depth"], np.s_[i, :, :hd, :wd], s.depth.astype(depth_dtype))
                crc["depth_size"] = _put(f["depth_size"], i, np.array([hd, wd], np.int32))
            if has[2]:
                crc["labels"] = _put_frames(f["labels"], i, s.labels, codecs["labels"])
            f[CHECKSUMS][i] = [crc[c] for c in columns]
        f.attrs["key"] = key
        f.attrs["storage"] = storage
        f.attrs["height"], f.attrs["width"] = height, width
        f.attrs["frames"] = frames
        f.attrs["fields"] = json.dumps(dict(zip(FIELDS, fields)))


def _shard_meta(path) -> tuple[str, int, dict]:
    with h5py.File(path, "r") as f:
        return str(f.attrs["key"]), int(f.attrs["frames"]), json.loads(f.attrs["fields"])


def write_prepared(out_dir, *, dataset: str, source: str, classes: Sequence[str], height: int, width: int,
                   splits: dict[str, SplitSource], workers: int = 2, shard_size: int | None = None,
                   progress: bool = True, extra_manifest: dict | None = None, storage: str = DEFAULT_STORAGE) -> dict:
    """Write a prepared folder (the layout: the bss.data.snippets docstring); returns the manifest.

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
    # The bar closes (ends its line) before any error leaves here: the error is printed on a line of its own.
    with tqdm(total=total, desc=f"prepare {dataset}", unit="item", disable=not progress) as bar:
        if workers > 1 and len(jobs) > 1:
            ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
            with ctx.Pool(min(workers, len(jobs)), initializer=_die_with_parent, initargs=(os.getpid(),)) as pool:
                for _, n in pool.imap_unordered(_write_shard, jobs):
                    bar.update(n)
        else:
            for job in jobs:
                bar.update(_write_shard(job)[1])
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
