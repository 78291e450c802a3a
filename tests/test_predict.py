"""python -m bss.predict on the folder the supervise stage writes (tiny profile, 32x64): the files of two PNGs, a
folder and an mp4, their values against the networks run here, depth-only and segmentation-only folders, and
one clear error for each bad input with nothing written."""
import importlib
import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from PIL import Image

from bss.config import ConfigError
from bss.data.classes import CLASSES
from bss.data.realio import DatasetError
from bss.io import write_json
from bss.nets import CheckpointError, load_model
from bss.predict import predict
from bss.predict.__main__ import main, run as run_command
from bss.predict.model import PUBLIC_SIZE, class_palette, trained_size
from bss.predict.outputs import colour_depth, depth_mm

ROOT = Path(__file__).resolve().parents[1]
H, W = 32, 64  # the tiny profile's cs resolution: what the model trains at


def image(seed: int, height: int = H, width: int = W, noise: int = 20) -> np.ndarray:
    """(height, width, 3) uint8 RGB: smooth colour blobs (the networks' outputs vary over it) plus uniform noise
    of +-`noise`."""
    rng = np.random.default_rng(seed)
    coarse = rng.integers(0, 256, (4, 8, 3), dtype=np.uint8)
    smooth = cv2.resize(coarse, (width, height), interpolation=cv2.INTER_LINEAR).astype(np.int16)
    return np.clip(smooth + rng.integers(-noise, noise + 1, smooth.shape), 0, 255).astype(np.uint8)


def write_rgb(path: Path, rgb: np.ndarray) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    return path


def write_video(path: Path, frames: list[np.ndarray], fps: float, fourcc: str = "mp4v") -> Path:
    h, w = frames[0].shape[:2] if frames else (H, W)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, (w, h))
    for frame in frames:
        writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    writer.release()
    return path


