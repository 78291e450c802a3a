"""The semantic-consistency diagnostic (bss.evaluate.consistency) on hand-made snippets with known answers."""
from __future__ import annotations

import math

import pytest
import torch

from bss.data.classes import VOID
from bss.evaluate.consistency import MOTION_BIN, ConsistencyMeter, adjacent_pairs, snippet_consistency

H, W = 4, 16
FX, Z, BASELINE = 10.0, 5.0, 1.0  # a wall 5 m away, the camera 1 m to the right per frame: 10 * 1 / 5 = 2 px
SHIFT = 2


def camera_row(frames: int = 3, baseline: float = BASELINE) -> tuple[torch.Tensor, torch.Tensor]:
    """(poses (T, 4, 4) camera-to-world stepping `baseline` metres along x, K (3, 3))."""
    poses = torch.eye(4, dtype=torch.float64).repeat(frames, 1, 1)
    poses[:, 0, 3] = torch.arange(frames, dtype=torch.float64) * baseline
    K = torch.tensor([[FX, 0.0, (W - 1) / 2], [0.0, FX, (H - 1) / 2], [0.0, 0.0, 1.0]], dtype=torch.float64)
    return poses, K


def wall_labels(frames: int = 3) -> torch.Tensor:
    """(T, H, W) stripes 4 px wide painted on the wall, so they move SHIFT px left per frame."""
    u = torch.arange(W)
    return torch.stack([((u + SHIFT * k) // 4 % 3).expand(H, W) for k in range(frames)]).to(torch.uint8)


def test_adjacent_pairs_are_both_directions_of_neighbours():
    assert adjacent_pairs(3) == [(0, 1), (1, 0), (1, 2), (2, 1)]
    assert adjacent_pairs(2) == [(0, 1), (1, 0)]


def test_identical_frames_never_disagree_and_do_not_move():
    gen = torch.Generator().manual_seed(0)
    frame = torch.randint(0, 5, (H, W), generator=gen, dtype=torch.uint8)
    gt = frame.repeat(3, 1, 1)
    gt[:, 0, :3] = VOID  # 3 unlabelled pixels per frame
    teacher = torch.randint(0, 5, (H, W), generator=gen).repeat(3, 1, 1)  # wrong in places, the same in all
    poses = torch.eye(4, dtype=torch.float64).repeat(3, 1, 1)
    _, K = camera_row()
    c = snippet_consistency(torch.full((3, H, W), Z), poses, K, gt, teacher)
    assert c.labelled == 4 * (H * W - 3) and c.disagree == c.target_right == c.neighbour_right == 0
    assert c.warp_checked == c.labelled and c.warp_wrong == 0
    assert c.vote_pixels == H * W - 3 and c.outvoted == 0
    torch.testing.assert_close(c.motion, torch.zeros(c.labelled, dtype=torch.float64), atol=1e-12, rtol=0)


def test_wrong_middle_frame_is_outvoted_by_right_neighbours():
    """Frame 2 of 3 is wrong on 4 columns: both its neighbours (right there) outvote it. The directed pair
    counts stay symmetric: each disagreement is counted once with the wrong frame as target, once as neighbour."""
    poses, K = camera_row()
    gt = wall_labels()
    teacher = gt.long().clone()
    teacher[1, :, 6:10] = 3  # a class the wall does not have
    c = snippet_consistency(torch.full((3, H, W), Z), poses, K, gt, teacher)
    visible = H * (W - SHIFT)  # per pair: the columns that the neighbour also sees
    assert c.labelled == 4 * visible and c.warp_checked == c.labelled and c.warp_wrong == 0
    block = H * 4
    assert (c.disagree, c.target_right, c.neighbour_right) == (4 * block, 2 * block, 2 * block)
    assert (c.vote_pixels, c.outvoted, c.vote_target_right, c.vote_neighbours_right) == (
        H * (W - 2 * SHIFT), block, 0, block)
    torch.testing.assert_close(c.motion, torch.full((c.labelled,), float(SHIFT), dtype=torch.float64))
    assert torch.equal(c.voted, gt[1:2].long())  # the vote puts the right class back on all 4 columns
    meter = ConsistencyMeter(H, W)
    meter.update(c)
    meter.update(c)  # percentages do not change with a second copy; counts double
    r = meter.result()
    assert r["disagree"] == pytest.approx(100 * 4 * block / (4 * visible))
    assert r["target_right"] == r["neighbour_right"] == pytest.approx(50.0) and r["gain"] == 0.0
    assert r["outvoted"] == pytest.approx(100 * block / (H * (W - 2 * SHIFT)))
    assert (r["vote_target_right"], r["vote_neighbours_right"], r["vote_gain"]) == (0.0, 100.0, 100.0)
    assert r["warp_error"] == 0.0 and r["pixels"] == 2 * c.labelled and r["snippets"] == 2
    assert r["motion_px_median"] == pytest.approx(SHIFT, abs=MOTION_BIN / 2)
    assert r["motion_px_p90"] == pytest.approx(SHIFT, abs=MOTION_BIN / 2)


def test_wrong_end_frame_outvotes_a_right_middle_frame():
    """Only frame 1 is wrong: where the middle frame sees it and frame 3 alike, the vote is a tie, not outvoted;
    where frames 1 and 3 are both wrong alike, they outvote a right middle frame (vote_target_right)."""
    poses, K = camera_row()
    gt = wall_labels()
    teacher = gt.long().clone()
    teacher[0, :, 8:12] = 3  # frame 1's columns 8..11 = frame 2's 6..9 = frame 3's 4..7
    assert snippet_consistency(torch.full((3, H, W), Z), poses, K, gt, teacher).outvoted == 0
    teacher[2, :, 4:8] = 3
    c = snippet_consistency(torch.full((3, H, W), Z), poses, K, gt, teacher)
    assert (c.outvoted, c.vote_target_right, c.vote_neighbours_right) == (H * 4, H * 4, 0)
    expected = gt[1].long().clone()
    expected[:, 6:10] = 3  # the right middle frame, relabelled by the vote where both ends are wrong alike
    assert torch.equal(c.voted, expected[None])


def test_occlusion_shows_in_the_warp_error():
    """A post 2.5 m away in front of the wall: warping the neighbour's ground truth with the wall's depth reads
    the post where the wall is hidden in the neighbour."""
    poses, K = camera_row()
    gt = wall_labels()
    depth = torch.full((3, H, W), Z)
    post = 4  # its label; 2 columns wide in frame 2, at twice the wall's motion per frame
    gt[1, :, 7:9], depth[1, :, 7:9] = post, Z / 2
    gt[0, :, 11:13], depth[0, :, 11:13] = post, Z / 2
    gt[2, :, 3:5], depth[2, :, 3:5] = post, Z / 2
    c = snippet_consistency(depth, poses, K, gt, gt.long())
    assert c.warp_wrong > 0 and c.warp_wrong == c.disagree
    assert c.target_right == c.disagree and c.neighbour_right == 0  # the teacher is the truth here
    assert c.motion.max() == pytest.approx(2 * SHIFT)


def test_depth_zero_is_not_counted_and_infinity_moves_with_rotation_only():
    poses, K = camera_row()
    gt = wall_labels()
    depth = torch.full((3, H, W), math.inf)
    depth[:, :, :2] = 0.0  # no measurement
    c = snippet_consistency(depth, poses, K, gt, gt.long())
    # at infinity the 1 m steps do not move anything: every measured pixel stays put, valid in every pair
    assert c.labelled == 4 * H * (W - 2)
    torch.testing.assert_close(c.motion, torch.zeros(c.labelled, dtype=torch.float64), atol=1e-9, rtol=0)
    # the stripes do move with the camera, so the warp (correctly) calls the moving labels wrong
    assert c.warp_wrong == c.disagree > 0
    # a yaw of atan(1/10) turns the principal ray by FX * tan = 1 px at infinity
    turned = poses.clone()
    angle = math.atan(1 / FX)
    turned[1, :3, :3] = torch.tensor([[math.cos(angle), 0, math.sin(angle)], [0, 1, 0],
                                      [-math.sin(angle), 0, math.cos(angle)]], dtype=torch.float64)
    depth = torch.full((3, H, W), math.inf)
    meter = ConsistencyMeter(H, W)
    meter.update(snippet_consistency(depth, turned, K, gt, gt.long()))
    assert 0.5 < meter.result()["motion_px_median"] < 1.6


def test_bad_input_names_the_argument():
    poses, K = camera_row()
    gt = wall_labels()
    depth = torch.full((3, H, W), Z)
    with pytest.raises(ValueError, match=r"teacher: expected a tensor of shape \(3, 4, 16\), got \(3, 4, 15\)"):
        snippet_consistency(depth, poses, K, gt, gt[..., :-1].long())
    with pytest.raises(ValueError, match="poses: expected a tensor of shape"):
        snippet_consistency(depth, poses[:2], K, gt, gt.long())
    with pytest.raises(ValueError, match="at least 2 frames"):
        snippet_consistency(depth[:1], poses[:1], K, gt[:1], gt[:1].long())
    depth[0, 0, 0] = -1.0
    with pytest.raises(ValueError, match="depth: expected metres >= 0"):
        snippet_consistency(depth, poses, K, gt, gt.long())


def test_meter_quantiles_and_empty_results():
    meter = ConsistencyMeter(H, W)
    r = meter.result()
    assert math.isnan(r["disagree"]) and math.isnan(r["gain"]) and math.isnan(r["motion_px_median"])
    poses, K = camera_row()
    counts = snippet_consistency(torch.full((3, H, W), Z), poses, K, wall_labels(), wall_labels().long())
    counts.motion = torch.arange(1, 11, dtype=torch.float64)  # 1..10 px: median 5, p90 9 (nearest rank)
    meter.update(counts)
    assert meter.motion_quantile(0.5) == pytest.approx(5.0, abs=MOTION_BIN / 2)
    assert meter.motion_quantile(0.9) == pytest.approx(9.0, abs=MOTION_BIN / 2)
    assert meter.result()["disagree"] == 0.0 and math.isnan(meter.result()["target_right"])


def test_evaluator_scores_the_teacher_on_the_probe_split(tmp_path, tiny_data, tiny_params):
    """evaluate_consistency on a rendered probe split equals the diagnostic applied by hand to the same frames
    (sky at infinity), and adds nothing when the test data has no probe split."""
    import dataclasses

    import numpy as np

    from bss.config import load_params
    from bss.data.snippets import PreparedSplit
    from bss.evaluate.experiment import Setting, evaluate_consistency
    from bss.nets import build_model, load_model, save_model

    cfg = {"num_classes": 11, "width": 0.0625}
    torch.manual_seed(0)  # an untrained teacher: wrong often enough that every count has pixels
    save_model(tmp_path / "sup" / "seg.pt", build_model("adapnet", **cfg), "adapnet", cfg)
    data = tiny_data("k", splits={"test": 2, "probe": 2}, height=32, width=96, camera=True)
    setting = Setting.of("cs2k", data, "cs", "k", load_params(tiny_params({"device": "cpu"})).evaluate,
                         torch.device("cpu"), tmp_path / "out", tmp_path / "fig")
    with torch.inference_mode():
        section = evaluate_consistency(setting, {"sup": tmp_path / "sup", "boot": None})
        model, _ = load_model(tmp_path / "sup" / "seg.pt", arch="adapnet", map_location="cpu")
        model.eval()
        meter = ConsistencyMeter(32, 96)
        split = PreparedSplit(data, "probe")
        middles = {"teacher": [], "voted": [], "truth": []}
        for i in range(len(split)):
            s = split[i]
            teacher = model(torch.from_numpy(s.images).permute(0, 3, 1, 2).float() / 255)[0].argmax(1)
            depth = torch.from_numpy(np.where(s.depth > 0, s.depth, np.inf))
            counts = snippet_consistency(depth, torch.from_numpy(s.poses), torch.from_numpy(s.intrinsics),
                                         torch.from_numpy(s.labels), teacher)
            meter.update(counts)
            middles["teacher"].append(teacher[1:-1].numpy())
            middles["voted"].append(counts.voted.numpy())
            middles["truth"].append(s.labels[1:-1].astype(np.int64))
    expected = meter.result()
    truth = np.concatenate(middles["truth"])

    def mean_iou(pred):  # cs and k share their 11 classes, all evaluated; classes in neither pred nor truth skipped
        labelled = truth != VOID
        ious = [((pred == c) & (truth == c)).sum() / (((pred == c) | (truth == c)) & labelled).sum()
                for c in range(11) if (((pred == c) | (truth == c)) & labelled).any()]
        return 100 * float(np.mean(ious))

    teacher_miou, voted_miou = (mean_iou(np.concatenate(middles[k])) for k in ("teacher", "voted"))
    assert section.metrics["consistency_vote_miou_teacher"] == pytest.approx(teacher_miou)
    assert section.metrics["consistency_vote_miou_voted"] == pytest.approx(voted_miou)
    assert section.metrics["consistency_vote_miou_gain"] == pytest.approx(voted_miou - teacher_miou)
    assert voted_miou != teacher_miou  # the untrained teacher is outvoted somewhere
    assert section.metrics["n_probe"] == 2 and section.info["pixels"] == expected["pixels"] > 0
    for key in ("disagree", "target_right", "neighbour_right", "gain", "warp_error"):
        assert section.metrics[f"consistency_{key}"] == pytest.approx(expected[key])
    assert section.metrics["probe_motion_px_median"] == expected["motion_px_median"] > 0
    assert expected["outvoted"] > 0 and set(section.info["metrics"]) <= set(section.metrics)
    # the tiny k world has a camera: probe_clean holds the same snippets through a perfect camera
    clean = PreparedSplit(data, "probe_clean")
    assert len(clean) == len(split)
    for i in range(len(split)):
        a, b = split[i], clean[i]
        assert np.array_equal(a.depth, b.depth) and np.array_equal(a.labels, b.labels)
        assert np.array_equal(a.poses, b.poses) and not np.array_equal(a.images, b.images)
    assert 0 <= section.metrics["consistency_clean_outvoted"] <= 100
    assert np.isfinite(section.metrics["consistency_clean_vote_miou_gain"])
    setting = dataclasses.replace(setting, sizes={"test": 2})
    empty = evaluate_consistency(setting, {"sup": tmp_path / "sup", "boot": None})
    assert empty.metrics == {} and empty.checkpoints == {}


def test_report_table_appears_only_with_probe_metrics():
    from bss.report import tables

    info = {"test": "k", "data": {"dataset": "k", "source": "synthetic", "width": 192, "height": 64, "n_test": 64}}
    metrics = {"n_probe": 32, "probe_motion_px_median": 2.13, "probe_motion_px_p90": 7.0,
               "consistency_disagree": 13.44, "consistency_target_right": 28.8, "consistency_neighbour_right": 28.9,
               "consistency_gain": 0.1, "consistency_vote_gain": -3.25, "consistency_vote_miou_teacher": 19.54,
               "consistency_vote_miou_gain": 0.204}
    assert tables.consistency_table({"cs2cs": {"metrics": {"n_test": 4}, "info": {}}}) is None
    reports = {"cs2k": {"metrics": metrics, "info": info}, "cs2cs": {"metrics": {"n_test": 4}, "info": {}}}
    table = tables.consistency_table(reports)
    row = table.frame.iloc[0]
    assert len(table.frame) == 1 and row["Method"] == "cs2k: teacher (sup)" and row["Test"] == "k"
    assert (row["Snippets"], row["Motion px (median)"], row["Disagree %"], row["Gain pp"]) == (32, 2.1, 13.4, 0.1)
    assert (row["Middle-frame mIoU"], row["Vote mIoU gain pp"]) == (19.5, 0.2)
    cells = [c.strip() for c in table.markdown.splitlines()[2].split("|")]
    assert "+0.1" in cells and "-3.2" in cells and "—" in cells  # signed gains; absent metrics a dash
    assert [t.name for t in tables.build_tables(reports)][-1] == "consistency"
