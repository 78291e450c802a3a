"""bss.nets.tf_checkpoint and its index's table format (bss.nets.tf_table): round trips, known bytes (crc32c,
snappy, protobuf), a snappy index block, path forms, and one clear TFCheckpointError per way a checkpoint can be
unreadable.

Every file is written here into tmp_path; real TensorFlow is not needed (the module was checked against
tensorflow-cpu 2.22 outside the project: both directions, exactly equal).
"""
from __future__ import annotations

import re
import struct

import numpy as np
import pytest

import bss.nets.tf_checkpoint as tfc
import bss.nets.tf_table as tft
from bss.nets.tf_checkpoint import TFCheckpointError, checkpoint_files, crc32c, read_checkpoint, write_checkpoint


def _tensors() -> dict[str, np.ndarray]:
    """Every supported dtype, scalars, 0-size, slashes, non-ASCII, and many keys sharing long prefixes."""
    rng = np.random.default_rng(0)
    tensors = {
        "conv0/weights": rng.standard_normal((3, 3, 3, 8)).astype(np.float32),
        "conv0/BatchNorm/gamma": rng.standard_normal(8).astype(np.float32),
        "conv0/BatchNorm/moving_mean": rng.standard_normal(8).astype(np.float32),
        "conv0/BatchNorm/moving_variance": rng.random(8).astype(np.float32),
        "global_step": np.int64(150000),
        "f16": rng.standard_normal((2, 5)).astype(np.float16),
        "f64": np.array(-0.0),
        "i32": rng.integers(-2**31, 2**31 - 1, (4, 1), dtype=np.int32),
        "i64": np.array([-2**63, 2**63 - 1], dtype=np.int64),
        "u8": np.arange(256, dtype=np.uint8).reshape(16, 16),
        "i8": np.array([-128, 127], dtype=np.int8),
        "i16": np.array([[-2**15]], dtype=np.int16),
        "u16": np.array([65535], dtype=np.uint16),
        "c64": np.array([1 + 2j], dtype=np.complex64),
        "bool": np.array([True, False, True]),
        "big_endian": np.arange(5, dtype=">f4"),
        "empty": np.zeros((0, 3), np.float32),
        "empty_scalar_list": np.zeros((0,), np.int32),
        "strings": np.array([[b"abc", b""], [b"\x00\xff", b"x" * 200]], dtype=object),
        "a": np.float32(1.0),  # a key that is a prefix of the next ones
        "a/b/c/d/e/f/g/h/i/j/k/l/m/n/o/p/q/r/s/t/u/v/w/x/y/z/0/1/2/3/4/5/6/7/8/9": np.float32(2.0),
        "dépth/ünits": np.float32(3.0),
    }
    for i in range(150):
        tensors[f"resnet_v1_50/block{i % 4}/unit_{i:03d}/bottleneck_v1/conv1/weights"] = np.full(2, i, np.int32)
    return tensors


def _assert_same(got: dict[str, np.ndarray], expected: dict[str, np.ndarray]) -> None:
    assert sorted(got) == sorted(expected)
    for name, array in expected.items():
        assert got[name].shape == array.shape and got[name].dtype == array.dtype.newbyteorder("="), name
        if array.dtype == object:
            assert got[name].tolist() == array.tolist(), name
        else:
            np.testing.assert_array_equal(got[name], array, err_msg=name)


def _blocks(index: bytes) -> list[list[tuple[bytes, bytes]]]:
    """The entries of each data block of an index file."""
    footer = index[-tft.FOOTER_SIZE:]
    _, pos = tft._read_handle(footer, 0)
    index_handle, _ = tft._read_handle(footer, pos)
    handles = [tft._read_handle(value, 0)[0] for _, value in tft._block_entries(tft._read_block(index, index_handle))]
    return [tft._block_entries(tft._read_block(index, handle)) for handle in handles]


def _at(path) -> str:
    """A path as a regular expression that matches it literally."""
    return re.escape(str(path))


def _index(prefix):
    return prefix.parent / (prefix.name + ".index")


