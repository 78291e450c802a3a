"""Source `video` (bss.data.video): a video that the test writes with OpenCV's VideoWriter from 24 consecutive
frames of the rendered k world (KITTI's drive 09 at 10 Hz, 96x32, through the world's camera), prepared and
compared with the rendered frames; the geometry by hand-computed values; the calibration parsers; the time
split; static snippets; labels and depth; every bad input, each one error and nothing written."""
from __future__ import annotations

import functools
import json
import zlib

import cv2
import numpy as np
import pytest

from bss.config import ConfigError, DatasetConfig
from bss.data import synthetic
from bss.data.snippets import PreparedSplit, write_prepared
from bss.data.sources import SOURCES
from bss.data.video import decode, motion, timesplit
from bss.data.video.calibration import Geometry, read_calibration
from bss.report.figures import contact_sheet
from stages.prepare import prepare
from tests.conftest import write_params

H, W, FRAMES, FIRST = 32, 96, 24, 100  # frames FIRST.. of drive 09, where the car drives at ~1 m a frame
MJPG_LIMIT = 8.0  # grey levels: MJPG's mean abs error on these noisy 96x32 frames is 5.9 (snippets 5.8-6.1; 4:2:0
# chroma), a snippet one frame off 16.5


@functools.lru_cache(maxsize=1)
def rendered() -> tuple[np.ndarray, np.ndarray]:
    """(FRAMES, H, W, 3) uint8 RGB consecutive frames of the k world and their (3, 3) intrinsics."""
    spec = synthetic.WorldSpec("k", 12, H, W, camera=True)
    items = [synthetic.render_item(spec, ("odom_09", "sequence", FIRST + i)) for i in range(FRAMES)]
    return np.concatenate([s.images for s in items]), items[0].intrinsics


def write_video(path, frames: np.ndarray, fourcc: str = "MJPG") -> str:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 10, (frames.shape[2], frames.shape[1]))
    assert writer.isOpened()
    for frame in frames:
        writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    writer.release()
    return str(path)


