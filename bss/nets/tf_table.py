"""The LevelDB table ("SSTable") format of TensorFlow's checkpoint .index files, with numpy only: blocks,
their snappy compression, and the masked CRC-32C that guards them (bss.nets.tf_checkpoint reads and writes the
tensor bundles whose index is such a table).

`read_table(bytes)` gives a table file's (key, value) entries in key order; `build_table(entries)` writes one
(uncompressed blocks, which every reader accepts); `crc32c`, `mask_crc` and `unmask_crc` are TF's crc32c::Value,
Mask and Unmask; `read_varint` and `encode_varint` the base-128 varints of both LevelDB and protobuf. Malformed
bytes raise FormatError, which the caller turns into an error naming the file.

Table file (tensorflow/core/lib/io/{format,block_builder,table_builder}.cc, LevelDB's doc/table_format.md):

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

Masked crc (TF's crc32c::Mask, in the block trailers and in the bundle's entries): rotate the CRC-32C right by 15
bits and add 0xa282ead8 (mod 2**32).
"""
from __future__ import annotations

import functools
import os
import struct

import numpy as np

TABLE_MAGIC = 0xDB4775248B80FB57
FOOTER_SIZE = 48  # two block handles padded to 40 bytes, then the magic number
TRAILER_SIZE = 5  # compression type byte + masked crc32c
NO_COMPRESSION, SNAPPY = 0, 1
BLOCK_SIZE = 262144  # TF's table::Options: bytes of entries per data block before a new one starts
RESTART_INTERVAL = 16
MASK_DELTA = 0xA282EAD8


class FormatError(Exception):
    """Malformed bytes; the caller adds the file (and the variable) to the message."""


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


def mask_crc(crc: int) -> int:
    """TF's crc32c::Mask: stored crcs are masked, since a crc of bytes that embed crcs is weak."""
    return ((((crc >> 15) | (crc << 17)) & 0xFFFFFFFF) + MASK_DELTA) & 0xFFFFFFFF


def unmask_crc(masked: int) -> int:
    """The crc that mask_crc(crc) stored."""
    rotated = (masked - MASK_DELTA) & 0xFFFFFFFF
    return ((rotated >> 17) | (rotated << 15)) & 0xFFFFFFFF


