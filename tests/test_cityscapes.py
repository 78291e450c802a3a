"""Cityscapes adapter: gtFine frames (11 classes, hood crop, disparity depth) and sequence snippets."""
from __future__ import annotations

import json
import pickle
import shutil

import numpy as np
import pytest

from bss.config import ConfigError, DatasetConfig
from bss.data import cityscapes
from bss.data.realio import DatasetError
from bss.data.snippets import PreparedSplit, write_prepared
from fixtures_real import (CS_CAMERA, CS_CLIP_AFTER, CS_CLIP_BEFORE, CS_SIZE, cs_frame_value, flat_rgb,
                           write_cityscapes, write_png)

H, W = 15, 32  # the 40x64 fixture keeps its top 30 rows (75%), then halves: nearest picks rows/cols 2r + 1, 2c + 1


@pytest.fixture(scope="module")
def cs_root(tmp_path_factory):
    return write_cityscapes(tmp_path_factory.mktemp("cityscapes"))


def config(root, splits, **options) -> DatasetConfig:
    return DatasetConfig(source="cityscapes", root=str(root), height=H, width=W, seed=0, splits=splits,
                         options=options)


def test_labeled_frames_crop_the_hood_and_rescale_intrinsics_once(cs_root):
    classes, splits = cityscapes.cityscapes_splits("cs", config(cs_root, {"train": 10, "test": 10}))
    assert len(classes) == 11
    assert splits["train"].items == [("train", "aachen", "aachen_000000_000019"),
                                     ("train", "bochum", "bochum_000000_000313")]
    assert splits["test"].items == [("val", "frankfurt", "frankfurt_000000_000294")]
    sample = splits["train"].load(splits["train"].items[0])
    assert sample.images.shape == (1, H, W, 3) and int(sample.images[0, 5, 5, 0]) == cs_frame_value("aachen", 19)
    # fx 80, fy 82, u0 31.5, v0 19.5; the top crop keeps them, the resize halves both axes (30 -> 15, 64 -> 32):
    # f / 2, (c + 0.5) / 2 - 0.5; vid2depth would have scaled fy by the crop as well (41 * 0.75)
    np.testing.assert_allclose(sample.intrinsics, [[40, 0, 15.5], [0, 41, 9.5], [0, 0, 1]])


def test_labels_map_ids_to_the_11_classes(cs_root):
    _, splits = cityscapes.cityscapes_splits("cs", config(cs_root, {"train": 10}))
    labels = splits["train"].load(splits["train"].items[0]).labels
    expected = np.zeros((H, W), np.uint8)  # sky 23 -> 0 in the top half (rows 0..19 -> 0..9)
    expected[0:2, 30:] = 255  # id 4 (static) is void
    expected[10:] = 2  # road 7 -> 2
    expected[10:, 0:8] = 7  # car 26 and truck 27 -> car; the ego vehicle (rows 30+) is cropped away
    np.testing.assert_array_equal(labels, expected[None])


def test_depth_from_disparity(cs_root):
    _, splits = cityscapes.cityscapes_splits("cs", config(cs_root, {"train": 10}))
    depth = splits["train"].load(splits["train"].items[0]).depth
    expected = np.full((H, W), 0.2 * 80 / 4, np.float32)  # baseline * fx / ((p - 1) / 256), d = 4 px
    expected[:, 16:] = 0.2 * 80 / 8  # d = 8 px
    expected[0] = 0.0  # p = 0: no measurement
    np.testing.assert_allclose(depth, expected[None], rtol=1e-6)


def test_no_disparity_folder_means_no_depth(tmp_path):
    root = write_cityscapes(tmp_path / "cs", disparity=False)
    _, splits = cityscapes.cityscapes_splits("cs", config(root, {"test": 1}))
    assert splits["test"].load(splits["test"].items[0]).depth is None