def write_frames(folder, frames: np.ndarray, names=None) -> str:
    folder.mkdir(parents=True, exist_ok=True)
    for i, frame in enumerate(frames):
        cv2.imwrite(str(folder / (names[i] if names else f"f{i}.png")), cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    return str(folder)


def intrinsics_options(K) -> dict:
    return {"fx": float(K[0, 0]), "fy": float(K[1, 1]), "cx": float(K[0, 2]), "cy": float(K[1, 2])}


def config(root, splits=None, height=H, width=W, **options) -> DatasetConfig:
    options = {**intrinsics_options(rendered()[1]), **options}
    return DatasetConfig(source="video", root=root, height=height, width=width, seed=0,
                         splits=splits or {"snippets": 1000}, options=options)


def prepared(cfg, out, **kwargs) -> tuple[dict, dict]:
    """Prepare `cfg` into `out` as the stage does: (the manifest, the source's `video` entry)."""
    classes, splits, extra = SOURCES["video"]("v", cfg)
    manifest = write_prepared(out, dataset="v", source="video", classes=classes, height=cfg.height,
                              width=cfg.width, splits=splits, workers=kwargs.get("workers", 1),
                              shard_size=kwargs.get("shard_size"), progress=False, extra_manifest=extra)
    return manifest, extra["video"]


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    """The rendered frames as an MJPG avi, a lossless FFV1 mkv, an mp4v mp4 and a folder of PNGs."""
    folder = tmp_path_factory.mktemp("videos")
    frames, _ = rendered()
    return {"avi": write_video(folder / "k.avi", frames), "mkv": write_video(folder / "k.mkv", frames, "FFV1"),
            "mp4": write_video(folder / "k.mp4", frames, "mp4v"), "png": write_frames(folder / "frames", frames)}


def test_video_snippets_match_the_rendered_frames(videos, tmp_path):
    frames, K = rendered()
    manifest, video = prepared(config(videos["avi"]), tmp_path / "avi")
    data = PreparedSplit(tmp_path / "avi", "snippets")
    assert len(data) == FRAMES - 2 == video["train"] and video["static"] == video["untracked"] == 0
    errors = [np.abs(data[k].images.astype(int) - frames[k:k + 3]).mean() for k in range(len(data))]
    assert max(errors) < MJPG_LIMIT  # each snippet is frames k, k + 1, k + 2, in time order
    shifted = np.abs(data[0].images.astype(int) - frames[1:4]).mean()
    assert shifted > 2 * max(errors)  # a snippet off by one frame would not pass
    np.testing.assert_allclose(data[3].intrinsics, K, atol=1e-5)  # same size, no crop: K unchanged
    assert manifest["classes"] == [] and manifest["splits"]["snippets"]["kind"] == "snippets"
    _, lossless = prepared(config(videos["mkv"]), tmp_path / "mkv")
    data = PreparedSplit(tmp_path / "mkv", "snippets")
    assert all(np.array_equal(data[k].images, frames[k:k + 3]) for k in range(len(data)))


def test_frames_folder_prepares_as_the_video_of_the_same_frames(videos, tmp_path):
    prepared(config(videos["png"]), tmp_path / "png")
    prepared(config(videos["mkv"]), tmp_path / "mkv")
    prepared(config(videos["avi"]), tmp_path / "avi")
    png, mkv, avi = (PreparedSplit(tmp_path / name, "snippets") for name in ("png", "mkv", "avi"))
    assert len(png) == len(mkv) == len(avi)
    for k in range(len(png)):
        assert np.array_equal(png[k].images, mkv[k].images)  # both lossless
        assert np.abs(png[k].images.astype(int) - avi[k].images).mean() < MJPG_LIMIT


def test_natural_order_of_frame_names(tmp_path):
    frames = rendered()[0][:12]
    names = [f"frame_{i}.png" for i in range(12)]  # frame_10 sorts before frame_2 as text
    folder = write_frames(tmp_path / "f", frames, names)
    data = decode.recording(folder, "root")
    assert data.frames == tuple(names)


def test_seeking_reads_each_frame_of_an_inter_coded_video(videos, tmp_path, monkeypatch):
    """mp4v (inter-coded) through shards of 5 items in 2 processes, seeking for any jump over 2 frames: every
    prepared frame equals the in-order decode's."""
    monkeypatch.setattr(decode, "SEEK_AHEAD", 2)
    rec = decode.recording(videos["mp4"], "root")
    order = [cv2.cvtColor(f, cv2.COLOR_BGR2RGB) for _, f, _ in decode.scan(rec, 0, None)]
    prepared(config(videos["mp4"]), tmp_path / "mp4", workers=2, shard_size=5)
    data = PreparedSplit(tmp_path / "mp4", "snippets")
    assert all(np.array_equal(data[k].images, np.stack(order[k:k + 3])) for k in range(len(data)))


def test_a_seek_that_misses_falls_back_to_decoding_in_order(tmp_path, monkeypatch):
    """A seek that lands on the wrong frame is caught by the CRC; the reader decodes in order from then on."""
    path = write_video(tmp_path / "long.mp4", np.concatenate([rendered()[0]] * 3), "mp4v")
    order = [f for _, f, _ in decode.scan(decode.recording(path, "r"), 0, None)]
    opened = decode._open

    class Missing:  # seeks one frame short, as some codecs' seeks do
        def __init__(self, rec):
            self.capture = opened(rec)

        def set(self, prop, value):
            return self.capture.set(prop, value - 1)

        def __getattr__(self, name):
            return getattr(self.capture, name)

    monkeypatch.setattr(decode, "_open", Missing)
    monkeypatch.setattr(decode, "_READERS", {})
    monkeypatch.setattr(decode, "SEEK_AHEAD", 4)
    for index in (20, 3, 60):  # a seek, a restart, a seek
        frame = decode.read_frame(path, index, zlib.crc32(order[index].data))
        assert np.array_equal(frame, cv2.cvtColor(order[index], cv2.COLOR_BGR2RGB))
    assert decode._READERS[path].in_order


def test_geometry_crop_and_resize_by_hand():
    """Source 200x100, K fx 100, fy 120, cx 99.5, cy 49.5; crop top 10, bottom 30, left 20, right 20 leaves
    160x60, resized to 64x32: sx = 0.4, sy = 32/60. Centres: c' = (c - removed + 0.5) s - 0.5."""
    geo = Geometry(source_size=(100, 200), K=(100.0, 0, 99.5, 0, 120.0, 49.5, 0, 0, 1), distortion=(),
                   crop=(10, 30, 20, 20), size=(32, 64))
    K = geo.intrinsics()
    assert K[0, 0] == pytest.approx(40.0) and K[1, 1] == pytest.approx(64.0)
    assert K[0, 2] == pytest.approx((99.5 - 20 + 0.5) * 0.4 - 0.5) == pytest.approx(31.5)
    assert K[1, 2] == pytest.approx((49.5 - 10 + 0.5) * 32 / 60 - 0.5)
    image = np.zeros((100, 200, 3), np.uint8)
    image[10:70, 20:180] = 100  # the part the crop keeps
    assert (geo.image(image) == 100).all()
    half = Geometry(source_size=(100, 200), K=(100.0, 0, 99.5, 0, 100.0, 49.5, 0, 0, 1), distortion=(),
                    crop=(0, 0, 0, 0), size=(50, 100))
    image = np.arange(100 * 200 * 3).reshape(100, 200, 3) % 251
    image = image.astype(np.uint8)
    assert half.image(image)[3, 7, 0] == np.floor(image[6:8, 14:16, 0].mean() + 0.5)  # area: a 2x2 block's mean
    # (99.5 + 0.5) 0.5 - 0.5 = 49.5: the centre of the 200-wide frame stays the centre of the 100-wide one
    np.testing.assert_allclose(half.intrinsics(), [[50, 0, 49.5], [0, 50, 24.5], [0, 0, 1]])


def test_undistortion_moves_a_point_to_the_new_camera_matrix():
    """A dot at the distorted projection of a 3D point lands at the undistorted camera matrix's projection."""
    K = np.array([[300.0, 0, 159.5], [0, 300.0, 119.5], [0, 0, 1]])
    D = np.array([-0.3, 0.1, 0.001, -0.002, 0.0])
    geo = Geometry(source_size=(240, 320), K=tuple(K.ravel()), distortion=tuple(D), crop=(0, 0, 0, 0),
                   size=(240, 320))
    point = np.array([[0.25, -0.15, 1.0]])
    (u, v), = cv2.projectPoints(point, np.zeros(3), np.zeros(3), K, D)[0][:, 0]
    image = np.zeros((240, 320, 3), np.uint8)
    cv2.circle(image, (int(round(u)), int(round(v))), 3, (255, 255, 255), -1)
    out = geo.image(image)[..., 0].astype(float)
    ys, xs = np.nonzero(out > 60)
    centre = np.array([(xs * out[ys, xs]).sum(), (ys * out[ys, xs]).sum()]) / out[ys, xs].sum()
    new = geo.intrinsics()
    expected = new[:2, :2] @ point[0, :2] + new[:2, 2]
    assert not np.allclose(new, K)  # alpha 0 zooms in: the undistorted matrix replaces K
    assert np.abs(centre - expected).max() < 1.0
    assert abs(u - expected[0]) > 3  # the distortion moved it visibly


def test_calibration_files(tmp_path):
    K = np.array([[718.856, 0, 607.1928], [0, 718.856, 185.2157], [0, 0, 1]])
    text = tmp_path / "K.txt"
    np.savetxt(text, K)
    assert np.allclose(read_calibration(text)[0], K) and read_calibration(text)[1] == ()
    projection = tmp_path / "P.txt"
    np.savetxt(projection, np.hstack([K, [[45.0], [0.0], [0.0]]]))
    assert np.allclose(read_calibration(projection)[0], K)
    yaml_path = tmp_path / "camera.yaml"
    fs = cv2.FileStorage(str(yaml_path), cv2.FILE_STORAGE_WRITE)
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", np.array([[-0.1, 0.02, 0.001, 0.0, 0.0]]))
    fs.release()
    matrix, dist = read_calibration(yaml_path)
    assert np.allclose(matrix, K) and dist == pytest.approx((-0.1, 0.02, 0.001, 0.0, 0.0))
    ros = tmp_path / "ros.yaml"
    ros.write_text("image_width: 640\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [500, 0, 319.5, 0, 510, 239.5, "
                   "0, 0, 1]\nD: [0.1, 0.0, 0.0, 0.0]\n")
    matrix, dist = read_calibration(ros)
    assert matrix[1, 1] == 510 and dist == (0.1, 0.0, 0.0, 0.0)
    kitti = tmp_path / "calib_cam_to_cam.txt"
    kitti.write_text("calib_time: 09-Jan-2012 13:57:47\n"
                     "K_02: 9.597910e+02 0 6.960217e+02 0 9.569251e+02 2.241806e+02 0 0 1\n"
                     "D_02: -3.691481e-01 1.968681e-01 1.353473e-03 5.677587e-04 -6.770705e-02\n"
                     "P_rect_02: 7.215377e+02 0 6.095593e+02 4.485728e+01 0 7.215377e+02 1.728540e+02 2.163791e-01 "
                     "0 0 1 2.745884e-03\n"
                     "K_00: 9.842439e+02 0 6.900000e+02 0 9.808141e+02 2.331966e+02 0 0 1\n")
    matrix, dist = read_calibration(kitti)
    assert matrix[0, 0] == pytest.approx(721.5377) and matrix[1, 2] == pytest.approx(172.854) and dist == ()
    matrix, dist = read_calibration(kitti, camera="00")  # no P_rect_00 here: the unrectified K_00
    assert matrix[0, 2] == 690.0 and dist == ()


def test_time_split_is_contiguous_and_deterministic(videos, tmp_path):
    held = timesplit.heldout_chunks([23, 40], chunk=5, share=0.25)  # 5 + 8 chunks, round(3.25) = 3 held:
    # floor((j + 1/2) 13 / 3) = 2, 6, 10: chunk 2 of the first recording, chunks 1 and 5 of the second
    assert [np.nonzero(h)[0].tolist() for h in held] == [list(range(10, 15)), list(range(5, 10)) + list(range(25, 30))]
    cfg = config(videos["mkv"], splits={"snippets": 100, "heldout": 100}, chunk=4, heldout=0.2)
    classes, first, extra = SOURCES["video"]("v", cfg)
    _, again, _ = SOURCES["video"]("v", cfg)
    assert first["snippets"].items == again["snippets"].items and first["heldout"].items == again["heldout"].items
    centres = lambda items: [refs[1] for _, refs, _ in items]
    heldout = centres(first["heldout"].items)
    assert heldout == list(range(heldout[0], heldout[0] + 4))  # one chunk of 4 contiguous snippets (22 -> 6 chunks)
    train_frames = {f for _, refs, _ in first["snippets"].items for f in refs}
    held_span = range(heldout[0] - 1, heldout[-1] + 2)
    assert not train_frames & set(held_span)
    assert min(abs(c - h) for c in centres(first["snippets"].items) for h in heldout) == 2 * 1 + 1
    assert extra["video"]["near_heldout"] == 4 and len(first["snippets"].items) == 22 - 4 - 4


def test_static_snippets_are_dropped_and_counted(tmp_path, capsys):
    frames = rendered()[0]
    still = np.concatenate([frames[:8], np.repeat(frames[8:9], 8, axis=0), frames[9:16]])  # 8 copies of frame 8
    _, video = prepared(config(write_video(tmp_path / "s.mkv", still, "FFV1")), tmp_path / "s")
    # 23 frames, snippets centred on positions 1..21; the pairs (8, 9) .. (14, 15) are still, so the snippets
    # centred on 8 .. 15 have a still pair
    assert video["static"] == 8 and video["candidates"] == 21 and video["train"] == 13
    assert "8 static" in capsys.readouterr().err
    data = PreparedSplit(tmp_path / "s", "snippets")
    assert all(np.abs(data[k].images[0].astype(int) - data[k].images[1]).mean() > 0.5 for k in range(len(data)))


def test_motion_far_from_the_reference_warns_with_a_frame_step(videos, capsys):
    assert motion.suggested_step(1, 0.2, 96) == round(motion.REFERENCE_SHARE * 96 / 0.2)
    assert motion.suggested_step(3, motion.REFERENCE_SHARE * 96, 96) is None
    _, _, extra = SOURCES["video"]("v", config(videos["mkv"], frame_step=6))
    video = extra["video"]
    assert video["median_motion_px"] > motion.MOTION_RANGE * video["reference_motion_px"]
    assert video["suggested_frame_step"] == motion.suggested_step(6, video["median_motion_px"], W) < 6
    err = capsys.readouterr().err
    assert "warning" in err and f"frame_step {video['suggested_frame_step']} (now 6)" in err


def test_several_recordings_never_share_a_snippet(videos, tmp_path):
    frames = rendered()[0]
    second = write_video(tmp_path / "b.mkv", frames[::-1].copy(), "FFV1")
    _, splits, extra = SOURCES["video"]("v", config([videos["mkv"], second]))
    items = splits["snippets"].items
    assert len(items) == 2 * (FRAMES - 2) and {path for path, _, _ in items} == {videos["mkv"], second}
    assert all(refs == (refs[0], refs[0] + 1, refs[0] + 2) for _, refs, _ in items)


def test_labels_and_depth_give_a_test_split(videos, tmp_path):
    frames = rendered()[0]
    labels, depth = tmp_path / "labels", tmp_path / "depth"
    labels.mkdir()
    depth.mkdir()
    label = np.full((H, W), 255, np.uint8)
    label[20:, :] = 2  # road, in the bottom rows
    cv2.imwrite(str(labels / "000012.png"), label)
    cv2.imwrite(str(depth / "000012.png"), np.full((H, W), 12345, np.uint16))
    np.save(depth / "3.npy", np.full((H, W), 7.5, np.float32))
    cfg = config(videos["mkv"], splits={"snippets": 100, "test": 10}, labels=str(labels), depth=str(depth),
                 classes="CITYSCAPES_11", crop=[0, 8, 0, 0], frame_step=1)
    manifest, video = prepared(cfg, tmp_path / "p")
    assert manifest["classes"][2] == "road" and video["test"] == 2 and video["near_test"] > 0
    test = PreparedSplit(tmp_path / "p", "test")
    three, twelve = test[0], test[1]  # in time order
    assert (three.labels == 255).all() and np.allclose(three.depth, 7.5)  # frame 3 has depth, no labels
    assert np.allclose(twelve.depth, 12.345)
    assert np.array_equal(twelve.labels[0], cv2.resize(label[:24], (W, H), interpolation=cv2.INTER_NEAREST_EXACT))
    assert (twelve.labels[0, 27:] == 2).all() and (twelve.labels[0, :26] == 255).all()  # rows 20..23 of 24 kept
    assert np.abs(twelve.images[0].astype(int) - cv2.resize(frames[12][:24], (W, H),
                                                            interpolation=cv2.INTER_AREA)).max() == 0
    for _, refs, _ in SOURCES["video"]("v", cfg)[1]["snippets"].items:  # no training frame within a step
        assert all(abs(f - t) > 1 for f in refs for t in (3, 12))
    contact_sheet(tmp_path / "p", tmp_path / "sheet.png")  # the labels in Cityscapes' colours
    assert cv2.imread(str(tmp_path / "sheet.png")) is not None


def _params(tmp_path, options=None, root=None, splits=None):
    frames_root = root if root is not None else str(tmp_path / "none.avi")
    dataset = {"source": "video", "root": frames_root, "height": H, "width": W, "seed": 0,
               "splits": splits or {"snippets": 100}, "options": {**intrinsics_options(rendered()[1]),
                                                                  **(options or {})}, "storage": "raw"}
    return write_params(tmp_path / "params.yaml", {"datasets.k": dataset})


def _bad(tmp_path, videos, case):
    """(root, options, splits) of one bad input, and what its one error says."""
    frames = rendered()[0]
    if case == "unreadable video":
        (tmp_path / "bad.mp4").write_bytes(b"not a video at all" * 100)
        return str(tmp_path / "bad.mp4"), {}, None, "cannot open as a video"
    if case == "empty video":
        (tmp_path / "empty.avi").write_bytes(b"")
        return str(tmp_path / "empty.avi"), {}, None, "cannot open as a video"
    if case == "mixed sizes":
        folder = tmp_path / "mixed"
        write_frames(folder, frames[:6])
        cv2.imwrite(str(folder / "f6.png"), np.zeros((H, W + 2, 3), np.uint8))
        return str(folder), {}, None, "frames of mixed sizes"
    if case == "no frames in the folder":
        (tmp_path / "nothing").mkdir()
        return str(tmp_path / "nothing"), {}, None, "no png/jpg/jpeg frames"
    if case == "intrinsics missing":
        return videos["mkv"], {"fx": None}, None, "intrinsics missing: set ['fx']"
    if case == "principal point outside":
        return videos["mkv"], {"cx": float(W + 5)}, None, "lies outside the 96x32 frames"
    if case == "calibration does not parse":
        (tmp_path / "K.txt").write_text("1 2 3\n4 five 6\n")
        return videos["mkv"], {**dict.fromkeys(("fx", "fy", "cx", "cy")), "calibration": str(tmp_path / "K.txt")}, \
            None, "expected a 3x3 matrix"
    if case == "calibration yaml does not parse":
        (tmp_path / "K.yaml").write_text("%YAML:1.0\ncamera_matrix: [1, 2\n")
        return videos["mkv"], {**dict.fromkeys(("fx", "fy", "cx", "cy")), "calibration": str(tmp_path / "K.yaml")}, \
            None, "K.yaml"
    if case == "too few frames":
        return write_video(tmp_path / "short.mkv", frames[:4], "FFV1"), {"frame_step": 2}, None, \
            "too few frames for one snippet"
    if case == "every snippet static":
        return write_video(tmp_path / "still.mkv", np.repeat(frames[:1], 10, axis=0), "FFV1"), {}, None, \
            "every snippet is static"
    if case == "unknown option":
        return videos["mkv"], {"frame_skip": 2}, None, "options.frame_skip: unknown option"
    if case == "crop leaves nothing":
        return videos["mkv"], {"crop": [20, 12, 0, 0]}, None, "leaves nothing of the 96x32 frames"
    labels = tmp_path / "labels"
    labels.mkdir()
    if case == "label of the wrong size":
        cv2.imwrite(str(labels / "000004.png"), np.zeros((H // 2, W // 2), np.uint8))
        expected = "label image is 48x16, the frames are 96x32"
    else:  # a label naming no frame
        cv2.imwrite(str(labels / "000099.png"), np.zeros((H, W), np.uint8))
        expected = "names no frame"
    return videos["mkv"], {"labels": str(labels), "classes": "CITYSCAPES_11"}, {"snippets": 10, "test": 2}, expected


BAD = ("unreadable video", "empty video", "mixed sizes", "no frames in the folder", "intrinsics missing",
       "principal point outside", "calibration does not parse", "calibration yaml does not parse", "too few frames",
       "every snippet static", "unknown option", "crop leaves nothing", "label of the wrong size",
       "label naming no frame")


@pytest.mark.parametrize("case", BAD)
def test_bad_input_is_one_error_and_nothing_is_written(videos, tmp_path, case):
    root, options, splits, expected = _bad(tmp_path, videos, case)
    params = _params(tmp_path, {k: v for k, v in options.items()}, root, splits)
    out, figure = tmp_path / "prepared" / "k", tmp_path / "prepared_k.png"
    with pytest.raises(ConfigError) as error:
        prepare("k", params, out, figure, workers=1, progress=False)
    assert expected in str(error.value)
    assert "\n" not in str(error.value)
    assert not (tmp_path / "prepared").exists() and not figure.exists()


def test_prepare_stage_writes_the_manifest_entry_and_the_figure(videos, tmp_path):
    params = _params(tmp_path, {"chunk": 5}, videos["avi"], {"snippets": 100, "heldout": 100})
    manifest = prepare("k", params, tmp_path / "k", tmp_path / "prepared_k.png", workers=1, progress=False)
    stored = json.loads((tmp_path / "k" / "manifest.json").read_text())
    assert stored["video"]["train"] == manifest["splits"]["snippets"]["count"]
    assert stored["video"]["heldout"] == manifest["splits"]["heldout"]["count"] == 5
    assert sum(stored["video"]["motion_histogram"]["counts"]) == stored["video"]["candidates"]
    assert stored["classes"] == [] and stored["options"]["chunk"] == 5
    image = cv2.imread(str(tmp_path / "prepared_k.png"))
    assert image is not None and image.shape[0] > image.shape[1] / 2


def test_calibration_geometry_from_a_file(videos, tmp_path):
    K = rendered()[1]
    np.savetxt(tmp_path / "K.txt", K)
    cfg = DatasetConfig(source="video", root=videos["mkv"], height=H, width=W, seed=0,
                        splits={"snippets": 4}, options={"calibration": str(tmp_path / "K.txt")})
    _, splits, extra = SOURCES["video"]("v", cfg)
    assert np.allclose(extra["video"]["intrinsics"], K) and len(splits["snippets"].items) == 4
    with pytest.raises(ConfigError, match="both"):
        SOURCES["video"]("v", config(videos["mkv"], calibration=str(tmp_path / "K.txt")))


def test_relative_roots_resolve_against_the_working_directory(videos, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    frames = rendered()[0]
    write_video(tmp_path / "here.mkv", frames[:8], "FFV1")
    _, splits, _ = SOURCES["video"]("v", config("here.mkv"))
    assert [refs for _, refs, _ in splits["snippets"].items] == [(k, k + 1, k + 2) for k in range(6)]
    with pytest.raises(ConfigError, match="elsewhere.mkv: no such file or folder"):
        SOURCES["video"]("v", config("elsewhere.mkv"))
