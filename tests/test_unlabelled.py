"""Evaluation without labels (bss.evaluate.unlabelled): the reprojection error by hand (identical frames, constant
frames, a known shift warped by its pose), true depth and pose of a rendered world against zero motion, the pixels
stage 2 relabelled, the trajectory chained from known poses, and evaluate_experiment end to end on datasets of other
names: a video with no test split, and a labelled world prepared under another name."""
from __future__ import annotations

import functools
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from bss.config import DatasetConfig, load_params
from bss.data.classes import CITYSCAPES_11
from bss.data.snippets import MANIFEST, PreparedSplit, Sample, SplitSource, write_prepared
from bss.data.sources import SOURCES
from bss.evaluate import unlabelled
from bss.evaluate.experiment import evaluate_experiment
from bss.geometry import mat2pose_vec, pose_vec2mat
from bss.loss_equations import SSIM_C1
from bss.nets import build_model, load_model, save_model
from bss.report import figures
from bss.train.supervised import FOCAL_KEY

NETS = {"adapnet": {"num_classes": 11, "width": 0.0625}, "dispnet": {"width": 0.125}, "posenet": {"width": 0.125}}


def _frames(*images: np.ndarray, dtype=torch.float32) -> torch.Tensor:
    """(1, 3, 3, H, W) from three (H, W, 3) arrays in [0, 1]."""
    return torch.from_numpy(np.stack(images)).permute(0, 3, 1, 2).to(dtype)[None]


def _K(fx: float, h: int, w: int) -> torch.Tensor:
    return torch.tensor([[[fx, 0.0, (w - 1) / 2], [0.0, fx, (h - 1) / 2], [0.0, 0.0, 1.0]]])


def test_identical_frames_have_no_error_with_or_without_a_warp():
    image = np.random.default_rng(0).random((16, 32, 3))
    frames, K = _frames(image, image, image), _K(20.0, 16, 32)
    assert float(unlabelled.reprojection_error(frames, K).abs().max()) < 1e-6
    depth, still = torch.full((1, 1, 16, 32), 5.0), torch.zeros(1, 2, 6)  # a warp with no motion is the identity
    assert float(unlabelled.reprojection_error(frames, K, depth, still).abs().max()) < 1e-5


def test_constant_frames_score_monodepth2s_formula_by_hand():
    target, before, after = 0.5, 0.3, 0.8
    # float64: in float32, E[x^2] - E[x]^2 leaves ~1e-8 of variance, 1e-5 of c2, where the formula has none
    frames = _frames(*(np.full((8, 8, 3), v) for v in (before, target, after)), dtype=torch.float64)

    def by_hand(c):  # no variance: SSIM = (2 mu_x mu_y + c1) / (mu_x^2 + mu_y^2 + c1)
        ssim = (2 * target * c + SSIM_C1) / (target ** 2 + c ** 2 + SSIM_C1)
        return 0.85 * (1 - ssim) / 2 + 0.15 * abs(target - c)

    error = unlabelled.reprojection_error(frames, _K(10.0, 8, 8))
    assert error.shape == (1, 1, 8, 8)
    np.testing.assert_allclose(error.numpy(), min(by_hand(before), by_hand(after)), rtol=1e-12)
    assert by_hand(before) < by_hand(after) - 0.005  # the minimum is the earlier frame's


def test_a_known_shift_warped_by_its_pose_leaves_no_error_where_the_zero_baseline_has_some():
    """Frames 0 and 2 are the middle frame shifted by 2 px each way; at depth 10 and fx 20, a sideways move of
    1 undoes it. Each warp is exact but near one border (which it samples from its edge), so the minimum over the
    two is exact everywhere."""
    h, w, shift, fx, depth = 16, 32, 2, 20.0, 10.0
    wide = np.random.default_rng(1).random((h, w + 2 * shift, 3))
    before, middle, after = (wide[:, k:k + w] for k in (0, shift, 2 * shift))
    frames, K = _frames(before, middle, after), _K(fx, h, w)
    step = shift * depth / fx  # the x translation that moves a point at `depth` by `shift` px
    poses = torch.tensor([[[step, 0, 0, 0, 0, 0], [-step, 0, 0, 0, 0, 0]]], dtype=torch.float32)
    depth_map = torch.full((1, 1, h, w), depth)
    error = unlabelled.reprojection_error(frames, K, depth_map, poses)
    assert float(error.max()) < 1e-4
    assert float(unlabelled.reprojection_error(frames, K).mean()) > 0.05
    warped = unlabelled.warp_border(frames[:, 2], depth_map, pose_vec2mat(poses[:, 1]), K)
    one_side = unlabelled.photometric_error(frames[:, 1], warped)
    assert float(one_side[..., :shift].mean()) > 0.05  # frame 2 alone reads its edge for the left columns
    assert float(one_side[..., shift + 1:].max()) < 1e-4


