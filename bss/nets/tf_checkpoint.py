"""Read and write TensorFlow V2 checkpoints ("tensor bundles") with numpy only, without TensorFlow installed.

Made for the public TensorFlow-1 AdapNet++ checkpoints (`conv0/weights`, `conv0/BatchNorm/moving_mean`, ...):
`read_checkpoint(path)` gives {variable name: numpy array}; `write_checkpoint(prefix, tensors)` writes a
bundle that TensorFlow reads (`tf.train.load_checkpoint`), for fixtures and round trips;
`checkpoint_files(path)` lists the files that read_checkpoint reads.

A bundle with prefix P (`.../model.ckpt-150000`) is two or more files:
- `P.index`: a LevelDB table ("SSTable"; its format, blocks and crcs: bss.nets.tf_table) mapping each variable
  name to a BundleEntryProto (dtype, shape, data shard, byte offset, size, masked crc32c of the bytes); the entry
  with the empty key "" is the BundleHeaderProto (number of data shards, endianness, version). Keys are sorted
  bytewise.
- `P.data-00000-of-00001` (one file per shard): the tensors' bytes, little-endian, row-major, back to back.
  A string tensor is its elements' lengths as varint32s, the masked crc32c of those lengths (as uint32 LE),
  then the elements' bytes.

This module is the bundle: the protobuf messages of the index's values, the tensors' bytes, the files. Not
supported: V1 checkpoints (a single `.ckpt` file without `.index`), partitioned (sliced) variables, big-endian
bundles, and dtypes numpy lacks (bfloat16, quantized, resource, variant); each raises TFCheckpointError naming
the file and the variable.
"""
from __future__ import annotations

import math
import os
import re
import struct
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np

from bss.io import atomic_write, write_bytes_atomic
from bss.nets.tf_table import (BLOCK_SIZE, FormatError, build_table, crc32c, encode_varint, mask_crc, read_table,
                               read_varint, unmask_crc)

__all__ = ["TFCheckpointError", "checkpoint_files", "crc32c", "read_checkpoint", "write_checkpoint"]

__all__ = ["TFCheckpointError", "checkpoint_files", "crc32c", "read_checkpoint", "write_checkpoint"]

# DataType enum (tensorflow/core/framework/types.proto) -> numpy dtype of the stored bytes.
DTYPES: dict[int, np.dtype] = {
    1: np.dtype("<f4"), 2: np.dtype("<f8"), 3: np.dtype("<i4"), 4: np.dtype("u1"), 5: np.dtype("<i2"),
    6: np.dtype("i1"), 8: np.dtype("<c8"), 9: np.dtype("<i8"), 10: np.dtype("?"), 17: np.dtype("<u2"),
    18: np.dtype("<c16"), 19: np.dtype("<f2"), 22: np.dtype("<u4"), 23: np.dtype("<u8"),
}
DT_STRING = 7  # read as an object array of bytes (tf.train.Checkpoint stores its object graph as one)


class TFCheckpointError(ValueError):
    """A TF checkpoint that cannot be read or written; the message names the file (and variable) and what was
    expected."""


# ---------------------------------------------------------------------------------------------------------
# The three protobuf messages, by hand (protobuf wire format: a field is varint (number << 3 | wire type),
# then a varint (type 0), 8 bytes (1), a varint length and that many bytes (2) or 4 bytes (5)).
# ---------------------------------------------------------------------------------------------------------
def _proto_fields(buf: bytes) -> Iterator[tuple[int, int | bytes]]:
    """(field number, value) of each field of a serialized message: numbers as unsigned ints, the rest bytes."""
    pos = 0
    while pos < len(buf):
        tag, pos = read_varint(buf, pos)
        wire_type = tag & 7
        if wire_type == 0:
            value, pos = read_varint(buf, pos)
        elif wire_type in (1, 5):
            width = 8 if wire_type == 1 else 4
            value, pos = int.from_bytes(buf[pos:pos + width], "little"), pos + width
        elif wire_type == 2:
            length, pos = read_varint(buf, pos)
            value, pos = bytes(buf[pos:pos + length]), pos + length
        else:
            raise FormatError(f"protobuf wire type {wire_type} (groups are not used by TF)")
        if pos > len(buf):
            raise FormatError("truncated protobuf message")
        yield tag >> 3, value