def _data(prefix):
    return prefix.parent / (prefix.name + ".data-00000-of-00001")


def _write_index(prefix, records: list[tuple[bytes, bytes]]) -> None:
    """An index file of raw (key, value) records, for entries that write_checkpoint never makes."""
    _index(prefix).write_bytes(tft.build_table(records))


# --- round trips -------------------------------------------------------------------------------------------

@pytest.mark.parametrize("block_size", [tft.BLOCK_SIZE, 64])
def test_round_trip(tmp_path, block_size):
    tensors = _tensors()
    write_checkpoint(tmp_path / "model.ckpt-150000", tensors, block_size=block_size)
    _assert_same(read_checkpoint(tmp_path / "model.ckpt-150000"), tensors)
    blocks = _blocks((tmp_path / "model.ckpt-150000.index").read_bytes())
    if block_size == 64:  # many blocks, each with a few entries
        assert len(blocks) > 20
    else:  # one block with a restart point every 16 entries
        assert len(blocks) == 1 and len(blocks[0]) == len(tensors) + 1 > 8 * tft.RESTART_INTERVAL
    keys = [key for block in blocks for key, _ in block]
    assert keys[0] == b"" and keys == sorted(keys)  # the header first, then bytewise order


def test_read_order_and_files(tmp_path):
    write_checkpoint(tmp_path / "m", {"b": np.zeros(2), "a/z": np.ones(1), "a": np.ones(3)})
    assert list(read_checkpoint(tmp_path / "m")) == ["a", "a/z", "b"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.data-00000-of-00001", "m.index"]


# --- known bytes ---------------------------------------------------------------------------------------------

def test_crc32c_known_values():
    assert crc32c(b"123456789") == 0xE3069283
    assert crc32c(b"") == 0
    # RFC 3720 (iSCSI) B.4
    assert crc32c(bytes(32)) == 0x8A9136AA
    assert crc32c(b"\xff" * 32) == 0x62A8AB43
    assert crc32c(bytes(range(32))) == 0x46DD794E
    assert crc32c(bytes(range(31, -1, -1))) == 0x113FDB5C
    # 5.1 MB, more than one vectorised piece; value from the PyPI crc32c package
    assert crc32c(bytes(range(256)) * 20000) == 0x8EE5DBFD
    assert crc32c(np.arange(3, dtype="<u4")) == crc32c(b"\0\0\0\0\1\0\0\0\2\0\0\0")
    assert tft.mask_crc(0) == 0xA282EAD8
    assert all(tft.unmask_crc(tft.mask_crc(c)) == c for c in (0, 1, 0xE3069283, 2**32 - 1))


def test_crc32c_vectorised_equals_byte_loop(monkeypatch):
    monkeypatch.setattr(tft, "SMALL_BYTES", 0)
    monkeypatch.setattr(tft, "PIECE_BYTES", 1 << 12)  # several pieces, the last one partial
    data = np.random.default_rng(1).integers(0, 256, 20000, dtype=np.uint8).tobytes()
    for n in (1, 63, 64, 65, 1000, 4096, 4097, 20000):
        assert crc32c(data[:n]) == tft._crc_loop(data[:n]), n


def test_snappy_known_bytes():
    # literal "abc", then a 1-byte-offset copy of 9 bytes from 3 back (overlapping: repeats "abc")
    assert tft._snappy_decompress(b"\x0c\x08abc\x15\x03") == b"abcabcabcabc"
    # literal of 10, a 2-byte-offset copy (5 from 10 back), a 4-byte-offset copy (3 from 3 back)
    assert tft._snappy_decompress(b"\x12\x240123456789\x12\x0a\x00\x0b\x03\x00\x00\x00") == b"012345678901234234"
    # literals whose length - 1 follows the tag in 1 byte (tag 60) and in 2 bytes (tag 61)
    assert tft._snappy_decompress(b"\x64\xf0\x63" + b"x" * 100) == b"x" * 100
    assert tft._snappy_decompress(b"\xac\x02\xf4\x2b\x01" + b"y" * 300) == b"y" * 300
    for corrupt in (b"\x05\x15\x03", b"\x0c\x08abc\x15\x03\x00", b"\x0c\x08ab", b"\x04\x08abc"):
        with pytest.raises(tft.FormatError):
            tft._snappy_decompress(corrupt)


def test_protobuf_known_bytes():
    # BundleHeaderProto {num_shards: 1, version {producer: 1}}, as TF serializes it
    assert tfc._encode_header(1) == b"\x08\x01\x1a\x02\x08\x01"
    assert tfc._parse_header(b"\x08\x03\x10\x01\x1a\x02\x08\x01") == (3, 1)
    # BundleEntryProto {dtype: DT_FLOAT, shape {dim {size: 2} dim {size: 300}}, offset: 8, size: 2400, crc32c}
    entry = tfc._encode_entry(1, (2, 300), 8, 2400, 0xDEADBEEF)
    assert entry == b"\x08\x01\x12\x09\x12\x02\x08\x02\x12\x03\x08\xac\x02\x20\x08\x28\xe0\x12\x35\xef\xbe\xad\xde"
    assert tfc._parse_entry(entry) == tfc._Entry(1, (2, 300), 0, 8, 2400, 0xDEADBEEF, False)
    with pytest.raises(tft.FormatError, match="unknown dimensions"):  # dim {size: -1}
        tfc._parse_shape(b"\x12\x0b\x08" + b"\xff" * 9 + b"\x01")


def test_snappy_compressed_block_is_read(tmp_path):
    """An index whose data block is snappy-compressed (TF's default table compression), built by hand."""
    values = np.arange(6, dtype=np.float32)
    raw = values.tobytes()
    entry = tfc._encode_entry(1, (2, 3), 0, len(raw), tft.mask_crc(crc32c(raw)))
    block = tft._encode_block([(b"", tfc._encode_header(1)), (b"layer/w", entry)], tft.RESTART_INTERVAL)
    assert len(block) <= 256
    compressed = tft.encode_varint(len(block)) + bytes([60 << 2, len(block) - 1]) + block  # one long literal
    table = bytearray()
    stored = compressed + bytes([tft.SNAPPY])
    table += stored + struct.pack("<I", tft.mask_crc(crc32c(stored)))
    metaindex = tft._append_block(table, tft._encode_block([], 1))
    handle = tft.encode_varint(0) + tft.encode_varint(len(compressed))
    index = tft._append_block(table, tft._encode_block([(b"layer/w", handle)], 1))
    table += (metaindex + index).ljust(40, b"\0") + struct.pack("<Q", tft.TABLE_MAGIC)
    (tmp_path / "m.index").write_bytes(bytes(table))
    (tmp_path / "m.data-00000-of-00001").write_bytes(raw)
    _assert_same(read_checkpoint(tmp_path / "m"), {"layer/w": values.reshape(2, 3)})


# --- path forms ----------------------------------------------------------------------------------------------

def test_path_forms(tmp_path):
    tensors = {"conv0/weights": np.ones((1, 1, 3, 2), np.float32)}
    prefix = tmp_path / "run" / "model.ckpt-150000"
    write_checkpoint(prefix, tensors)
    for path in (prefix, f"{prefix}.index", f"{prefix}.data-00000-of-00001", tmp_path / "run"):
        _assert_same(read_checkpoint(path), tensors)
    write_checkpoint(tmp_path / "run" / "model.ckpt-1", {"old": np.zeros(1)})
    with pytest.raises(TFCheckpointError, match=r"exactly one \*\.index.*model.ckpt-1.index, model.ckpt-150000"):
        read_checkpoint(tmp_path / "run")
    state = tmp_path / "run" / "checkpoint"
    state.write_text('model_checkpoint_path: "model.ckpt-150000"\nall_model_checkpoint_paths: "model.ckpt-1"\n')
    _assert_same(read_checkpoint(tmp_path / "run"), tensors)
    # as saved on the machine that trained, then copied here
    state.write_text('model_checkpoint_path: "/home/someone/train/model.ckpt-1"\n')
    _assert_same(read_checkpoint(tmp_path / "run"), {"old": np.zeros(1)})
    state.write_text("garbage\n")
    with pytest.raises(TFCheckpointError, match=f"{_at(state)}: expected a line model_checkpoint_path"):
        read_checkpoint(tmp_path / "run")


def test_checkpoint_files_are_the_index_and_its_data(tmp_path):
    prefix = tmp_path / "run" / "model.ckpt-150000"
    write_checkpoint(prefix, {"conv0/weights": np.ones((1, 1, 3, 2), np.float32)})
    (tmp_path / "run" / "model.ckpt-150000.meta").write_bytes(b"graph")  # not read, not listed
    expected = [tmp_path / "run" / f"model.ckpt-150000.{ext}" for ext in ("index", "data-00000-of-00001")]
    assert checkpoint_files(tmp_path / "run") == checkpoint_files(prefix) == expected
    with pytest.raises(TFCheckpointError, match="nope.index: no such file"):
        checkpoint_files(tmp_path / "nope")


# --- errors --------------------------------------------------------------------------------------------------

@pytest.fixture
def ckpt(tmp_path):
    """A written checkpoint's prefix; variables "a" (first in the data file) and "b"."""
    prefix = tmp_path / "model.ckpt"
    write_checkpoint(prefix, {"a": np.arange(4, dtype=np.float32), "b": np.arange(3, dtype=np.int64)})
    return prefix


def test_error_is_value_error():
    assert issubclass(TFCheckpointError, ValueError)


def test_missing_index(tmp_path):
    with pytest.raises(TFCheckpointError, match=f"{_at(tmp_path / 'nope.index')}: no such file.*V2") as info:
        read_checkpoint(tmp_path / "nope")
    assert "V1" not in str(info.value)
    (tmp_path / "model.ckpt").write_bytes(b"a V1 checkpoint")
    with pytest.raises(TFCheckpointError, match="model.ckpt.index: no such file.*V1 checkpoints"):
        read_checkpoint(tmp_path / "model.ckpt")


def test_folder_without_index(tmp_path):
    with pytest.raises(TFCheckpointError, match=f"{_at(tmp_path)}: expected .* found none"):
        read_checkpoint(tmp_path)


def test_bad_magic(ckpt):
    _index(ckpt).write_bytes(bytes(100))
    with pytest.raises(TFCheckpointError, match=f"{_at(_index(ckpt))}: bad magic number.*V1 checkpoints"):
        read_checkpoint(ckpt)


def test_truncated_index(ckpt):
    index = _index(ckpt).read_bytes()
    _index(ckpt).write_bytes(index[:10])
    with pytest.raises(TFCheckpointError, match=f"{_at(_index(ckpt))}: 10 bytes, shorter than the 48-byte"):
        read_checkpoint(ckpt)
    _index(ckpt).write_bytes(index[-tft.FOOTER_SIZE:])  # the footer alone: its blocks are gone
    with pytest.raises(TFCheckpointError, match=f"{_at(_index(ckpt))}: block at .* runs past the end.*truncated"):
        read_checkpoint(ckpt)


def test_block_crc_mismatch(ckpt):
    index = bytearray(_index(ckpt).read_bytes())
    index[3] ^= 0x01
    _index(ckpt).write_bytes(bytes(index))
    with pytest.raises(TFCheckpointError, match=f"{_at(_index(ckpt))}: crc32c mismatch in the block at byte 0"):
        read_checkpoint(ckpt)


def test_missing_data_shard(ckpt):
    _data(ckpt).unlink()
    with pytest.raises(TFCheckpointError, match=f"{_at(_data(ckpt))}: no such file; expected data shard 0 of 1"):
        read_checkpoint(ckpt)


def test_truncated_data_shard(ckpt):
    _data(ckpt).write_bytes(_data(ckpt).read_bytes()[:20])
    with pytest.raises(TFCheckpointError, match=f"{_at(_data(ckpt))}: variable 'b' needs bytes .16, 40.*truncated"):
        read_checkpoint(ckpt)


def test_data_crc_mismatch(ckpt):
    data = bytearray(_data(ckpt).read_bytes())
    data[17] ^= 0x80  # inside "b"
    _data(ckpt).write_bytes(bytes(data))
    with pytest.raises(TFCheckpointError, match=f"{_at(_data(ckpt))}: crc32c mismatch for variable 'b'"):
        read_checkpoint(ckpt)


def test_string_lengths_crc_mismatch(tmp_path):
    prefix = tmp_path / "m"
    write_checkpoint(prefix, {"names": np.array([b"ab", b"c"], dtype=object)})
    data = bytearray(_data(prefix).read_bytes())
    assert data[:2] == b"\x02\x01" and data[6:] == b"abc"  # varint lengths, their masked crc, the bytes
    data[2] ^= 0x01
    _data(prefix).write_bytes(bytes(data))
    with pytest.raises(TFCheckpointError, match=f"{_at(_data(prefix))}: variable 'names': crc32c mismatch in the "
                                                "string lengths"):
        read_checkpoint(prefix)


def _entry_records(entry: bytes, header: bytes | None = None) -> list[tuple[bytes, bytes]]:
    return [(b"", tfc._encode_header(1) if header is None else header), (b"layer/w", entry)]


def test_unsupported_dtype(ckpt):
    raw = bytes(4)  # two bfloat16 numbers
    _write_index(ckpt, _entry_records(tfc._encode_entry(14, (2,), 0, 4, tft.mask_crc(crc32c(raw)))))
    with pytest.raises(TFCheckpointError, match=f"{_at(_index(ckpt))}: variable 'layer/w' has DataType 14"):
        read_checkpoint(ckpt)


def test_sliced_variable(ckpt):
    slices = tfc._bytes_field(7, tfc._bytes_field(1, b""))  # slices {extent {}}
    _write_index(ckpt, _entry_records(tfc._encode_entry(1, (4,), 0, 16, 0) + slices))
    with pytest.raises(TFCheckpointError, match=f"{_at(_index(ckpt))}: variable 'layer/w' is partitioned"):
        read_checkpoint(ckpt)


def test_size_that_does_not_match_the_shape(ckpt):
    raw = _data(ckpt).read_bytes()[:12]
    _write_index(ckpt, _entry_records(tfc._encode_entry(1, (4,), 0, 12, tft.mask_crc(crc32c(raw)))))
    with pytest.raises(TFCheckpointError, match=f"{_at(_index(ckpt))}: variable 'layer/w' has 12 bytes .* expected 16"):
        read_checkpoint(ckpt)


def test_big_endian_bundle(ckpt):
    _write_index(ckpt, _entry_records(tfc._encode_entry(1, (), 0, 4, 0), header=b"\x08\x01\x10\x01"))
    with pytest.raises(TFCheckpointError, match=f"{_at(_index(ckpt))}: written on a big-endian machine"):
        read_checkpoint(ckpt)


def test_corrupt_entry_proto(ckpt):
    _write_index(ckpt, _entry_records(b"\x08"))  # a tag without its value
    with pytest.raises(TFCheckpointError, match=f"{_at(_index(ckpt))}: entry of variable 'layer/w': truncated varint"):
        read_checkpoint(ckpt)


@pytest.mark.parametrize("tensors,match", [
    ({"": np.zeros(1)}, "non-empty strings"),
    ({"t": np.array(["text"])}, "variable 't': dtype <U4"),
    ({"t": np.array(["text"], dtype=object)}, "variable 't': an array of strings must hold bytes"),
    ({"t": np.zeros(1, np.longdouble)}, "variable 't': dtype float128"),
])
def test_write_errors(tmp_path, tensors, match):
    with pytest.raises(TFCheckpointError, match=f"{_at(tmp_path / 'm.index')}: .*{match}"):
        write_checkpoint(tmp_path / "m", tensors)
    assert list(tmp_path.iterdir()) == []
