"""The prepared format: round trip, random access chunks, determinism, resume/atomicity, augmentation."""
from __future__ import annotations

import functools
import json
import zlib
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from bss.data import snippets
from bss.data.snippets import (PreparedSplit, Sample, SnippetDataset, SplitSource, mirror, scale_crop,
                               write_prepared)
from bss.geometry import pose_vec2mat

H, W = 16, 24
CALLS = []  # item refs loaded in this process (to see which shards a rerun reuses)
FAIL_AT = {"ref": None}


def fake_load(T, ref):
    """A tiny deterministic source: depth stored at a size that varies per item (real adapters do that)."""
    CALLS.append(ref)
    if ref == FAIL_AT["ref"]:
        raise RuntimeError("simulated crash")
    rng = np.random.default_rng(ref)
    hd, wd = (H, W) if ref % 2 == 0 else (H // 2, W // 2 + 1)
    return Sample(images=rng.integers(0, 256, (T, H, W, 3), dtype=np.uint8),
                  intrinsics=np.array([[20.0, 0, 11.5], [0, 20.0, 7.5], [0, 0, 1]], np.float32),
                  poses=np.tile(np.eye(4, dtype=np.float32), (T, 1, 1)) + ref,
                  depth=rng.uniform(0.5, 9.0, (T, hd, wd)).astype(np.float32),
                  labels=rng.integers(0, 3, (T, H, W), dtype=np.uint8))


def _splits(n_train=7, n_snip=5):
    return {"train": SplitSource("frames", list(range(n_train)), functools.partial(fake_load, 1)),
            "snippets": SplitSource("snippets", list(range(100, 100 + n_snip)), functools.partial(fake_load, 3))}


def _write(out, **kw):
    return write_prepared(out, dataset="toy", source="synthetic", classes=("a", "b", "c"), height=H, width=W,
                          splits=_splits(), shard_size=3, progress=False, **kw)


def test_round_trip_and_manifest(tmp_path):
    manifest = _write(tmp_path / "toy", workers=1)
    assert manifest["splits"]["train"] == {"kind": "frames", "count": 7, "frames": 1,
                                           "shards": ["train_000.h5", "train_001.h5", "train_002.h5"],
                                           "fields": {"poses": True, "depth": True, "labels": True}}
    assert manifest["resolution"] == [H, W] and manifest["classes"] == ["a", "b", "c"]
    data = PreparedSplit(tmp_path / "toy", "snippets")
    assert len(data) == 5
    for i in (0, 3, 4):
        got, want = data[i], fake_load(3, 100 + i)
        for field in ("images", "intrinsics", "poses", "depth", "labels"):
            np.testing.assert_array_equal(getattr(got, field), getattr(want, field))
    with h5py.File(tmp_path / "toy" / "snippets_000.h5") as f:  # one chunk per item: random access
        assert f["images"].chunks == (1, 3, H, W, 3)
        assert f["depth"].chunks[0] == 1 and f["labels"].chunks == (1, 3, H, W)
        # each item's CRC-32s, of the bytes of each field as written (depth at its own size, in its dtype)
        assert json.loads(f["checksums"].attrs["columns"]) == ["images", "intrinsics", "poses", "depth_size", "depth",
                                                                "labels"]
        want = fake_load(3, 101)
        assert f["checksums"][1].tolist() == [zlib.crc32(want.images.tobytes()), zlib.crc32(want.intrinsics.tobytes()),
                                              zlib.crc32(want.poses.tobytes()),
                                              zlib.crc32(np.array([H // 2, W // 2 + 1], np.int32).tobytes()),
                                              zlib.crc32(want.depth.tobytes()), zlib.crc32(want.labels.tobytes())]
    with pytest.raises(KeyError, match="no split 'test'"):
        PreparedSplit(tmp_path / "toy", "test")


def test_byte_identical_with_workers(tmp_path):
    _write(tmp_path / "a", workers=1)
    _write(tmp_path / "b", workers=2)
    files = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert files == sorted(p.name for p in (tmp_path / "b").iterdir())
    for name in files:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name


def test_interrupted_write_leaves_nothing_and_resumes(tmp_path):
    out = tmp_path / "toy"
    FAIL_AT["ref"] = 103  # second shard of the snippets
    CALLS.clear()
    try:
        with pytest.raises(RuntimeError, match="simulated crash"):
            _write(out, workers=1)
    finally:
        FAIL_AT["ref"] = None
    assert not out.exists()
    partial = out.with_name("toy.partial")
    assert sorted(p.name for p in partial.glob("*.h5")) == ["snippets_000.h5", "train_000.h5", "train_001.h5",
                                                            "train_002.h5"]
    CALLS.clear()
    _write(out, workers=1)
    assert not partial.exists() and (out / "manifest.json").exists()
    assert sorted(set(CALLS)) == [103, 104]  # only the unfinished shard is loaded again
    _write(tmp_path / "clean", workers=1)
    for p in out.iterdir():
        assert p.read_bytes() == (tmp_path / "clean" / p.name).read_bytes(), p.name


def test_inconsistent_items_raise(tmp_path):
    def bad(ref):
        return Sample(np.zeros((1, H, W + 1, 3), np.uint8), np.eye(3))

    with pytest.raises(ValueError, match=r"split 'x' item 0.*images must be \(T, 16, 24, 3\)"):
        write_prepared(tmp_path / "bad", dataset="t", source="s", classes=("a",), height=H, width=W,
                       splits={"x": SplitSource("frames", [0], bad)}, progress=False)


def _smooth(u, v):
    return 127.0 + 90.0 * np.sin(u / 5.0) * np.cos(v / 4.0)


def test_scale_crop_keeps_projection_consistent():
    """A pixel's viewing ray, projected with the updated K, lands on the same image content."""
    Hh, Ww = 48, 64
    u, v = np.meshgrid(np.arange(Ww, dtype=np.float64), np.arange(Hh, dtype=np.float64))
    img = np.repeat(_smooth(u, v)[None, ..., None], 3, -1).round().astype(np.uint8)
    labels = ((u // 8 + v // 8) % 3).astype(np.uint8)[None]
    K = np.array([[50.0, 0, 31.0], [0, 48.0, 24.5], [0, 0, 1]])
    s = Sample(img, K.astype(np.float32), depth=(1.0 + u / 10)[None].astype(np.float32), labels=labels)
    out = scale_crop(s, 1.3, 7, 5)
    K2 = out.intrinsics.astype(np.float64)
    # ray of every output pixel -> pixel of the input image (same camera centre, zoomed and cropped)
    pix = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K2).T @ K.T
    u1, v1 = pix[..., 0] / pix[..., 2], pix[..., 1] / pix[..., 2]
    err = np.abs(out.images[0, ..., 0].astype(np.float64) - _smooth(u1, v1))
    assert err.mean() < 1.5, err.mean()
    inside = (u1 > 1) & (u1 < Ww - 2) & (v1 > 1) & (v1 < Hh - 2)
    want = labels[0][np.round(v1[inside]).astype(int), np.round(u1[inside]).astype(int)]
    assert (out.labels[0][inside] == want).mean() > 0.97
    np.testing.assert_allclose(out.depth[0][inside], (1.0 + np.round(u1[inside]) / 10), atol=0.11)


def test_snippet_dataset_items_and_augmentation(tmp_path):
    _write(tmp_path / "toy", workers=1)
    ds = SnippetDataset(tmp_path / "toy", "snippets", augment=True, scale_max=1.3, seed=5)
    item = ds[2]
    assert item["images"].shape == (3, 3, H, W) and item["images"].dtype == torch.float32
    assert 0 <= item["images"].min() and item["images"].max() <= 1
    assert item["labels"].shape == (3, H, W) and item["labels"].dtype == torch.long
    assert item["poses"].shape == (3, 4, 4) and item["K"].shape == (3, 3)
    assert "depth" not in item  # some items store it at another size: never returned, so batches collate
    again = SnippetDataset(tmp_path / "toy", "snippets", augment=True, scale_max=1.3, seed=5)[2]
    assert torch.equal(item["images"], again["images"]) and torch.equal(item["K"], again["K"])
    ds.set_epoch(1)
    assert not torch.equal(ds[2]["K"], item["K"])
    plain = SnippetDataset(tmp_path / "toy", "snippets")[2]
    np.testing.assert_allclose(plain["K"].numpy(), fake_load(3, 102).intrinsics)
    loader = torch.utils.data.DataLoader(ds, batch_size=2, num_workers=2)
    assert next(iter(loader))["images"].shape == (2, 3, 3, H, W)


def test_mirror_is_the_snippet_of_the_mirrored_world():
    """A world point seen at pixel (u, v) in frame t is seen at (W - 1 - u, v) in the mirrored frame t, when the
    point, K and the camera-to-world poses are those of the world with x negated; left turns become right ones."""
    rng = np.random.default_rng(0)
    T = 3
    poses = pose_vec2mat(torch.from_numpy(rng.uniform(-1.0, 1.0, (T, 6)))).numpy()  # random rigid poses, float64
    K = np.array([[20.0, 0, 9.3], [0, 21.0, 7.5], [0, 0, 1]], np.float32)
    s = Sample(images=rng.integers(0, 256, (T, H, W, 3), dtype=np.uint8), intrinsics=K, poses=poses,
               depth=rng.uniform(0.5, 9.0, (T, H // 2, W // 2)).astype(np.float32),
               labels=rng.integers(0, 3, (T, H, W), dtype=np.uint8))
    m = mirror(s)
    assert np.array_equal(m.images[:, 3, W - 1 - 5], s.images[:, 3, 5])
    assert np.array_equal(m.labels[:, 2, W - 1 - 7], s.labels[:, 2, 7])
    assert np.array_equal(m.depth[:, 1, W // 2 - 1 - 4], s.depth[:, 1, 4])
    assert m.images.flags.c_contiguous and m.labels.flags.c_contiguous
    np.testing.assert_allclose(m.intrinsics[0, 2], W - 1 - 9.3, rtol=1e-6)
    np.testing.assert_allclose(np.linalg.det(m.poses[:, :3, :3]), 1.0, atol=1e-12)
    flip = np.diag([-1.0, 1, 1, 1])
    for t in range(T):
        point = np.append(poses[t, :3, :3] @ np.array([0.3, -0.2, 4.0]) + poses[t, :3, 3], 1.0)

        def pixel(pose, k, x):
            cam = (np.linalg.inv(pose) @ x)[:3]
            uvw = k @ cam
            return uvw[:2] / uvw[2]

        u, v = pixel(poses[t], K.astype(np.float64), point)
        u2, v2 = pixel(m.poses[t], m.intrinsics.astype(np.float64), flip @ point)
        np.testing.assert_allclose([u2, v2], [W - 1 - u, v], atol=1e-4)
    # a yaw about the camera's y axis between frames changes sign in the mirror
    yaw = lambda p: np.arctan2((np.linalg.inv(p[0]) @ p[1])[0, 2], (np.linalg.inv(p[0]) @ p[1])[2, 2])
    np.testing.assert_allclose(yaw(m.poses), -yaw(poses), atol=1e-9)


def test_snippet_dataset_flip_mirrors_after_the_same_crop(tmp_path):
    _write(tmp_path / "toy", workers=1)
    plain = SnippetDataset(tmp_path / "toy", "snippets", augment=True, scale_max=1.3, seed=5)
    always = SnippetDataset(tmp_path / "toy", "snippets", augment=True, scale_max=1.3, seed=5, flip=1.0)
    for i in range(len(plain)):
        a, b = plain[i], always[i]
        assert torch.equal(b["images"], a["images"].flip(-1)) and torch.equal(b["labels"], a["labels"].flip(-1))
        assert torch.isclose(b["K"][0, 2], W - 1 - a["K"][0, 2]) and torch.equal(b["K"][1], a["K"][1])
    half = SnippetDataset(tmp_path / "toy", "snippets", augment=True, scale_max=1.3, seed=5, flip=0.5)
    flipped = [not torch.equal(half[i]["images"], plain[i]["images"]) for i in range(len(plain))]
    assert 0 < sum(flipped) < len(plain), flipped  # seed 5 mirrors some of the 5 snippets, not all
    with pytest.raises(ValueError, match="flip is a probability"):
        SnippetDataset(tmp_path / "toy", "snippets", flip=1.5)


def test_depth_returned_when_stored_at_image_size(tmp_path):
    even = {"train": SplitSource("frames", [0, 2, 4], functools.partial(fake_load, 1))}
    write_prepared(tmp_path / "even", dataset="toy", source="synthetic", classes=("a",), height=H, width=W,
                   splits=even, progress=False)
    item = SnippetDataset(tmp_path / "even", "train", augment=True)[1]
    assert item["depth"].shape == (1, 1, H, W) and (item["depth"] > 0).all()


def test_read_manifest_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a prepared dataset"):
        snippets.read_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text('{"format_version": 0}')
    with pytest.raises(ValueError, match="format_version 0"):
        snippets.read_manifest(Path(tmp_path))


def smooth_load(ref):
    """A 3-frame item whose images are smooth (as photographs are, where JPEG's error is small) plus mild noise."""
    rng = np.random.default_rng(ref)
    v, u = np.mgrid[0:H, 0:W].astype(np.float32)
    base = np.stack([u * 7, v * 11, (u + v) * 4], -1) + 40
    images = np.stack([np.clip(base + t * 3 + rng.normal(0, 2, base.shape), 0, 255) for t in range(3)])
    return Sample(images=images.astype(np.uint8), intrinsics=np.eye(3, dtype=np.float32), poses=None,
                  depth=rng.uniform(0.5, 80.0, (3, H, W)).astype(np.float32),
                  labels=rng.integers(0, 3, (3, H, W), dtype=np.uint8))


@pytest.mark.parametrize("storage", ["png", "jpeg"])
def test_each_storage_reads_back_within_its_bounds_and_records_itself(tmp_path, storage):
    splits = {"snippets": SplitSource("snippets", [0, 1], smooth_load),
              "train": SplitSource("frames", list(range(4)), functools.partial(fake_load, 1))}
    manifest = write_prepared(tmp_path / storage, dataset="toy", source="synthetic", classes=("a", "b", "c"),
                              height=H, width=W, splits=splits, progress=False, workers=1, storage=storage)
    assert manifest["storage"] == {"name": storage, **snippets.STORAGE[storage]}
    with h5py.File(tmp_path / storage / "snippets_000.h5") as f:
        assert f.attrs["storage"] == storage and h5py.check_vlen_dtype(f["images"].dtype) == np.uint8
        assert h5py.check_vlen_dtype(f["labels"].dtype) == np.uint8  # PNG labels in both
        assert f["depth"].dtype == (np.float16 if storage == "jpeg" else np.float32) and f["depth"].shuffle
    for split, load in (("snippets", smooth_load), ("train", functools.partial(fake_load, 1))):
        data = PreparedSplit(tmp_path / storage, split)
        for i in range(len(data)):
            got, want = data[i], load(i)
            np.testing.assert_array_equal(got.labels, want.labels)
            assert got.depth.dtype == np.float32 and got.images.dtype == np.uint8
            if storage == "png":  # lossless: bit for bit
                np.testing.assert_array_equal(got.images, want.images)
                np.testing.assert_array_equal(got.depth, want.depth)
            else:  # float16 depth: half a step, 2^-11 relative; JPEG q95 on smooth images: above 38 dB
                assert np.abs(got.depth / want.depth - 1).max() <= 2.0 ** -11
                if split == "snippets":
                    mse = np.mean((got.images.astype(np.float64) - want.images) ** 2)
                    assert 10 * np.log10(255.0 ** 2 / mse) > 38


def test_an_unknown_storage_or_a_folder_of_format_1_or_2_is_refused(tmp_path):
    with pytest.raises(ValueError, match=r"storage: expected one of \['raw', 'png', 'jpeg'\], got 'tiff'"):
        _write(tmp_path / "toy", storage="tiff")
    _write(tmp_path / "toy", workers=1)
    manifest = json.loads((tmp_path / "toy" / "manifest.json").read_text())
    for version in (1, 2):  # shards without checksums: prepared again, not read unchecked
        (tmp_path / "toy" / "manifest.json").write_text(json.dumps({**manifest, "format_version": version}))
        with pytest.raises(ValueError, match=rf"format_version {version}, expected 3 \(format 1 and 2 shards hold no "
                                             r"checksums\); prepare the dataset again \(dvc repro -f prepare_toy\)"):
            PreparedSplit(tmp_path / "toy", "train")