def _number(value: int | bytes) -> int:
    """A varint or fixed-width field's value; a length-delimited one where a number belongs is corrupt."""
    if isinstance(value, bytes):
        raise FormatError("a length-delimited protobuf field where a number was expected")
    return value


def _message(value: int | bytes) -> bytes:
    """A length-delimited field's bytes; a number where a message belongs is corrupt."""
    if not isinstance(value, bytes):
        raise FormatError("a number where a protobuf message was expected")
    return value


def _int64(value: int) -> int:
    """A protobuf int64 read as an unsigned varint, back to signed (negative numbers take 10 bytes)."""
    return value - (1 << 64) if value >= 1 << 63 else value


def _varint_field(number: int, value: int) -> bytes:
    """A varint field; zero is left out, as proto3 does."""
    return encode_varint(number << 3) + encode_varint(value) if value else b""


def _bytes_field(number: int, value: bytes) -> bytes:
    return encode_varint(number << 3 | 2) + encode_varint(len(value)) + value


@dataclass(frozen=True)
class _Entry:
    """A BundleEntryProto: where a tensor's bytes are and what they are."""

    dtype: int  # DataType enum
    shape: tuple[int, ...]
    shard_id: int
    offset: int
    size: int
    masked_crc: int
    sliced: bool  # has `slices`: a partitioned variable, stored as slices under other keys


def _parse_header(buf: bytes) -> tuple[int, int]:
    """BundleHeaderProto -> (num_shards (1), endianness (2): 0 little, 1 big); version (3) is not checked."""
    fields = dict(_proto_fields(buf))
    return _number(fields.get(1, 0)), _number(fields.get(2, 0))


def _parse_shape(buf: bytes) -> tuple[int, ...]:
    """TensorShapeProto: repeated dim (2) {size (1) int64, name (2)}, unknown_rank (3) bool."""
    dims = []
    for number, value in _proto_fields(buf):
        if number == 2:
            dims.append(_int64(_number(dict(_proto_fields(_message(value))).get(1, 0))))
        elif number == 3 and value:
            raise FormatError("shape of unknown rank")
    if any(dim < 0 for dim in dims):
        raise FormatError(f"shape {dims} has unknown dimensions")
    return tuple(dims)


def _parse_entry(buf: bytes) -> _Entry:
    """BundleEntryProto: dtype (1), shape (2), shard_id (3), offset (4), size (5), crc32c (6, fixed32),
    repeated slices (7)."""
    dtype, shape, shard_id, offset, size, crc, sliced = 0, (), 0, 0, 0, 0, False
    for number, value in _proto_fields(buf):
        if number == 1:
            dtype = _number(value)
        elif number == 2:
            shape = _parse_shape(_message(value))
        elif number == 3:
            shard_id = _number(value)
        elif number == 4:
            offset = _int64(_number(value))
        elif number == 5:
            size = _int64(_number(value))
        elif number == 6:
            crc = _number(value)
        elif number == 7:
            sliced = True
    return _Entry(dtype, shape, shard_id, offset, size, crc, sliced)


def _encode_header(num_shards: int) -> bytes:
    """BundleHeaderProto: little-endian (0, left out), version {producer: 1} as TF's BundleWriter."""
    return _varint_field(1, num_shards) + _bytes_field(3, _varint_field(1, 1))


def _encode_entry(dtype: int, shape: tuple[int, ...], offset: int, size: int, masked_crc: int) -> bytes:
    """BundleEntryProto of a tensor in shard 0."""
    dims = b"".join(_bytes_field(2, _varint_field(1, dim)) for dim in shape)
    return (_varint_field(1, dtype) + _bytes_field(2, dims) + _varint_field(4, offset) + _varint_field(5, size)
            + encode_varint(6 << 3 | 5) + struct.pack("<I", masked_crc))



