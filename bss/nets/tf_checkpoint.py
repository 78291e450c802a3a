"""Read and write TensorFlow V2 checkpoints ("tensor bundles") with numpy only, without TensorFlow installed.

Made for the public TensorFlow-1 AdapNet++ checkpoints (`conv0/weights`, `conv0/BatchNorm/moving_mean`, ...):
`read_checkpoint(path)` gives {variable name: numpy array}; `write_checkpoint(prefix, tensors)` writes a
bundle that TensorFlow reads (`tf.train.load_checkpoint`), for fixtures and round trips;
`checkpoint_files(path)` lists the files that read_checkpoint reads.

A bundle with prefix P (`.../model.ckpt-150000`) is two or more files:
- `P.index`: a LevelDB table ("SSTable") mapping each variable name to a BundleEntryProto (dtype, shape, data
  shard, byte offset, size, masked crc32c of the bytes); the entry with the empty key "" is the
  BundleHeaderProto (number of data shards, endianness, version). Keys are sorted bytewise.
- `P.data-00000-of-00001` (one file per shard): the tensors' bytes, little-endian, row-major, back to back.
  A string tensor is its elements' lengths as varint32s, the masked crc32c of those lengths (as uint32 LE),
  then the elements' bytes.

Index file (tensorflow/core/lib/io/{format,block_builder,table_builder}.cc, LevelDB's doc/table_format.md):

    [data block][trailer] ... [data block][trailer] [metaindex block][trailer] [index block][trailer] [footer]

- block: its entries, then the byte offsets of its restart points (uint32 LE each), then their count (uint32
  LE). An entry is varint32 `shared`, varint32 `non_shared`, varint32 `value_length`, `non_shared` key bytes,
  the value: its key is the previous key's first `shared` bytes and the new ones. At a restart point
  `shared` is 0 (TF restarts every 16 entries in data blocks, at every entry in the index block).
- trailer (5 bytes): compression type (0 none, 1 snappy: TF's default, kept where it saves >= 1/8) and the
  masked crc32c (uint32 LE) of the stored block bytes followed by the type byte.
- index block: per data block, a key >= its last key and < the next block's first -> the block's handle.
  TF writes nothing in the metaindex block.
- block handle: varint64 offset, varint64 size (the size leaves out the trailer).
- footer (48 bytes): metaindex handle, index handle, zeros up to 40 bytes, magic 0xdb4775248b80fb57 (uint64 LE).

Masked crc (TF's crc32c::Mask, in the block trailers and in BundleEntryProto.crc32c): rotate the CRC-32C right
by 15 bits and add 0xa282ead8 (mod 2**32). Not supported: V1 checkpoints (a single `.ckpt` file without
`.index`), partitioned (sliced) variables, big-endian bundles, and dtypes numpy lacks (bfloat16, quantized,
resource, variant); each raises TFCheckpointError naming the file and the variable.
"""
from __future__ import annotations

import functools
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

__all__ = ["TFCheckpointError", "checkpoint_files", "crc32c", "read_checkpoint", "write_checkpoint"]

# DataType enum (tensorflow/core/framework/types.proto) -> numpy dtype of the stored bytes.
DTYPES: dict[int, np.dtype] = {
    1: np.dtype("<f4"), 2: np.dtype("<f8"), 3: np.dtype("<i4"), 4: np.dtype("u1"), 5: np.dtype("<i2"),
    6: np.dtype("i1"), 8: np.dtype("<c8"), 9: np.dtype("<i8"), 10: np.dtype("?"), 17: np.dtype("<u2"),
    18: np.dtype("<c16"), 19: np.dtype("<f2"), 22: np.dtype("<u4"), 23: np.dtype("<u8"),
}
DT_STRING = 7  # read as an object array of bytes (tf.train.Checkpoint stores its object graph as one)