@pytest.mark.parametrize("skip", [1, 2])
def test_snippets_around_the_labeled_frame(cs_root, skip):
    _, splits = cityscapes.cityscapes_splits("cs", config(cs_root, {"snippets": 10}, snippet_skip=skip))
    source = splits["snippets"]
    assert source.kind == "snippets"
    assert [(r[2], r[3]) for r in source.items] == [("aachen_000000_000019", (19 - skip, 19, 19 + skip)),
                                                    ("bochum_000000_000313", (313 - skip, 313, 313 + skip))]
    sample = source.load(source.items[1])
    assert sample.images.shape == (3, H, W, 3)
    assert [int(sample.images[t, 0, 0, 2]) for t in range(3)] == [cs_frame_value("bochum", f)
                                                                  for f in (313 - skip, 313, 313 + skip)]
    np.testing.assert_allclose(sample.intrinsics, [[40, 0, 15.5], [0, 41, 9.5], [0, 0, 1]])
    assert pickle.loads(pickle.dumps(source.load))(source.items[0]).images.shape == (3, H, W, 3)


def test_every_frame_snippets_as_vid2depth(cs_root, tmp_path):
    """Every frame of each 30-frame clip whose neighbours 2 frames away exist is a target: 26 per clip."""
    root = shutil.copytree(cs_root, tmp_path / "cs")
    stray = root / "leftImg8bit_sequence" / "train" / "aachen"
    for frame in range(3):  # a sequence with no gtFine frame (so no camera file): left out
        shutil.copy(stray / "aachen_000000_000019_leftImg8bit.png", stray / f"aachen_000099_{frame:06d}_leftImg8bit.png")
    _, splits = cityscapes.cityscapes_splits("cs", config(root, {"snippets": 100}, snippet_skip=2,
                                                          snippet_targets="every_frame"))
    items = splits["snippets"].items
    first, last = 19 - CS_CLIP_BEFORE, 19 + CS_CLIP_AFTER
    aachen = [(t - 2, t, t + 2) for t in range(first + 2, last - 1)]
    bochum = [(t - 2, t, t + 2) for t in range(313 - CS_CLIP_BEFORE + 2, 313 + CS_CLIP_AFTER - 1)]  # 294..323
    assert len(aachen) == len(bochum) == 26
    assert [r[3] for r in items] == aachen + bochum
    assert {r[2] for r in items[:26]} == {"aachen_000000_000019"} and items[26][:3] == ("train", "bochum",
                                                                                       "bochum_000000_000313")
    sample = splits["snippets"].load(items[0])
    assert [int(sample.images[t, 0, 0, 2]) for t in range(3)] == [cs_frame_value("aachen", f) for f in (0, 2, 4)]
    with pytest.raises(ConfigError, match=r"options\.snippet_targets: expected one of \['labeled', 'every_frame'\]"):
        cityscapes.cityscapes_splits("cs", config(root, {"snippets": 1}, snippet_targets="all"))


def test_option_and_layout_errors(cs_root, tmp_path):
    with pytest.raises(ConfigError, match=r"options\.crop.*valid options are \['keep_top', 'snippet_skip', 'snippet_targets'\]"):
        cityscapes.cityscapes_splits("cs", config(cs_root, {"train": 1}, crop=0.5))
    with pytest.raises(ConfigError, match=r"options\.keep_top"):
        cityscapes.cityscapes_splits("cs", config(cs_root, {"train": 1}, keep_top=1.5))
    with pytest.raises(DatasetError, match="missing_root"):
        cityscapes.cityscapes_splits("cs", config(tmp_path / "missing_root", {"train": 1}))
    with pytest.raises(DatasetError, match=r"gtFine/train.*folder not found"):
        cityscapes.cityscapes_splits("cs", config(tmp_path, {"train": 1}))
    (tmp_path / "gtFine" / "train" / "aachen").mkdir(parents=True)  # a city with no label files
    with pytest.raises(DatasetError, match=r"gtFine/train: no <city>/\*_gtFine_labelIds\.png files"):
        cityscapes.cityscapes_splits("cs", config(tmp_path, {"train": 1}))