# ---------------------------------------------------------------------------------------------------------
# Tensors: bytes <-> arrays.
# ---------------------------------------------------------------------------------------------------------
def _decode_tensor(raw: np.ndarray, entry: _Entry) -> tuple[np.ndarray, int]:
    """The array that an entry's bytes `raw` ((size,) uint8) hold, and the crc32c that TF stores for them
    (a numeric entry's size is checked against its shape before)."""
    if entry.dtype != DT_STRING:
        return raw.view(DTYPES[entry.dtype]).reshape(entry.shape), crc32c(raw)
    count = math.prod(entry.shape)
    data = raw.tobytes()
    lengths, pos = [], 0
    for _ in range(count):
        length, pos = read_varint(data, pos)
        lengths.append(length)
    lengths_u32 = np.array(lengths, dtype="<u4")
    if pos + 4 + sum(lengths) != len(data):
        raise FormatError(f"{len(data)} bytes for {count} strings of lengths totalling {sum(lengths)}")
    # The crc covers the lengths as uint32s (not their varints), the lengths' masked crc, and the strings.
    if unmask_crc(int.from_bytes(data[pos:pos + 4], "little")) != crc32c(lengths_u32):
        raise FormatError("crc32c mismatch in the string lengths: corrupted file")
    strings = np.empty(count, dtype=object)
    ends = np.cumsum(lengths, dtype=np.int64) + pos + 4
    strings[:] = [data[end - length:end] for end, length in zip(ends.tolist(), lengths)]
    return strings.reshape(entry.shape), crc32c(lengths_u32.tobytes() + data[pos:])


def _encode_tensor(array: np.ndarray) -> tuple[int, bytes | np.ndarray, int]:
    """(DataType, the bytes to store, their crc32c) of a numeric or bool array, or of an array of bytes."""
    if array.dtype.kind in "OS":
        items = array.reshape(-1).tolist()
        if not all(isinstance(item, bytes) for item in items):
            raise ValueError("an array of strings must hold bytes (encode str first)")
        lengths_u32 = np.array([len(item) for item in items], dtype="<u4")
        tail = struct.pack("<I", mask_crc(crc32c(lengths_u32))) + b"".join(items)
        lengths = b"".join(encode_varint(len(item)) for item in items)
        return DT_STRING, lengths + tail, crc32c(lengths_u32.tobytes() + tail)
    for number, dtype in DTYPES.items():
        if (array.dtype.kind, array.dtype.itemsize) == (dtype.kind, dtype.itemsize):  # any byte order
            stored = np.ascontiguousarray(array, dtype=dtype).reshape(-1).view(np.uint8)
            return number, stored, crc32c(stored)
    raise ValueError(f"dtype {array.dtype} has no TensorFlow counterpart here")


def _read_tensors(data: BinaryIO, data_path: Path, entries: list[tuple[str, _Entry]]) -> dict[str, np.ndarray]:
    """The tensors of one data shard, by name; entries: (name, entry) in this shard."""
    file_size = os.fstat(data.fileno()).st_size
    tensors = {}
    for name, entry in sorted(entries, key=lambda item: item[1].offset):  # read the file front to back
        end = entry.offset + entry.size
        if entry.offset < 0 or end > file_size:
            raise TFCheckpointError(f"{data_path}: variable {name!r} needs bytes [{entry.offset}, {end}), the "
                                    f"file has {file_size}: truncated data shard")
        data.seek(entry.offset)
        raw = np.empty(entry.size, dtype=np.uint8)
        data.readinto(raw)
        try:
            tensors[name], crc = _decode_tensor(raw, entry)
        except FormatError as exc:
            raise TFCheckpointError(f"{data_path}: variable {name!r}: {exc}") from None
        if crc != unmask_crc(entry.masked_crc):
            raise TFCheckpointError(f"{data_path}: crc32c mismatch for variable {name!r} (stored "
                                    f"{unmask_crc(entry.masked_crc):#010x}, read {crc:#010x}): corrupted file")
    return tensors