def test_true_depth_and_pose_of_a_rendered_world_explain_it_better_than_any_other(tiny_data):
    data = tiny_data("k", splits={"probe": 2}, height=32, width=96)
    split = PreparedSplit(data, "probe")
    for i in range(len(split)):
        s = split[i]
        frames = torch.from_numpy(s.images).permute(0, 3, 1, 2).float().div(255.0)[None]
        K = torch.from_numpy(s.intrinsics)[None]
        depth = torch.from_numpy(np.where(s.depth[1] > 0, s.depth[1], 1e3))[None, None]  # the sky: far away
        c2w = torch.from_numpy(s.poses).double()
        poses = mat2pose_vec(torch.stack([torch.linalg.inv(c2w[j]) @ c2w[1] for j in (0, 2)])).float()[None]
        true = float(unlabelled.reprojection_error(frames, K, depth, poses).mean())
        assert true < 0.8 * float(unlabelled.reprojection_error(frames, K).mean())
        for wrong in (depth * 0.5, depth * 2.0):
            assert true < float(unlabelled.reprojection_error(frames, K, wrong, poses).mean())
        assert true < float(unlabelled.reprojection_error(frames, K, depth, poses.flip(1)).mean())


def test_changed_counts_by_hand():
    sup = torch.tensor([[[0, 0, 1, 1], [2, 2, 2, 2]]])
    boot = torch.tensor([[[0, 1, 1, 1], [2, 0, 2, 2]]])
    assert unlabelled.changed_counts(sup, boot, 4).tolist() == [[2, 1], [2, 0], [4, 1], [0, 0]]
    assert unlabelled.changed_counts(sup, sup, 4)[:, 1].sum() == 0