def test_broken_camera_json_and_label_png_name_the_file(cs_root, tmp_path):
    root = shutil.copytree(cs_root, tmp_path / "cs")
    _, splits = cityscapes.cityscapes_splits("cs", config(root, {"train": 10}))
    camera = root / "camera" / "train" / "aachen" / "aachen_000000_000019_camera.json"
    camera.write_text(json.dumps({"intrinsic": {"fx": 1.0}, "extrinsic": CS_CAMERA["extrinsic"]}))
    with pytest.raises(DatasetError, match=r"aachen_000000_000019_camera\.json: expected JSON"):
        splits["train"].load(splits["train"].items[0])
    label = root / "gtFine" / "train" / "bochum" / "bochum_000000_000313_gtFine_labelIds.png"
    label.write_bytes(b"not a png")
    with pytest.raises(DatasetError, match=r"bochum_000000_000313_gtFine_labelIds\.png: cannot decode"):
        splits["train"].load(splits["train"].items[1])


def test_the_camera_files_tell_which_image_size_is_right(cs_root, tmp_path):
    """Every image at half size: refused while the camera files are the released ones (principal point (31.5,
    19.5), the middle of 64x40, outside that of 32x20), accepted once they are scaled with the images, giving the
    intrinsics of the released tree (f / 2, (c + 0.5) / 2 - 0.5 at 32x20; the output size then needs no resize)."""
    root = shutil.copytree(cs_root, tmp_path / "cs")
    for image in (root / "leftImg8bit").glob("*/*/*.png"):
        write_png(image, flat_rgb(CS_SIZE[0] // 2, CS_SIZE[1] // 2, 90))
    _, splits = cityscapes.cityscapes_splits("cs", config(root, {"train": 1, "test": 1}))
    first = root / "leftImg8bit" / "train" / "aachen" / "aachen_000000_000019_leftImg8bit.png"
    camera = root / "camera" / "train" / "aachen" / "aachen_000000_000019_camera.json"
    with pytest.raises(DatasetError, match=rf"{first} is 32x20, but its camera file {camera} puts the principal "
                                           r"point at \(31\.5, 19\.5\), outside the middle of that image; .*frankfurt"
                                           r".* 32x20.*released 2048x1024"):
        splits["test"].load(splits["test"].items[0])
    for camera in (root / "camera").glob("*/*/*.json"):
        camera.write_text(json.dumps({**CS_CAMERA, "intrinsic": {"fx": 40.0, "fy": 41.0, "u0": 15.5, "v0": 9.5}}))
    root = shutil.copytree(root, tmp_path / "scaled")  # another root: reference_size is cached per root
    _, splits = cityscapes.cityscapes_splits("cs", config(root, {"train": 1, "test": 1}))
    for name in ("train", "test"):
        sample = splits[name].load(splits[name].items[0])
        np.testing.assert_allclose(sample.intrinsics, [[40, 0, 15.5], [0, 41, 9.5], [0, 0, 1]])


def test_prepare_through_write_prepared(cs_root, tmp_path):
    classes, splits = cityscapes.cityscapes_splits("cs", config(cs_root, {"train": 2, "snippets": 2, "test": 1}))
    out = tmp_path / "prepared" / "cs"
    manifest = write_prepared(out, dataset="cs", source="cityscapes", classes=classes, height=H, width=W,
                              splits=splits, workers=2, shard_size=1, progress=False)
    assert {k: v["count"] for k, v in manifest["splits"].items()} == {"train": 2, "snippets": 2, "test": 1}
    item = PreparedSplit(out, "train")[1]
    assert item.labels[0, 12, 0] == 7 and item.depth[0, 5, 20] == pytest.approx(2.0)
    assert [int(v) for v in PreparedSplit(out, "snippets")[0].images[:, 0, 0, 0]] == [cs_frame_value("aachen", f)
                                                                                       for f in (18, 19, 20)]