# ---------------------------------------------------------------------------------------------------------
# Files.
# ---------------------------------------------------------------------------------------------------------
def _index_path(prefix: Path) -> Path:
    return prefix.with_name(prefix.name + ".index")


def _data_path(prefix: Path, shard: int, num_shards: int) -> Path:
    return prefix.with_name(f"{prefix.name}.data-{shard:05d}-of-{num_shards:05d}")


def _prefix_in_folder(folder: Path) -> Path:
    """The prefix that a folder's TF `checkpoint` file names (the latest save), else its one `*.index`."""
    state = folder / "checkpoint"
    if state.is_file():
        match = re.search(r'^model_checkpoint_path:\s*"(.*)"\s*$', state.read_text(errors="replace"), re.M)
        if match is None:
            raise TFCheckpointError(f'{state}: expected a line model_checkpoint_path: "..." (a TF checkpoint '
                                    "state file)")
        recorded = Path(match[1])
        prefix = recorded if recorded.is_absolute() else folder / recorded
        # A folder copied from the machine that trained keeps that machine's absolute paths.
        return prefix if _index_path(prefix).exists() else folder / recorded.name
    indexes = sorted(folder.glob("*.index"))
    if len(indexes) != 1:
        found = ", ".join(path.name for path in indexes) or "none"
        raise TFCheckpointError(f"{folder}: expected a TF 'checkpoint' file or exactly one *.index file; "
                                f"found {found}")
    return indexes[0].with_name(indexes[0].name[:-len(".index")])


def _resolve_prefix(path: Path) -> Path:
    """The bundle prefix for a prefix, an .index or .data-* file, or a folder."""
    if path.is_dir():
        return _prefix_in_folder(path)
    if path.name.endswith(".index"):
        return path.with_name(path.name[:-len(".index")])
    match = re.fullmatch(r"(.+)\.data-\d{5}-of-\d{5}", path.name)
    return path.with_name(match[1]) if match else path


def _checked_entries(index: Path, table: bytes) -> tuple[int, list[tuple[str, _Entry]]]:
    """(num_shards, [(name, entry)]) of an index file's bytes, every entry one that read_checkpoint can read."""
    try:
        records = read_table(table)
    except FormatError as exc:
        raise TFCheckpointError(f"{index}: {exc}") from None
    if not records or records[0][0] != b"":
        raise TFCheckpointError(f"{index}: no header entry (key ''): not a TensorFlow checkpoint index")
    try:
        num_shards, endianness = _parse_header(records[0][1])
    except FormatError as exc:
        raise TFCheckpointError(f"{index}: header entry: {exc}") from None
    entries = []
    for key, value in records[1:]:
        name = key.decode("utf-8", errors="backslashreplace")
        try:
            entries.append((name, _parse_entry(value)))
        except FormatError as exc:
            raise TFCheckpointError(f"{index}: entry of variable {name!r}: {exc}") from None
    if endianness != 0:
        raise TFCheckpointError(f"{index}: written on a big-endian machine; only little-endian bundles are "
                                "supported")
    for name, entry in entries:
        if entry.sliced:
            raise TFCheckpointError(f"{index}: variable {name!r} is partitioned (stored as slices); sliced "
                                    "variables are not supported")
        if entry.dtype not in DTYPES and entry.dtype != DT_STRING:
            raise TFCheckpointError(f"{index}: variable {name!r} has DataType {entry.dtype} "
                                    "(tensorflow/core/framework/types.proto), which is not supported")
        dtype = DTYPES.get(entry.dtype)
        if dtype is not None and entry.size != math.prod(entry.shape) * dtype.itemsize:
            raise TFCheckpointError(f"{index}: variable {name!r} has {entry.size} bytes for a {dtype} tensor of "
                                    f"shape {entry.shape}; expected {math.prod(entry.shape) * dtype.itemsize}")
        if not 0 <= entry.shard_id < num_shards:
            raise TFCheckpointError(f"{index}: variable {name!r} is in data shard {entry.shard_id}, but the "
                                    f"header says {num_shards} shards")
    return num_shards, entries


