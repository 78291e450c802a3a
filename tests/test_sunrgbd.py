"""SUN RGB-D adapter: toolbox metadata (.mat), 37-class labels from the HDF5 SUNRGBD2Dseg.mat, depth decoding."""
from __future__ import annotations

import pickle

import h5py
import numpy as np
import pytest
import scipy.io

from bss.config import ConfigError, DatasetConfig
from bss.data import sunrgbd
from bss.data.realio import DatasetError
from bss.data.snippets import PreparedSplit, write_prepared
from fixtures_real import SUN_FRAMES, write_sunrgbd

H, W = 12, 16  # half the 24x32 kv1/realsense frames (nearest picks rows/cols 2r, 2c)


@pytest.fixture(scope="module")
def sun_root(tmp_path_factory):
    return write_sunrgbd(tmp_path_factory.mktemp("sunrgbd"))


def config(root, splits, **options) -> DatasetConfig:
    return DatasetConfig(source="sunrgbd", root=str(root), height=H, width=W, seed=0, splits=splits, options=options)


def test_depth_decoding_by_hand():
    # 1500 mm is stored as 1500 << 3 = 12000; 9000 mm as (9000 << 3) mod 2^16 | 9000 >> 13 = 6464 | 1 = 6465
    raw = np.array([[12000, 6465, 0]], dtype=np.uint16)
    np.testing.assert_allclose(sunrgbd.decode_depth(raw), [[1.5, 9.0, 0.0]])


def test_train_and_test_frames_from_the_toolbox_split(sun_root):
    classes, splits = sunrgbd.sunrgbd_splits("sun", config(sun_root, {"train": 5285, "test": 5050}))
    assert len(classes) == 37
    assert [r[0] for r in splits["train"].items] == [0, 2] and [r[0] for r in splits["test"].items] == [1]
    assert splits["train"].items[0][1] == f"{SUN_FRAMES[0][0]}/image/NYU0001.jpg"  # re-rooted from the server path


def test_frame_labels_depth_intrinsics(sun_root):
    _, splits = sunrgbd.sunrgbd_splits("sun", config(sun_root, {"train": 10}))
    sample = pickle.loads(pickle.dumps(splits["train"].load))(splits["train"].items[0])
    assert sample.images.shape == (1, H, W, 3) and int(sample.images[0, 5, 5, 0]) == 60
    # intrinsics.txt halved: f / 2, (c + 0.5) / 2 - 0.5
    np.testing.assert_allclose(sample.intrinsics, [[15, 0, 7.75], [0, 15.5, 5.75], [0, 0, 1]])
    expected = np.zeros((H, W), np.uint8)  # wall (1) -> 0
    expected[:, 8:] = 1  # floor (2) -> 1
    expected[0] = 255  # 0 unlabeled -> void
    expected[10:, :2] = 36  # bag (37) -> 36
    np.testing.assert_array_equal(sample.labels, expected[None])
    depth = np.full((H, W), 1.5, np.float32)
    depth[:, 8:] = 3.25
    depth[0, 0] = 0.0
    np.testing.assert_allclose(sample.depth, depth[None], rtol=1e-6)
    assert sample.poses is None


def test_test_frame_of_another_size(sun_root):
    _, splits = sunrgbd.sunrgbd_splits("sun", config(sun_root, {"test": 10}))
    sample = splits["test"].load(splits["test"].items[0])
    assert sample.labels.shape == (1, H, W) and set(np.unique(sample.labels)) <= {0, 1, 21, 255}  # ceiling 22 -> 21
    assert set(np.unique(sample.depth)) <= {0.0, 1.5, 3.25}
    np.testing.assert_allclose(sample.intrinsics[0], [30 * 0.4, 0, 16.5 * 0.4 - 0.5])  # 40 -> 16 columns


def test_errors_name_the_file_and_key(sun_root, tmp_path):
    with pytest.raises(ConfigError, match=r"options\.seg.*valid options are \['meta_mat', 'seg_mat', 'split_mat'\]"):
        sunrgbd.sunrgbd_splits("sun", config(sun_root, {"train": 1}, seg="x.mat"))
    with pytest.raises(ConfigError, match=r"splits\.snippets"):
        sunrgbd.sunrgbd_splits("sun", config(sun_root, {"snippets": 1}))
    with pytest.raises(DatasetError, match=r"missing\.mat: file not found"):
        sunrgbd.sunrgbd_splits("sun", config(sun_root, {"train": 1}, seg_mat=str(tmp_path / "missing.mat")))
    short = tmp_path / "short.mat"
    with h5py.File(short, "w") as f:
        f.create_group("SUNRGBD2Dseg").create_dataset("seglabel", (1, 1), dtype=h5py.ref_dtype)
    with pytest.raises(DatasetError, match=r"short\.mat: 1 label maps but .*SUNRGBDMeta\.mat lists 3 frames"):
        sunrgbd.sunrgbd_splits("sun", config(sun_root, {"train": 1}, seg_mat=str(short)))
    with pytest.raises(DatasetError, match="nowhere"):
        sunrgbd.sunrgbd_splits("sun", config(tmp_path / "nowhere", {"train": 1}))
    other = tmp_path / "allsplit.mat"  # a split list of folders that SUNRGBDMeta does not have
    scipy.io.savemat(str(other), {"alltrain": np.array(["SUNRGBD/kv1/elsewhere"], dtype=object)[None],
                                  "alltest": np.array(["SUNRGBD/kv1/elsewhere"], dtype=object)[None]})
    with pytest.raises(DatasetError, match=r"allsplit\.mat: no frame folder of alltrain matches a frame of SUNRGBDMeta"):
        sunrgbd.sunrgbd_splits("sun", config(sun_root, {"train": 1}, split_mat=str(other)))


def test_prepare_through_write_prepared(sun_root, tmp_path):
    classes, splits = sunrgbd.sunrgbd_splits("sun", config(sun_root, {"train": 9, "test": 9}))
    out = tmp_path / "prepared" / "sun"
    manifest = write_prepared(out, dataset="sun", source="sunrgbd", classes=classes, height=H, width=W,
                              splits=splits, workers=2, shard_size=1, progress=False)
    assert manifest["classes"][36] == "bag" and len(PreparedSplit(out, "train")) == 2
    item = PreparedSplit(out, "train")[1]
    assert item.labels[0, 11, 0] == 36 and item.depth[0, 3, 12] == pytest.approx(3.25)