TABLE_MAGIC = 0xDB4775248B80FB57
FOOTER_SIZE = 48  # two block handles padded to 40 bytes, then the magic number
TRAILER_SIZE = 5  # compression type byte + masked crc32c
NO_COMPRESSION, SNAPPY = 0, 1
BLOCK_SIZE = 262144  # TF's table::Options: bytes of entries per data block before a new one starts
RESTART_INTERVAL = 16
MASK_DELTA = 0xA282EAD8


class TFCheckpointError(ValueError):
    """A TF checkpoint that cannot be read or written; the message names the file (and variable) and what was
    expected."""


class _FormatError(Exception):
    """Malformed bytes; read_checkpoint adds the file (and the variable) and raises TFCheckpointError."""


# ---------------------------------------------------------------------------------------------------------
# CRC-32C (Castagnoli; reflected polynomial 0x82f63b78, initial value and final xor 0xffffffff).
#
# numpy only: the PyPI `crc32c` package is ~60x faster, but this checks 120 MB in about half a second, which
# does not justify a dependency. A byte-at-a-time Python loop would take a minute for that (it is kept for
# inputs under 4 KiB, where it beats numpy's fixed cost), so the data is cut into 64-byte chunks whose CRC
# registers advance together (one numpy step per byte position), and the chunks' registers are merged
# pairwise. The register update is linear over GF(2): for a register started at 0,
# R(A + B) = Z_len(B)(R(A)) xor R(B), where Z_n (feed n zero bytes) is a 32x32 bit matrix.
# ---------------------------------------------------------------------------------------------------------
_CHUNK_LOG2 = 6
PIECE_BYTES = 1 << 22  # bytes per vectorised pass: bounds the temporaries at a few times 4 MiB
SMALL_BYTES = 4096  # inputs shorter than this take the Python loop (measured: 0.5 ms either way at 4 KiB)


def _byte_table() -> np.ndarray:
    """(256,) uint32: the register after feeding one byte b to a register b (the classic CRC table)."""
    table = np.arange(256, dtype=np.uint32)
    for _ in range(8):
        table = np.where(table & 1, (table >> 1) ^ np.uint32(0x82F63B78), table >> 1)
    return table


_TABLE = _byte_table()
_TABLE_LIST = _TABLE.tolist()  # Python ints index faster than numpy scalars in the byte loop


def _apply(columns: tuple[int, ...], register: int) -> int:
    """A 32x32 bit matrix (its 32 columns as ints) times a 32-bit register."""
    out, bit = 0, 0
    while register:
        if register & 1:
            out ^= columns[bit]
        register >>= 1
        bit += 1
    return out


@functools.cache
def _zeros_operator(log2_n: int) -> tuple[int, ...]:
    """Columns of Z_n for n = 2**log2_n zero bytes: column j is the register that 1 << j becomes."""
    if log2_n == 0:
        return tuple(int(_TABLE[(1 << j) & 0xFF]) ^ ((1 << j) >> 8) for j in range(32))
    half = _zeros_operator(log2_n - 1)
    return tuple(_apply(half, column) for column in half)


@functools.cache
def _zeros_tables(log2_n: int) -> np.ndarray:
    """(4, 256) uint32: Z_n of byte k of a register, for n = 2**log2_n, so Z_n applies to arrays by lookups."""
    columns = np.array(_zeros_operator(log2_n), dtype=np.uint32).reshape(4, 8)  # (byte k, bit within it)
    bits = ((np.arange(256)[:, None] >> np.arange(8)) & 1).astype(bool)  # (256, 8)
    return np.bitwise_xor.reduce(np.where(bits, columns[:, None, :], np.uint32(0)), axis=2)


def _feed_zeros(register: int, n: int) -> int:
    """Z_n(register): n zero bytes through the register, as the product of Z_(2**k) for the bits k of n."""
    log2 = 0
    while n:
        if n & 1:
            register = _apply(_zeros_operator(log2), register)
        n >>= 1
        log2 += 1
    return register


def _crc_loop(data: bytes) -> int:
    """CRC-32C a byte at a time (for short inputs)."""
    crc = 0xFFFFFFFF
    for byte in data:
        crc = _TABLE_LIST[(crc ^ byte) & 0xFF] ^ (crc >> 8)
    return crc ^ 0xFFFFFFFF


