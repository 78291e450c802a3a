"""The prepared format: manifest, shard layout, how each storage encodes a field, and every item's checksums
(the package docstring describes the layout). Readers and writers both go through this module."""
from __future__ import annotations

import json
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Sequence

import cv2
import h5py
import numpy as np

from bss.io import read_json

# 3: every field of every item has a CRC-32 (dataset `checksums`); 2: shards record their storage and
# resolution; 1: raw arrays only. A folder of another version is refused (read_manifest): prepare it again.
FORMAT_VERSION = 3
KINDS = ("frames", "snippets", "sequence")
FIELDS = ("poses", "depth", "labels")
MANIFEST = "manifest.json"
# default shard sizes: >= 500 frames per file (few files keep DVC fast), one item per HDF5 chunk
FRAMES_PER_SHARD = 500
SNIPPETS_PER_SHARD = 170
# How each storage holds images, labels and depth (package docstring; bss.config.STORAGES names them).
STORAGE = {"raw": {"images": "raw", "labels": "raw", "depth": "float32"},
           "png": {"images": "png", "labels": "png", "depth": "float32 shuffled"},
           "jpeg": {"images": "jpeg", "labels": "png", "depth": "float16 shuffled"}}
DEFAULT_STORAGE = "raw"
JPEG_QUALITY = 95
PNG_LEVEL = 1  # zlib level of the PNGs: level 3 saved 0.3% of the bytes at 768x384 (bench/storage.py)
ENCODED = h5py.vlen_dtype(np.uint8)
CHECKSUMS = "checksums"  # (N, F) uint32: CRC-32 of each item's stored bytes, one column per checksummed() name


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


class DamagedItem(ValueError):
    """One field of one item of an open shard does not read back: its bytes fail their checksum or do not
    decode. The reader that knows the split and the item's index there turns it into a PreparedDataError."""

    def __init__(self, item: int, field: str, cause: str):
        super().__init__(f"item {item} of the shard, field {field!r}: {cause}")
        self.item, self.field, self.cause = item, field, cause

    def __reduce__(self):  # pickled across DataLoader workers: rebuild from the constructor's arguments
        return type(self), (self.item, self.field, self.cause)


def damaged(path: Path, dataset: str, what: str) -> PreparedDataError:
    return PreparedDataError(f"{path}: damaged prepared data ({what}); rerun prepare_{dataset} "
                             f"(dvc repro -f prepare_{dataset}) to write it again")


def checksummed(fields: dict) -> list[str]:
    """The datasets an item of a shard with `fields` ({poses, depth, labels: stored?}) has a checksum for, in
    the order of the columns of CHECKSUMS."""
    names = ["images", "intrinsics"]
    names += ["poses"] if fields["poses"] else []
    names += ["depth_size", "depth"] if fields["depth"] else []
    return names + (["labels"] if fields["labels"] else [])


def crc32(parts: Iterable[np.ndarray]) -> int:
    """CRC-32 (zlib's) of the bytes of `parts`, arrays in C order, one after the other."""
    crc = 0
    for part in parts:
        crc = zlib.crc32(np.ascontiguousarray(part), crc)
    return crc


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


def _read(j: int, name: str, read: Callable):
    """read(), with whatever h5py or the decoder raise for damaged bytes as DamagedItem(j, name)."""
    try:
        return read()
    except DamagedItem:
        raise
    except (OSError, KeyError, ValueError, RuntimeError) as exc:
        raise DamagedItem(j, name, f"{type(exc).__name__}: {exc}") from exc


def read_item(f, j: int, fields: dict, sums: Sequence[int] | None = None) -> Sample:
    """Item j of the open shard `f`, every field checked against its CRC-32 (of the stored bytes: the array as
    stored, or the encoded images frame after frame, checked before they are decoded) and decoded to the arrays
    it was written from; DamagedItem names the first field that fails. The check changes no value read.

    sums: the item's row of CHECKSUMS where the caller holds the shard's (reading the row costs as much as an
    item's poses); else it is read here.
    """
    H, W = int(f.attrs["height"]), int(f.attrs["width"])
    if sums is None:
        sums = _read(j, CHECKSUMS, lambda: f[CHECKSUMS][j].tolist())
    sums = dict(zip(checksummed(fields), sums))

    def checked(name: str, parts: list) -> list:
        got = crc32(parts)
        if got != sums[name]:
            raise DamagedItem(j, name, f"CRC-32 {got:08x} of the stored bytes, {sums[name]:08x} when written")
        return parts

    def frames(name: str, shape: tuple) -> np.ndarray:
        data = f[name]
        if h5py.check_vlen_dtype(data.dtype) is None:
            return checked(name, [data[j]])[0]
        return np.stack([decode_image(buf, shape) for buf in checked(name, list(data[j]))])

    def array(name: str, index=None) -> np.ndarray:
        return checked(name, [f[name][j if index is None else index]])[0]

    images = _read(j, "images", lambda: frames("images", (H, W, 3)))
    intrinsics = _read(j, "intrinsics", lambda: array("intrinsics"))
    poses = _read(j, "poses", lambda: array("poses")) if fields["poses"] else None
    depth = labels = None
    if fields["depth"]:
        hd, wd = _read(j, "depth_size", lambda: array("depth_size"))
        depth = _read(j, "depth", lambda: array("depth", np.s_[j, :, :hd, :wd])).astype(np.float32, copy=False)
    if fields["labels"]:
        labels = _read(j, "labels", lambda: frames("labels", (H, W)))
    return Sample(images=images, intrinsics=intrinsics, poses=poses, depth=depth, labels=labels)


def verify_shard(path, key: str, count: int) -> None:
    """Raise (ValueError, OSError, KeyError) unless the shard at `path` was written for `key` and every item of
    every dataset reads back whole."""
    with h5py.File(path, "r") as f:
        if str(f.attrs["key"]) != key:
            raise ValueError(f"{path}: written for other items (key {f.attrs['key']!r})")
        for name, data in f.items():
            if data.shape[0] != count:
                raise ValueError(f"{path}: dataset {name!r} has {data.shape[0]} items, expected {count}")
        fields = json.loads(f.attrs["fields"])
        if json.loads(f[CHECKSUMS].attrs["columns"]) != checksummed(fields):
            raise ValueError(f"{path}: checksums of {f[CHECKSUMS].attrs['columns']}, expected {checksummed(fields)}")
        for i in range(count):  # one item at a time: the checksums and decoding catch damaged bytes
            try:
                read_item(f, i, fields)
            except DamagedItem as exc:
                raise ValueError(f"{path}: {exc}") from exc


def read_manifest(directory) -> dict:
    """The manifest of a prepared folder, with a clear error when it is not one."""
    path = Path(directory) / MANIFEST
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not a prepared dataset (run stages/prepare.py for it first)")
    manifest = read_json(path, "prepared-data manifest")
    if not isinstance(manifest, dict):
        raise PreparedDataError(f"{path}: not a prepared-data manifest (expected a JSON object); prepare the "
                                "dataset again")
    version = manifest.get("format_version")
    if version != FORMAT_VERSION:
        older = " (format 1 and 2 shards hold no checksums)" if version in (1, 2) else ""
        dataset = manifest.get("dataset", "<dataset>")
        raise ValueError(f"{path}: format_version {version}, expected {FORMAT_VERSION}{older}; prepare the dataset "
                         f"again (dvc repro -f prepare_{dataset})")
    return manifest