def _open_index(path: str | os.PathLike) -> tuple[Path, int, list[tuple[str, _Entry]]]:
    """(prefix, num_shards, [(name, entry)]) of the checkpoint at `path` (as read_checkpoint takes it)."""
    prefix = _resolve_prefix(Path(path))
    index = _index_path(prefix)
    if not index.is_file():
        hint = "; V1 checkpoints (one .ckpt file, without .index) are not supported" if prefix.is_file() else ""
        raise TFCheckpointError(f"{index}: no such file; expected a TensorFlow V2 checkpoint (<prefix>.index + "
                                f"<prefix>.data-*-of-*){hint}")
    num_shards, entries = _checked_entries(index, index.read_bytes())
    return prefix, num_shards, entries


def read_checkpoint(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """All variables of a TF V2 checkpoint, {name: array} in key order; arrays have the stored shape and dtype
    (strings: object arrays of bytes). `path`: the prefix (`.../model.ckpt-150000`), its `.index` (or a
    `.data-*` shard), or a folder with a TF `checkpoint` file or exactly one `*.index`."""
    prefix, num_shards, entries = _open_index(path)
    tensors: dict[str, np.ndarray] = {}
    for shard in range(num_shards):
        data_path = _data_path(prefix, shard, num_shards)
        in_shard = [(name, entry) for name, entry in entries if entry.shard_id == shard]
        if not in_shard:
            continue
        if not data_path.is_file():
            raise TFCheckpointError(f"{data_path}: no such file; expected data shard {shard} of {num_shards} "
                                    f"of the checkpoint {_index_path(prefix)}")
        with open(data_path, "rb") as data:
            tensors.update(_read_tensors(data, data_path, in_shard))
    return {name: tensors[name] for name, _ in entries}


def checkpoint_files(path: str | os.PathLike) -> list[Path]:
    """The files read_checkpoint(path) reads: the `.index`, then each data shard that holds a variable (e.g. to
    record their sha256 beside what was made from them)."""
    prefix, num_shards, entries = _open_index(path)
    shards = sorted({entry.shard_id for _, entry in entries})
    return [_index_path(prefix)] + [_data_path(prefix, shard, num_shards) for shard in shards]


def write_checkpoint(prefix: str | os.PathLike, tensors: Mapping[str, np.ndarray], *,
                     block_size: int = BLOCK_SIZE) -> None:
    """Write `tensors` ({name: array}; numeric, bool, or bytes arrays) as the one-shard V2 bundle
    `<prefix>.index` + `<prefix>.data-00000-of-00001`, readable by TensorFlow's tf.train.load_checkpoint.
    `block_size`: bytes of index entries per table block (TF's default; smaller values make more blocks)."""
    prefix = Path(prefix)
    index = _index_path(prefix)
    encoded = []
    for name in sorted(tensors, key=lambda name: str(name).encode()):
        if not isinstance(name, str) or not name:
            raise TFCheckpointError(f"{index}: variable names must be non-empty strings, got {name!r}")
        array = np.asarray(tensors[name])
        try:
            encoded.append((name, array.shape, *_encode_tensor(array)))
        except ValueError as exc:
            raise TFCheckpointError(f"{index}: variable {name!r}: {exc}") from None
    records, offset = [(b"", _encode_header(1))], 0
    for name, shape, dtype, stored, crc in encoded:
        records.append((name.encode(), _encode_entry(dtype, shape, offset, len(stored), mask_crc(crc))))
        offset += len(stored)

    def write_data(tmp: Path) -> None:
        with open(tmp, "wb") as out:
            for _name, _shape, _dtype, stored, _crc in encoded:
                out.write(stored)

    atomic_write(_data_path(prefix, 0, 1), write_data)
    write_bytes_atomic(index, build_table(records, block_size))  # last: an index means its data is complete