def _piece_register(piece: np.ndarray) -> int:
    """R(piece) for a register started at 0; piece: (n,) uint8."""
    chunk = 1 << _CHUNK_LOG2
    n_chunks = 1 << (-(-piece.size // chunk) - 1).bit_length()  # a power of two, for the pairwise merge
    padded = np.zeros(n_chunks * chunk, np.uint8)
    padded[padded.size - piece.size:] = piece  # leading zeros leave a register that starts at 0 at 0
    rows = padded.reshape(n_chunks, chunk).T.copy()  # (chunk, n_chunks): row i holds byte i of every chunk
    registers = np.zeros(n_chunks, np.uint32)
    for row in rows:
        registers = _TABLE[(registers ^ row) & 0xFF] ^ (registers >> 8)
    log2_len = _CHUNK_LOG2
    while registers.size > 1:
        tables, left = _zeros_tables(log2_len), registers[0::2]
        shifted = (tables[0][left & 0xFF] ^ tables[1][(left >> 8) & 0xFF] ^ tables[2][(left >> 16) & 0xFF]
                   ^ tables[3][left >> 24])
        registers = shifted ^ registers[1::2]
        log2_len += 1
    return int(registers[0])


def crc32c(data: bytes | bytearray | memoryview | np.ndarray) -> int:
    """CRC-32C of the bytes of `data` (a contiguous array counts as its raw bytes), as TF's crc32c::Value."""
    buf = np.frombuffer(data, dtype=np.uint8)
    if buf.size < SMALL_BYTES:
        return _crc_loop(buf.tobytes())
    register = 0
    for start in range(0, buf.size, PIECE_BYTES):
        piece = buf[start:start + PIECE_BYTES]
        register = _feed_zeros(register, piece.size) ^ _piece_register(piece)
    return _feed_zeros(0xFFFFFFFF, buf.size) ^ register ^ 0xFFFFFFFF


def _mask(crc: int) -> int:
    """TF's crc32c::Mask: stored crcs are masked, since a crc of bytes that embed crcs is weak."""
    return ((((crc >> 15) | (crc << 17)) & 0xFFFFFFFF) + MASK_DELTA) & 0xFFFFFFFF


def _unmask(masked: int) -> int:
    rotated = (masked - MASK_DELTA) & 0xFFFFFFFF
    return ((rotated >> 17) | (rotated << 15)) & 0xFFFFFFFF


# ---------------------------------------------------------------------------------------------------------
# Varints and the three protobuf messages, by hand (protobuf wire format: a field is varint (number << 3 |
# wire type), then a varint (type 0), 8 bytes (1), a varint length and that many bytes (2) or 4 bytes (5)).
# ---------------------------------------------------------------------------------------------------------
def _read_varint(buf: bytes, pos: int) -> tuple[int, int]:
    """The unsigned base-128 varint at buf[pos:] and the position after it."""
    value, shift = 0, 0
    while True:
        if pos >= len(buf):
            raise _FormatError("truncated varint")
        byte = buf[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        if byte < 0x80:
            return value, pos
        shift += 7
        if shift >= 70:
            raise _FormatError("varint longer than 10 bytes")


def _varint(value: int) -> bytes:
    out = bytearray()
    while value >= 0x80:
        out.append(value & 0x7F | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def _proto_fields(buf: bytes) -> Iterator[tuple[int, int | bytes]]:
    """(field number, value) of each field of a serialized message: numbers as unsigned ints, the rest bytes."""
    pos = 0
    while pos < len(buf):
        tag, pos = _read_varint(buf, pos)
        wire_type = tag & 7
        if wire_type == 0:
            value, pos = _read_varint(buf, pos)
        elif wire_type in (1, 5):
            width = 8 if wire_type == 1 else 4
            value, pos = int.from_bytes(buf[pos:pos + width], "little"), pos + width
        elif wire_type == 2:
            length, pos = _read_varint(buf, pos)
            value, pos = bytes(buf[pos:pos + length]), pos + length
        else:
            raise _FormatError(f"protobuf wire type {wire_type} (groups are not used by TF)")
        if pos > len(buf):
            raise _FormatError("truncated protobuf message")
        yield tag >> 3, value


def _number(value: int | bytes) -> int:
    """A varint or fixed-width field's value; a length-delimited one where a number belongs is corrupt."""
    if isinstance(value, bytes):
        raise _FormatError("a length-delimited protobuf field where a number was expected")
    return value


def _message(value: int | bytes) -> bytes:
    """A length-delimited field's bytes; a number where a message belongs is corrupt."""
    if not isinstance(value, bytes):
        raise _FormatError("a number where a protobuf message was expected")
    return value


def _int64(value: int) -> int:
    """A protobuf int64 read as an unsigned varint, back to signed (negative numbers take 10 bytes)."""
    return value - (1 << 64) if value >= 1 << 63 else value


def _varint_field(number: int, value: int) -> bytes:
    """A varint field; zero is left out, as proto3 does."""
    return _varint(number << 3) + _varint(value) if value else b""


def _bytes_field(number: int, value: bytes) -> bytes:
    return _varint(number << 3 | 2) + _varint(len(value)) + value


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
            raise _FormatError("shape of unknown rank")
    if any(dim < 0 for dim in dims):
        raise _FormatError(f"shape {dims} has unknown dimensions")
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
            + _varint(6 << 3 | 5) + struct.pack("<I", masked_crc))


# ---------------------------------------------------------------------------------------------------------
# Snappy decompression (google/snappy's format_description.txt): varint uncompressed length, then elements.
# The low 2 bits of an element's tag byte: 0 literal (length - 1 in the upper 6 bits, or, for 60-63, in the
# next 1-4 bytes LE), 1 copy with length 4 + bits 2-4 and offset bits 5-7 << 8 | next byte, 2 and 3 copy with
# length (upper 6 bits) + 1 and a 2- or 4-byte LE offset. A copy repeats bytes from `offset` back in the
# output, and may overlap what it writes (offset < length repeats a pattern).
# ---------------------------------------------------------------------------------------------------------
def _little_endian(data: bytes, pos: int, width: int) -> tuple[int, int]:
    if pos + width > len(data):
        raise _FormatError("truncated snappy data")
    return int.from_bytes(data[pos:pos + width], "little"), pos + width


def _snappy_decompress(data: bytes) -> bytes:
    """The bytes that the snappy-compressed `data` stands for."""
    length, pos = _read_varint(data, 0)
    out = bytearray()
    while pos < len(data):
        tag, pos = _little_endian(data, pos, 1)
        kind = tag & 3
        if kind == 0:
            n = tag >> 2
            if n >= 60:
                n, pos = _little_endian(data, pos, n - 59)
            literal, pos = data[pos:pos + n + 1], pos + n + 1
            if pos > len(data):
                raise _FormatError("truncated snappy literal")
            out += literal
            continue
        if kind == 1:
            n = 4 + ((tag >> 2) & 7)
            low, pos = _little_endian(data, pos, 1)
            offset = (tag >> 5) << 8 | low
        else:
            n = (tag >> 2) + 1
            offset, pos = _little_endian(data, pos, 2 if kind == 2 else 4)
        if not 0 < offset <= len(out):
            raise _FormatError(f"snappy copy from {offset} bytes back, after {len(out)} bytes")
        source = out[len(out) - offset:len(out) - offset + n]
        out += (source * (n // len(source) + 1))[:n]  # an overlapping copy repeats its first `offset` bytes
    if len(out) != length:
        raise _FormatError(f"snappy data decompressed to {len(out)} bytes, its header says {length}")
    return bytes(out)


# ---------------------------------------------------------------------------------------------------------
# The table (.index file): read.
# ---------------------------------------------------------------------------------------------------------
def _read_handle(buf: bytes, pos: int) -> tuple[tuple[int, int], int]:
    """A block handle (offset, size) at buf[pos:] and the position after it."""
    offset, pos = _read_varint(buf, pos)
    size, pos = _read_varint(buf, pos)
    return (offset, size), pos


def _read_block(table: bytes, handle: tuple[int, int]) -> bytes:
    """The uncompressed contents of the block at `handle`, after checking its trailer's crc."""
    offset, size = handle
    end = offset + size + TRAILER_SIZE
    if end > len(table):
        raise _FormatError(f"block at bytes [{offset}, {end}) runs past the end of the file ({len(table)} "
                           "bytes): truncated")
    stored = table[offset:offset + size + 1]  # the block and its compression type byte
    if crc32c(stored) != _unmask(int.from_bytes(table[end - 4:end], "little")):
        raise _FormatError(f"crc32c mismatch in the block at byte {offset}: corrupted file")
    kind = stored[-1]
    if kind == NO_COMPRESSION:
        return stored[:-1]
    if kind == SNAPPY:
        return _snappy_decompress(stored[:-1])
    raise _FormatError(f"block at byte {offset} has compression type {kind}; expected 0 (none) or 1 (snappy)")


def _block_entries(block: bytes) -> list[tuple[bytes, bytes]]:
    """(key, value) of each entry of an uncompressed block, in order."""
    if len(block) < 4:
        raise _FormatError(f"block of {len(block)} bytes, too short for its restart count")
    n_restarts = int.from_bytes(block[-4:], "little")
    end = len(block) - 4 - 4 * n_restarts  # where the entries stop and the restart offsets start
    if end < 0:
        raise _FormatError(f"block of {len(block)} bytes cannot hold {n_restarts} restart offsets")
    restarts = set(struct.unpack(f"<{n_restarts}I", block[end:-4]))
    entries, key, pos = [], b"", 0
    while pos < end:
        at_restart = pos in restarts
        shared, pos = _read_varint(block, pos)
        non_shared, pos = _read_varint(block, pos)
        value_length, pos = _read_varint(block, pos)
        if shared > len(key) or (at_restart and shared) or pos + non_shared + value_length > end:
            raise _FormatError(f"corrupted block entry at byte {pos} of a block")
        key = key[:shared] + block[pos:pos + non_shared]
        pos += non_shared
        entries.append((key, block[pos:pos + value_length]))
        pos += value_length
    return entries


def _table_entries(table: bytes) -> list[tuple[bytes, bytes]]:
    """All (key, value) entries of a table file's bytes, in key order."""
    if len(table) < FOOTER_SIZE:
        raise _FormatError(f"{len(table)} bytes, shorter than the {FOOTER_SIZE}-byte table footer: truncated")
    footer = table[-FOOTER_SIZE:]
    if int.from_bytes(footer[-8:], "little") != TABLE_MAGIC:
        raise _FormatError("bad magic number: not a TensorFlow V2 checkpoint index (or a truncated one); V1 "
                           "checkpoints (one .ckpt file, without .index) are not supported")
    _, pos = _read_handle(footer, 0)  # the metaindex block, empty in TF's tables
    index_handle, _ = _read_handle(footer, pos)
    entries = []
    for _, handle in _block_entries(_read_block(table, index_handle)):
        entries += _block_entries(_read_block(table, _read_handle(handle, 0)[0]))
    return entries


# ---------------------------------------------------------------------------------------------------------
# The table: write (uncompressed blocks, which every reader accepts).
# ---------------------------------------------------------------------------------------------------------
def _encode_block(entries: list[tuple[bytes, bytes]], restart_interval: int) -> bytes:
    """An uncompressed block of sorted (key, value) entries, keys prefix-compressed between restart points."""
    out, restarts, previous = bytearray(), [], b""
    for i, (key, value) in enumerate(entries):
        if i % restart_interval == 0:
            restarts.append(len(out))
            shared = 0
        else:
            shared = len(os.path.commonprefix([previous, key]))
        out += _varint(shared) + _varint(len(key) - shared) + _varint(len(value)) + key[shared:] + value
        previous = key
    restarts = restarts or [0]  # an empty block still has one restart point, as LevelDB writes it
    return bytes(out) + struct.pack(f"<{len(restarts)}I", *restarts) + struct.pack("<I", len(restarts))


def _append_block(table: bytearray, block: bytes) -> bytes:
    """Append an uncompressed block and its trailer to `table`; returns the block's encoded handle."""
    handle = _varint(len(table)) + _varint(len(block))
    stored = block + bytes([NO_COMPRESSION])
    table += stored + struct.pack("<I", _mask(crc32c(stored)))
    return handle


def _build_table(entries: list[tuple[bytes, bytes]], block_size: int = BLOCK_SIZE) -> bytes:
    """Table file bytes for (key, value) entries sorted bytewise; a data block ends once it holds
    `block_size` bytes of entries."""
    groups, size = [[]], 0
    for key, value in entries:
        if size >= block_size:
            groups.append([])
            size = 0
        groups[-1].append((key, value))
        size += len(key) + len(value) + 3
    table = bytearray()
    # The index key of a block is its last key: >= all its keys, < the next block's first.
    index = [(group[-1][0], _append_block(table, _encode_block(group, RESTART_INTERVAL))) for group in groups]
    metaindex_handle = _append_block(table, _encode_block([], RESTART_INTERVAL))
    index_handle = _append_block(table, _encode_block(index, 1))
    footer = (metaindex_handle + index_handle).ljust(FOOTER_SIZE - 8, b"\0") + struct.pack("<Q", TABLE_MAGIC)
    return bytes(table + footer)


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
        length, pos = _read_varint(data, pos)
        lengths.append(length)
    lengths_u32 = np.array(lengths, dtype="<u4")
    if pos + 4 + sum(lengths) != len(data):
        raise _FormatError(f"{len(data)} bytes for {count} strings of lengths totalling {sum(lengths)}")
    # The crc covers the lengths as uint32s (not their varints), the lengths' masked crc, and the strings.
    if _unmask(int.from_bytes(data[pos:pos + 4], "little")) != crc32c(lengths_u32):
        raise _FormatError("crc32c mismatch in the string lengths: corrupted file")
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
        tail = struct.pack("<I", _mask(crc32c(lengths_u32))) + b"".join(items)
        return DT_STRING, b"".join(_varint(len(item)) for item in items) + tail, crc32c(lengths_u32.tobytes() + tail)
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
        except _FormatError as exc:
            raise TFCheckpointError(f"{data_path}: variable {name!r}: {exc}") from None
        if crc != _unmask(entry.masked_crc):
            raise TFCheckpointError(f"{data_path}: crc32c mismatch for variable {name!r} (stored "
                                    f"{_unmask(entry.masked_crc):#010x}, read {crc:#010x}): corrupted file")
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
        records = _table_entries(table)
    except _FormatError as exc:
        raise TFCheckpointError(f"{index}: {exc}") from None
    if not records or records[0][0] != b"":
        raise TFCheckpointError(f"{index}: no header entry (key ''): not a TensorFlow checkpoint index")
    try:
        num_shards, endianness = _parse_header(records[0][1])
    except _FormatError as exc:
        raise TFCheckpointError(f"{index}: header entry: {exc}") from None
    entries = []
    for key, value in records[1:]:
        name = key.decode("utf-8", errors="backslashreplace")
        try:
            entries.append((name, _parse_entry(value)))
        except _FormatError as exc:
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
        records.append((name.encode(), _encode_entry(dtype, shape, offset, len(stored), _mask(crc))))
        offset += len(stored)

    def write_data(tmp: Path) -> None:
        with open(tmp, "wb") as out:
            for _name, _shape, _dtype, stored, _crc in encoded:
                out.write(stored)

    atomic_write(_data_path(prefix, 0, 1), write_data)
    write_bytes_atomic(index, _build_table(records, block_size))  # last: an index means its data is complete