def test_chaining_the_next_frame_motions_recovers_a_known_path():
    """A camera driving a quarter circle of radius 10 (turning about y): T_{c->c+1} = C_{k+1}^-1 C_k."""
    angles = np.linspace(0, np.pi / 2, 7)
    c2w = []
    for a in angles:
        pose = np.eye(4)
        pose[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
        pose[:3, 3] = [10 * (1 - np.cos(a)), 0.0, 10 * np.sin(a)]  # heading +z, curving to +x
        c2w.append(pose)
    c2w = torch.from_numpy(np.stack(c2w))
    to_next = torch.stack([torch.linalg.inv(c2w[k + 1]) @ c2w[k] for k in range(6)])
    path = unlabelled.chain_path(to_next)
    np.testing.assert_allclose(path, (torch.linalg.inv(c2w[0]) @ c2w)[:, :3, 3].numpy(), atol=1e-12)
    np.testing.assert_allclose(path[-1], [10.0, 0.0, 10.0], atol=1e-12)
    assert [len(p) for p in unlabelled._paths(to_next, [4, 2])] == [5, 3]
    assert unlabelled.chunk_sizes({}, 6, "m") == [6]
    assert unlabelled.chunk_sizes({"heldout_chunks": [4, 2]}, 6, "m") == [4, 2]
    for bad in ([4, 1], [6, 0], "6", [3.0, 3], ["6"], []):
        with pytest.raises(ValueError, match=r"m: heldout_chunks must be a list of positive integers summing to "
                                             r"the 6 snippets"):
            unlabelled.chunk_sizes({"heldout_chunks": bad}, 6, "m")


def _unlabelled(sample: Sample) -> Sample:
    return Sample(sample.images, sample.intrinsics)  # what a video gives: frames and the camera


def _load(load, item):
    return _unlabelled(load(item))


def _prepare(out: Path, dataset: str, source: str, world: str, splits: dict[str, tuple[str, int]],
             classes, extra: dict) -> Path:
    """A prepared folder `dataset` of frames rendered by `world`: split -> (the world's split it renders, count);
    snippets without their poses and depth, as a video's, for the held-out split."""
    cfg = DatasetConfig(source="synthetic", root=None, height=32, width=64, seed=11,
                        splits={rendered: n for rendered, n in splits.values()}, options={})
    rendered = SOURCES["synthetic"](world, cfg)[1]
    sources = {}
    for name, (kind, _) in splits.items():
        src = rendered[kind]
        load = functools.partial(_load, src.load) if name == unlabelled.HELDOUT else src.load
        sources[name] = SplitSource(src.kind, src.items, load)
    write_prepared(out, dataset=dataset, source=source, classes=classes, height=32, width=64, splits=sources,
                   workers=1, progress=False, extra_manifest=extra)
    return out


def _models(root: Path, same_segmentation: bool, extra: dict | None = None) -> dict[str, Path]:
    """sup, boot and self folders of tiny nets (boot's seg.pt a copy of sup's when `same_segmentation`; `extra` in
    every checkpoint)."""
    files = {"sup": ("dispnet", "adapnet"), "boot": ("dispnet", "adapnet", "posenet"), "self": ("dispnet", "posenet")}
    names = {"dispnet": "depth.pt", "adapnet": "seg.pt", "posenet": "pose.pt"}
    for seed, (folder, archs) in enumerate(files.items()):
        for arch in archs:
            torch.manual_seed(seed)
            save_model(root / folder / names[arch], build_model(arch, **NETS[arch]), arch, NETS[arch], extra)
    if same_segmentation:
        shutil.copy(root / "sup" / "seg.pt", root / "boot" / "seg.pt")
    (root / "boot" / "config.json").write_text(json.dumps({"stage": "bootstrap_cs2mine", "data": "data/prepared/mine"}))
    return {name: root / name for name in files}


def test_an_experiment_on_a_video_with_no_test_split_reports_what_can_be_measured(tmp_path, tiny_params):
    data = _prepare(tmp_path / "mine", "mine", "video", "cs", {"heldout": ("snippets", 6)}, [],
                    {"options": {"like": "cs"}, "heldout_chunks": [4, 2]})
    manifest = json.loads((data / MANIFEST).read_text())
    (data / MANIFEST).write_text(json.dumps({**manifest, "classes": None}))  # a video may record no class list
    folders = _models(tmp_path, same_segmentation=True)
    cfg = load_params(tiny_params({"device": "cpu"})).evaluate
    metrics, info = evaluate_experiment("cs2mine", data, folders, "cs", "mine", cfg, torch.device("cpu"),
                                        tmp_path / "eval", tmp_path / "figures")
    assert set(metrics) == {"sup_reproj", "boot_reproj", "self_reproj", "zero_reproj", "changed_share", "n_heldout"}
    assert metrics["n_heldout"] == 6 and metrics["changed_share"] == 0.0  # the same segmentation net twice
    split = PreparedSplit(data, unlabelled.HELDOUT)
    zero = np.mean([float(unlabelled.reprojection_error(
        torch.from_numpy(split[i].images).permute(0, 3, 1, 2).float().div(255.0)[None],
        torch.from_numpy(split[i].intrinsics)[None]).mean()) for i in range(len(split))])
    assert metrics["zero_reproj"] == pytest.approx(zero, rel=1e-6)
    assert 0 < metrics["boot_reproj"] and metrics["sup_reproj"] != metrics["boot_reproj"]  # other depth nets
    section = info["unlabelled"]
    assert section["chunks"] == [4, 2] and [c["snippets"] for c in section["trajectory"]["chunks"]] == [4, 2]
    assert section["depth_scale"] == {"sup": 1.0, "boot": 1.0, "self": 1.0}  # no focal length recorded
    classes = section["changed_by_class"]
    assert set(classes) <= set(CITYSCAPES_11) and all(c["changed"] == 0.0 for c in classes.values())
    assert sum(c["pixels"] for c in classes.values()) == 6 * 32 * 64
    assert info["segmentation"] == {} and info["depth"] == {} and "n_test" not in info["data"]
    assert info["training"]["boot"]["data"] == "data/prepared/mine"
    sizes = {Path(f["path"]).name: Image.open(f["path"]).size for f in info["figures"]}
    w, h = figures.figure_size(2, 6, 0.5, figures.legend_height(11 + 1))  # tiny: figure_samples 2
    assert sizes["heldout.png"] == (round(w * figures.DPI), round(h * figures.DPI))
    side = round(figures.TRAJECTORY_IN * figures.DPI)
    assert sizes["trajectory.png"] == (side, side)


def test_changed_share_counts_the_pixels_the_two_nets_label_otherwise(tmp_path, tiny_params):
    data = _prepare(tmp_path / "mine", "mine", "video", "cs", {"heldout": ("snippets", 3)}, [],
                    {"options": {"like": "cs"}})
    folders = _models(tmp_path, same_segmentation=False)
    cfg = load_params(tiny_params({"device": "cpu"})).evaluate
    metrics, info = evaluate_experiment("cs2mine", data, folders, "cs", "mine", cfg, torch.device("cpu"),
                                        tmp_path / "eval", tmp_path / "figures")
    nets = {name: load_model(folders[name] / "seg.pt")[0].eval() for name in ("sup", "boot")}
    split = PreparedSplit(data, unlabelled.HELDOUT)
    with torch.inference_mode():
        middles = torch.from_numpy(np.stack([split[i].images[1] for i in range(3)])).permute(0, 3, 1, 2)
        sup, boot = (nets[n](middles.float() / 255.0)[0].argmax(1) for n in ("sup", "boot"))
    assert metrics["changed_share"] == pytest.approx(100.0 * float((sup != boot).float().mean()))
    assert 0 < metrics["changed_share"] < 100
    for c, entry in info["unlabelled"]["changed_by_class"].items():
        k = CITYSCAPES_11.index(c)
        assert entry["pixels"] == int((sup == k).sum())
        assert entry["changed"] == pytest.approx(100.0 * float((boot[sup == k] != k).float().mean()))
    assert info["unlabelled"]["chunks"] == [3] and len(info["unlabelled"]["trajectory"]["chunks"]) == 1
    with pytest.raises(ValueError, match=r"sup/seg.pt: records no classes, and 'cs416' is no paper dataset"):
        evaluate_experiment("cs2mine", data, folders, "cs416", "mine", cfg, torch.device("cpu"), tmp_path / "eval",
                            tmp_path / "figures")  # checkpoints that predate stage 1's class record


def test_a_labelled_dataset_of_another_name_is_scored_by_its_family(tmp_path, tiny_params):
    """kfar: the KITTI world prepared under another name (family k: the Eigen protocol), with a test split and a
    held-out one, tested with nets supervised on cs416, whose checkpoints record their classes: the usual sections
    run, and the unlabelled one beside them."""
    data = _prepare(tmp_path / "kfar", "kfar", "synthetic", "k", {"test": ("test", 2), "heldout": ("snippets", 3)},
                    CITYSCAPES_11, {"options": {"world": "k"}})
    folders = _models(tmp_path, same_segmentation=False, extra={"classes": list(CITYSCAPES_11), FOCAL_KEY: 100.0})
    cfg = load_params(tiny_params({"device": "cpu"})).evaluate
    metrics, info = evaluate_experiment("cs2kfar", data, folders, "cs416", "kfar", cfg, torch.device("cpu"),
                                        tmp_path / "eval", tmp_path / "figures")
    assert info["depth"]["protocol"].startswith("eigen") and metrics["n_test"] == 2
    assert {"sup_miou", "boot_miou", "sup_abs_rel", "boot_abs_rel", "boot_reproj", "changed_share"} <= set(metrics)
    assert info["segmentation"]["mapping"] == "cs416 and kfar share one class list; all 11 evaluated"
    fx = PreparedSplit(data, unlabelled.HELDOUT).median_focal()  # each depth seen through the held-out camera
    assert info["unlabelled"]["depth_scale"] == pytest.approx(dict.fromkeys(("sup", "boot", "self"), 100.0 / fx))
    assert {Path(f["path"]).name for f in info["figures"]} == {"qualitative.png", "depth.png", "heldout.png",
                                                               "trajectory.png"}