# ---------------------------------------------------------------------------------------------------------
# Varints: unsigned base-128, low 7 bits first, the high bit set on every byte but the last.
# ---------------------------------------------------------------------------------------------------------
def read_varint(buf: bytes, pos: int) -> tuple[int, int]:
    """The unsigned base-128 varint at buf[pos:] and the position after it."""
    value, shift = 0, 0
    while True:
        if pos >= len(buf):
            raise FormatError("truncated varint")
        byte = buf[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        if byte < 0x80:
            return value, pos
        shift += 7
        if shift >= 70:
            raise FormatError("varint longer than 10 bytes")


def encode_varint(value: int) -> bytes:
    """`value` (>= 0) as an unsigned base-128 varint."""
    out = bytearray()
    while value >= 0x80:
        out.append(value & 0x7F | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


# ---------------------------------------------------------------------------------------------------------
# Snappy decompression (google/snappy's format_description.txt): varint uncompressed length, then elements.
# The low 2 bits of an element's tag byte: 0 literal (length - 1 in the upper 6 bits, or, for 60-63, in the
# next 1-4 bytes LE), 1 copy with length 4 + bits 2-4 and offset bits 5-7 << 8 | next byte, 2 and 3 copy with
# length (upper 6 bits) + 1 and a 2- or 4-byte LE offset. A copy repeats bytes from `offset` back in the
# output, and may overlap what it writes (offset < length repeats a pattern).
# ---------------------------------------------------------------------------------------------------------
def _little_endian(data: bytes, pos: int, width: int) -> tuple[int, int]:
    if pos + width > len(data):
        raise FormatError("truncated snappy data")
    return int.from_bytes(data[pos:pos + width], "little"), pos + width


def _snappy_decompress(data: bytes) -> bytes:
    """The bytes that the snappy-compressed `data` stands for."""
    length, pos = read_varint(data, 0)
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
                raise FormatError("truncated snappy literal")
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
            raise FormatError(f"snappy copy from {offset} bytes back, after {len(out)} bytes")
        source = out[len(out) - offset:len(out) - offset + n]
        out += (source * (n // len(source) + 1))[:n]  # an overlapping copy repeats its first `offset` bytes
    if len(out) != length:
        raise FormatError(f"snappy data decompressed to {len(out)} bytes, its header says {length}")
    return bytes(out)


# ---------------------------------------------------------------------------------------------------------
# The table (.index file): read.
# ---------------------------------------------------------------------------------------------------------
def _read_handle(buf: bytes, pos: int) -> tuple[tuple[int, int], int]:
    """A block handle (offset, size) at buf[pos:] and the position after it."""
    offset, pos = read_varint(buf, pos)
    size, pos = read_varint(buf, pos)
    return (offset, size), pos


def _read_block(table: bytes, handle: tuple[int, int]) -> bytes:
    """The uncompressed contents of the block at `handle`, after checking its trailer's crc."""
    offset, size = handle
    end = offset + size + TRAILER_SIZE
    if end > len(table):
        raise FormatError(f"block at bytes [{offset}, {end}) runs past the end of the file ({len(table)} "
                           "bytes): truncated")
    stored = table[offset:offset + size + 1]  # the block and its compression type byte
    if crc32c(stored) != unmask_crc(int.from_bytes(table[end - 4:end], "little")):
        raise FormatError(f"crc32c mismatch in the block at byte {offset}: corrupted file")
    kind = stored[-1]
    if kind == NO_COMPRESSION:
        return stored[:-1]
    if kind == SNAPPY:
        return _snappy_decompress(stored[:-1])
    raise FormatError(f"block at byte {offset} has compression type {kind}; expected 0 (none) or 1 (snappy)")


def _block_entries(block: bytes) -> list[tuple[bytes, bytes]]:
    """(key, value) of each entry of an uncompressed block, in order."""
    if len(block) < 4:
        raise FormatError(f"block of {len(block)} bytes, too short for its restart count")
    n_restarts = int.from_bytes(block[-4:], "little")
    end = len(block) - 4 - 4 * n_restarts  # where the entries stop and the restart offsets start
    if end < 0:
        raise FormatError(f"block of {len(block)} bytes cannot hold {n_restarts} restart offsets")
    restarts = set(struct.unpack(f"<{n_restarts}I", block[end:-4]))
    entries, key, pos = [], b"", 0
    while pos < end:
        at_restart = pos in restarts
        shared, pos = read_varint(block, pos)
        non_shared, pos = read_varint(block, pos)
        value_length, pos = read_varint(block, pos)
        if shared > len(key) or (at_restart and shared) or pos + non_shared + value_length > end:
            raise FormatError(f"corrupted block entry at byte {pos} of a block")
        key = key[:shared] + block[pos:pos + non_shared]
        pos += non_shared
        entries.append((key, block[pos:pos + value_length]))
        pos += value_length
    return entries


def read_table(table: bytes) -> list[tuple[bytes, bytes]]:
    """All (key, value) entries of a table file's bytes, in key order."""
    if len(table) < FOOTER_SIZE:
        raise FormatError(f"{len(table)} bytes, shorter than the {FOOTER_SIZE}-byte table footer: truncated")
    footer = table[-FOOTER_SIZE:]
    if int.from_bytes(footer[-8:], "little") != TABLE_MAGIC:
        raise FormatError("bad magic number: not a TensorFlow V2 checkpoint index (or a truncated one); V1 "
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
        out += (encode_varint(shared) + encode_varint(len(key) - shared) + encode_varint(len(value)) + key[shared:]
                + value)
        previous = key
    restarts = restarts or [0]  # an empty block still has one restart point, as LevelDB writes it
    return bytes(out) + struct.pack(f"<{len(restarts)}I", *restarts) + struct.pack("<I", len(restarts))


def _append_block(table: bytearray, block: bytes) -> bytes:
    """Append an uncompressed block and its trailer to `table`; returns the block's encoded handle."""
    handle = encode_varint(len(table)) + encode_varint(len(block))
    stored = block + bytes([NO_COMPRESSION])
    table += stored + struct.pack("<I", mask_crc(crc32c(stored)))
    return handle


def build_table(entries: list[tuple[bytes, bytes]], block_size: int = BLOCK_SIZE) -> bytes:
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