def network_outputs(folder: Path, rgb: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """(logits (C, H, W), depth (H, W) metres) of the folder's networks on one frame at their own size."""
    x = torch.from_numpy(rgb).permute(2, 0, 1)[None].float() / 255.0
    seg, _ = load_model(folder / "seg.pt", "adapnet")
    depth, _ = load_model(folder / "depth.pt", "dispnet")
    with torch.no_grad():
        return seg.eval()(x)[0][0], 1.0 / depth.eval()(x).disps[0][0, 0]


def read(path: Path) -> tuple[str, np.ndarray]:
    with Image.open(path) as im:
        return im.mode, np.array(im)


@pytest.fixture(scope="module")
def sup(tiny_data, tmp_path_factory) -> Path:
    """models/supervise_cs as stages/supervise.py writes it on the tiny profile."""
    work = tmp_path_factory.mktemp("predict_models")
    importlib.import_module("stages.supervise").main([
        "--dataset", "cs", "--data", str(tiny_data("cs")), "--imported", str(ROOT / "models" / "imported" / "cs"),
        "--out", str(work / "supervise_cs"), "--live", str(work / "live"),
        "--params", str(ROOT / "profiles" / "tiny.yaml")])
    return work / "supervise_cs"


@pytest.fixture(scope="module")
def run(sup, tmp_path_factory):
    """predict on two PNGs (one at the networks' size, one at twice it), a folder of 3 frames of another size
    and a 4-frame mp4, through the command line; its inputs and output folder."""
    tmp = tmp_path_factory.mktemp("predict_run")
    base = image(1)
    inputs = {"a": write_rgb(tmp / "in" / "a.png", image(0)),
              # every 2x2 block one colour: the area resize gives `base` exactly
              "b": write_rgb(tmp / "in" / "b.png", base.repeat(2, axis=0).repeat(2, axis=1)),
              "frames": tmp / "frames", "clip": tmp / "clip.mp4"}
    for i in range(3):
        write_rgb(tmp / "frames" / f"f{i}.png", image(10 + i, 40, 70))
    (tmp / "frames" / "notes.txt").write_text("not a frame")
    write_video(inputs["clip"], [image(20 + i, 48, 80, noise=0) for i in range(4)], fps=7)
    out = tmp / "out"
    # on the CPU, where the networks run here compute the same numbers (a GPU's TF32 convolutions would not)
    main([str(sup), *map(str, inputs.values()), "--out", str(out), "--batch", "2", "--device", "cpu"])
    return {"out": out, "inputs": inputs, "base": base, "tmp": tmp}


def test_every_frame_gets_its_files_at_its_own_size(run):
    out = run["out"]
    sizes = {"a/a": (H, W), "b/b": (2 * H, 2 * W), **{f"frames/f{i}": (40, 70) for i in range(3)},
             **{f"clip/{i:06d}": (48, 80) for i in range(4)}}
    for stem, size in sizes.items():
        for suffix, mode in (("_seg.png", "P"), ("_depth.png", "RGB"), ("_depth16.png", "I;16")):
            got_mode, array = read(out / f"{stem}{suffix}")
            assert (got_mode, array.shape[:2]) == (mode, size), (stem, suffix)
    assert sorted(p.name for p in out.iterdir()) == ["a", "b", "clip", "clip.mp4", "frames"]
    assert sorted(p.name for p in (out / "frames").iterdir()) == sorted(
        f"f{i}{s}" for i in range(3) for s in ("_seg.png", "_depth.png", "_depth16.png"))
    assert not list(run["tmp"].glob(".out.partial-*"))


def test_labels_are_the_argmax_of_the_logits_in_the_classes_palette(run, sup):
    logits, _ = network_outputs(sup, image(0))
    top = logits.topk(2, dim=0).values
    clear = (top[0] - top[1] > 1e-4).numpy()  # pixels whose argmax no rounding of batching can flip
    assert clear.mean() > 0.99
    _, labels = read(run["out"] / "a" / "a_seg.png")
    np.testing.assert_array_equal(labels[clear], logits.argmax(dim=0).numpy()[clear])
    # the frame at twice the size: each label repeated 2x2 (nearest upsampling of the labels of `base`)
    logits, _ = network_outputs(sup, run["base"])
    top = logits.topk(2, dim=0).values
    clear = (top[0] - top[1] > 1e-4).numpy().repeat(2, 0).repeat(2, 1)
    _, labels = read(run["out"] / "b" / "b_seg.png")
    expected = logits.argmax(dim=0).numpy().repeat(2, 0).repeat(2, 1)
    np.testing.assert_array_equal(labels[clear], expected[clear])
    with Image.open(run["out"] / "a" / "a_seg.png") as im:
        colours = np.array(im.getpalette()[:33]).reshape(11, 3)
    assert tuple(colours[CLASSES["cs"].index("road")]) == (128, 64, 128)  # Cityscapes' official road colour
    np.testing.assert_array_equal(colours, class_palette(CLASSES["cs"], 11))


def test_depth16_is_the_networks_depth_in_millimetres(run, sup):
    _, depth = network_outputs(sup, image(0))
    _, mm = read(run["out"] / "a" / "a_depth16.png")
    assert mm.dtype == np.uint16 and 0.1 < depth.min() and depth.max() < 65.0  # nothing clipped here
    assert np.abs(mm.astype(np.float64) - depth.double().numpy() * 1000.0).max() <= 0.5 + 1e-2


def test_each_device_gives_the_cpus_labels_and_depth(sup, tmp_path, device):
    rgb = image(0)
    predict(sup, [write_rgb(tmp_path / "a.png", rgb)], tmp_path / "out", device=device.type, progress=False)
    logits, depth = network_outputs(sup, rgb)
    top = logits.topk(2, dim=0).values
    clear = (top[0] - top[1] > 1e-2).numpy()  # beyond TF32's rounding on a GPU
    _, labels = read(tmp_path / "out" / "a" / "a_seg.png")
    assert clear.mean() > 0.75
    np.testing.assert_array_equal(labels[clear], logits.argmax(dim=0).numpy()[clear])
    _, mm = read(tmp_path / "out" / "a" / "a_depth16.png")
    np.testing.assert_allclose(mm, depth.numpy() * 1000.0, rtol=1e-2)


def test_depth_mm_rounds_clips_and_marks_no_depth_zero():
    depth = np.array([[0.0012, 1.2344, 1.2346, 70.0, 0.0, np.nan, -1.0, np.inf]])
    np.testing.assert_array_equal(depth_mm(depth), [[1, 1234, 1235, 65535, 0, 0, 0, 0]])


def decoded(path: Path) -> tuple[list[np.ndarray], float]:
    """The BGR frames of a video and its frame rate."""
    capture = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        frames.append(frame)
    fps = capture.get(cv2.CAP_PROP_FPS)
    capture.release()
    return frames, fps


def test_the_video_gets_an_mp4_of_input_segmentation_and_depth(run):
    frames, fps = decoded(run["out"] / "clip.mp4")
    assert fps == pytest.approx(7.0)
    assert len(frames) == 4 and frames[0].shape == (48, 3 * 80, 3)
    # input | segmentation | depth: each panel's mean colour is its image's, not another panel's (the mean
    # survives the codec, which blurs the untrained network's pixel-sized labels and shifts saturated colours)
    frame = decoded(run["inputs"]["clip"])[0][0]
    _, labels = read(run["out"] / "clip" / "000000_seg.png")
    _, mm = read(run["out"] / "clip" / "000000_depth16.png")
    expected = [frame, class_palette(CLASSES["cs"], 11)[labels][..., ::-1], colour_depth(mm / 1000.0)[..., ::-1]]
    means = np.array([e.reshape(-1, 3).mean(axis=0) for e in expected])  # (3 panels, BGR)
    got = np.array([frames[0][:, 80 * k:80 * (k + 1)].reshape(-1, 3).mean(axis=0) for k in range(3)])
    distance = np.abs(got[:, None] - means[None]).max(axis=2)  # (video panel, expected panel)
    assert (distance.diagonal() < 10).all() and (distance.argmin(axis=1) == [0, 1, 2]).all(), distance


def test_a_depth_only_folder_writes_depth_only_and_npy_on_request(sup, tmp_path):
    folder = tmp_path / "selfsup_cs"  # what selfsup_ holds, but its pose net, which predict does not use
    folder.mkdir()
    for name in ("depth.pt", "config.json"):
        shutil.copy(sup / name, folder / name)
    rgb = image(0)
    summary = predict(folder, [write_rgb(tmp_path / "a.png", rgb)], tmp_path / "out", depth_format="npy",
                      progress=False)
    assert sorted(p.name for p in (tmp_path / "out" / "a").iterdir()) == ["a_depth.npy", "a_depth.png"]
    _, depth = network_outputs(sup, rgb)
    saved = np.load(tmp_path / "out" / "a" / "a_depth.npy")
    assert saved.dtype == np.float32
    np.testing.assert_allclose(saved, depth.numpy(), rtol=1e-5)
    assert (summary.frames, summary.size) == (1, (H, W))
    line = summary.line()
    manifest = json.loads((sup / "config.json").read_text())["data"] + "/manifest.json"
    assert line.startswith("predict: 1 frames of 1 inputs in ") and " frames/s on cpu, networks at 64x32 from " \
        f"{manifest}); written to {tmp_path / 'out'}/" in line


def test_a_segmentation_only_folder_without_a_config_needs_the_size(sup, tmp_path):
    folder = tmp_path / "given"
    folder.mkdir()
    shutil.copy(sup / "seg.pt", folder / "seg.pt")
    frame = write_rgb(tmp_path / "a.png", image(0))
    with pytest.raises(ConfigError, match=r"given: no config\.json records the size .*pass --height H --width W"):
        predict(folder, [frame], tmp_path / "out", progress=False)
    predict(folder, [frame], tmp_path / "out", size=(H, W), progress=False)
    assert sorted(p.name for p in (tmp_path / "out" / "a").iterdir()) == ["a_seg.png"]


def test_the_size_comes_from_the_recorded_manifest_or_the_public_releases(sup, tmp_path):
    assert trained_size(sup, None)[0] == (H, W)
    assert trained_size(tmp_path, {"variant": "public"}) == (PUBLIC_SIZE, "the public AdapNet++ releases' input size")
    moved = tmp_path / "sup"
    shutil.copytree(sup, moved)
    config = (moved / "config.json").read_text()
    write_json(moved / "config.json", {**json.loads(config), "data_manifest_sha256": "0" * 64})
    with pytest.raises(ConfigError, match=r"manifest\.json: changed since .*config\.json was written"):
        trained_size(moved, None)
    write_json(moved / "config.json", {**json.loads(config), "data": "data/prepared/nowhere"})
    with pytest.raises(ConfigError, match=r"training data data/prepared/nowhere is not here"):
        trained_size(moved, None)


def test_a_folder_without_a_model_is_one_line_naming_what_was_looked_for(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "notes.txt").write_text("")
    frame = write_rgb(tmp_path / "a.png", image(0))
    assert run_command([str(tmp_path / "empty"), str(frame), "--out", str(tmp_path / "out")]) == 1
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.splitlines() == [
        f"predict: {tmp_path / 'empty'}: holds no model: looked for depth.pt (DispNet) and seg.pt (AdapNet++), as "
        "the supervise_, bootstrap_ and selfsup_ stages and bss.nets.import_adapnet write them; found notes.txt"]
    assert not (tmp_path / "out").exists()


def test_a_checkpoint_of_another_architecture_or_unreadable_names_the_file(sup, tmp_path):
    frame = write_rgb(tmp_path / "a.png", image(0))
    folder = tmp_path / "swapped"
    folder.mkdir()
    shutil.copy(sup / "seg.pt", folder / "depth.pt")
    with pytest.raises(CheckpointError, match=r"swapped/depth\.pt: holds arch 'adapnet'.*expected arch 'dispnet'"):
        predict(folder, [frame], tmp_path / "out", progress=False)
    (folder / "depth.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match=r"swapped/depth\.pt: cannot be read as a checkpoint file"):
        predict(folder, [frame], tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()


def bad_inputs(tmp: Path) -> dict[str, tuple[Path, str]]:
    """name -> (input, the message it gives)."""
    (tmp / "no_images").mkdir()
    (tmp / "no_images" / "readme.txt").write_text("")
    (tmp / "broken.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42" + b"junk" * 64)
    (tmp / "broken.png").write_bytes(b"this is no png")
    return {"missing": (tmp / "missing.png", r"missing\.png: no such file or folder"),
            "unreadable video": (tmp / "broken.mp4", r"broken\.mp4: cannot open the video"),
            "empty video": (write_video(tmp / "empty.avi", [], 10, "MJPG"),
                            r"empty\.avi: the video holds no frame that decodes"),
            "folder without images": (tmp / "no_images", r"no_images: the folder holds no images"),
            "image that does not decode": (tmp / "broken.png", r"broken\.png: cannot decode image"),
            "another kind of file": (tmp / "no_images" / "readme.txt", r"readme\.txt: not an image")}


def test_each_bad_input_is_one_error_and_nothing_is_written(sup, tmp_path):
    good = write_rgb(tmp_path / "good.png", image(0))
    out = tmp_path / "out"
    for name, (path, message) in bad_inputs(tmp_path).items():
        with pytest.raises(DatasetError, match=message):
            predict(sup, [good, path], out, progress=False)
        assert not out.exists(), name


def test_a_run_that_fails_midway_leaves_the_output_folder_as_it_was(sup, tmp_path):
    frame = write_rgb(tmp_path / "a.png", image(0))
    # a PNG cut short: its signature passes the check before the run, its decoding fails in it, after a.png's
    # files were written (into the staging folder)
    cut = tmp_path / "cut.png"
    cut.write_bytes(frame.read_bytes()[:60])
    out = tmp_path / "out"
    with pytest.raises(DatasetError, match=r"cut\.png: cannot decode image"):
        predict(sup, [frame, cut], out, progress=False)
    assert not out.exists() and not list(tmp_path.glob(".out.partial-*"))
    predict(sup, [frame], out, progress=False)
    before = (out / "a" / "a_seg.png").read_bytes()
    (out / "a" / "stale.txt").write_text("from an earlier run")
    with pytest.raises(DatasetError, match=r"cut\.png: cannot decode image"):
        predict(sup, [frame, cut], out, progress=False)
    assert (out / "a" / "stale.txt").is_file() and not list(tmp_path.glob(".out.partial-*"))
    predict(sup, [frame], out, progress=False)  # a finished run replaces the input's folder whole
    assert sorted(p.name for p in (out / "a").iterdir()) == ["a_depth.png", "a_depth16.png", "a_seg.png"]
    assert (out / "a" / "a_seg.png").read_bytes() == before


@pytest.mark.parametrize("args, message", [
    (["--height", "48", "--width", "64"], r"--height 48: expected a positive multiple of 32"),
    (["--height", "32"], r"--height and --width: give both or neither"),
    (["--batch", "0"], r"--batch 0: expected a positive number"),
])
def test_bad_flags_are_one_error(sup, tmp_path, args, message):
    frame = write_rgb(tmp_path / "a.png", image(0))
    with pytest.raises(ConfigError, match=message):
        main([str(sup), str(frame), "--out", str(tmp_path / "out"), *args])


def test_two_inputs_of_one_name_would_share_a_folder(sup, tmp_path):
    a = write_rgb(tmp_path / "x" / "a.png", image(0))
    b = write_rgb(tmp_path / "y" / "a.jpg", image(1))
    with pytest.raises(ConfigError, match=r"x/a\.png and .*y/a\.jpg would both write <out>/a/"):
        predict(sup, [a, b], tmp_path / "out", progress=False)
