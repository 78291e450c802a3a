"""ATE as SfMLearner: first-frame alignment, least-squares scale, /N; 5-frame trajectories from 3-frame windows."""
import math

import numpy as np
import pandas as pd
import pytest
import torch

from bss.evaluate.odometry import (chain_windows, compute_ate, predict_windows, relative_pose_errors,
                                   relative_to_first, sequence_ate, summarize)
from bss.geometry import mat2pose_vec, pose_vec2mat


def test_ate_is_zero_up_to_offset_and_scale():
    gt = np.array([[0.0, 0, 0], [1, 1, 0], [2, 1, 1]])  # trajectories start at the origin (relative_to_first)
    pred = gt * 0.5 + 7.0  # offset first position, half the scale
    assert compute_ate(gt, pred) == pytest.approx(0.0, abs=1e-12)


def test_ate_least_squares_scale_by_hand():
    gt = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    pred = np.array([[0.0, 0, 0], [2, 0, 0], [0, 0, 0]])
    # s = sum(gt * pred) / sum(pred^2) = 2 / 4; residual s*pred - gt = (0,0,0), (0,0,0), (0,-1,0)
    assert compute_ate(gt, pred) == pytest.approx(math.sqrt(1.0) / 3)
    orthogonal = np.array([[0.0, 0, 0], [0, 0, 1], [0, 0, 2]])  # s = 0: error is |gt| / N
    assert compute_ate(gt, orthogonal) == pytest.approx(math.sqrt(2.0) / 3)


def test_ate_shape_check():
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        compute_ate(np.zeros((3, 3)), np.zeros((4, 3)))


def _trajectory(n, seed=0):
    """n camera-to-world poses along a wiggly forward path."""
    gen = torch.Generator().manual_seed(seed)
    steps = torch.cat([0.05 * torch.randn(n, 3, generator=gen) + torch.tensor([0.0, 0.0, 1.0]),
                       0.05 * torch.randn(n, 3, generator=gen)], dim=1).double()
    poses = [torch.eye(4, dtype=torch.float64)]
    for step in pose_vec2mat(steps)[1:]:
        poses.append(poses[-1] @ step)
    return torch.stack(poses)


def _windows_from(c2w):
    """Ideal pose-net matrices T_{c->c-1}, T_{c->c+1} for windows (i, i+1, i+2): T_{c->s} = C_s^-1 C_c."""
    inv = torch.linalg.inv(c2w)
    return torch.stack([torch.stack([inv[i] @ c2w[i + 1], inv[i + 2] @ c2w[i + 1]]) for i in range(len(c2w) - 2)])


def test_chaining_windows_0_1_2_and_2_3_4_recovers_the_5_frame_trajectory():
    c2w = _trajectory(5)
    windows = _windows_from(c2w)  # (3, 2, 4, 4); snippet uses windows 0 and 2
    chained = chain_windows(torch.stack([windows[0], windows[2]])[None])[0]
    expected = relative_to_first(c2w.numpy())
    np.testing.assert_allclose(chained.numpy(), expected, atol=1e-10)
    assert torch.equal(chained[0], torch.eye(4, dtype=torch.float64))


def test_sequence_ate_one_snippet_per_start_frame_and_scale_free():
    c2w = _trajectory(9, seed=1)
    windows = _windows_from(c2w)
    errors = sequence_ate(windows, c2w.numpy(), snippet=5)
    assert errors.shape == (5,)
    np.testing.assert_allclose(errors, 0.0, atol=1e-10)
    shrunk = windows.clone()
    shrunk[..., :3, 3] *= 0.3  # a monocular net's unknown scale: removed by the least-squares scale
    np.testing.assert_allclose(sequence_ate(shrunk, c2w.numpy(), snippet=5), 0.0, atol=1e-10)
    noisy = windows.clone()
    noisy[..., :3, 3] += 0.1
    assert (sequence_ate(noisy, c2w.numpy(), snippet=5) > 0).all()
    stats = summarize([1.0, 3.0])
    assert stats == {"mean": 2.0, "std": 1.0, "n": 2}


def test_sequence_ate_checks():
    c2w = _trajectory(6).numpy()
    with pytest.raises(ValueError, match="odd"):
        sequence_ate(torch.zeros(4, 2, 4, 4), c2w, snippet=4)
    with pytest.raises(ValueError, match="N-2"):
        sequence_ate(torch.zeros(3, 2, 4, 4), c2w, snippet=5)


class _FakePoseNet(torch.nn.Module):
    """Returns, for each window, the true 6-DoF vectors looked up by the frames' first pixel (frame index)."""

    def __init__(self, vectors):
        super().__init__()
        self.vectors = vectors

    def forward(self, frames):
        assert frames.shape[1:3] == (3, 3)
        first = (frames[:, 0, 0, 0, 0] * 255).round().long()
        return self.vectors[first]


def test_predict_windows_reads_each_frame_once_and_batches_windows():
    c2w = _trajectory(7, seed=2)
    windows = _windows_from(c2w)
    vectors = mat2pose_vec(windows.reshape(-1, 4, 4).float()).reshape(-1, 2, 6)
    calls = []

    def load_frame(i):
        calls.append(i)
        return np.full((4, 4, 3), i, np.uint8)

    out = predict_windows({"a": _FakePoseNet(vectors)}, load_frame, 7, torch.device("cpu"), batch_size=2)
    assert sorted(calls) == list(range(7))
    assert out["a"].shape == (5, 2, 4, 4)
    np.testing.assert_allclose(out["a"].numpy(), windows.numpy(), atol=1e-5)


def test_relative_pose_errors_by_hand():
    """Rotation error = angle of R_pred^T R_true; direction error = angle between translations, scale-free."""
    true = pose_vec2mat(torch.tensor([[0.0, 0.0, 2.0, 0.0, 0.0, math.radians(10.0)],
                                      [1.0, 0.0, 0.0, math.radians(4.0), 0.0, 0.0]], dtype=torch.float64))
    pred = pose_vec2mat(torch.tensor([[0.0, 0.5, 0.5, 0.0, 0.0, math.radians(3.0)],  # 45 deg off, 7 deg short
                                      [3.0, 0.0, 0.0, math.radians(4.0), 0.0, 0.0]],  # exact up to scale
                                     dtype=torch.float64))
    rotation, direction = relative_pose_errors(pred, true)
    assert rotation.tolist() == pytest.approx([7.0, 0.0], abs=1e-6)
    assert direction.tolist() == pytest.approx([45.0, 0.0], abs=1e-6)
    zero = torch.eye(4, dtype=torch.float64).expand(2, 4, 4)
    rotation, direction = relative_pose_errors(zero, true)
    assert rotation.tolist() == pytest.approx([10.0, 4.0], abs=1e-6)  # the true rotation's own size
    assert torch.isnan(direction).all()  # no translation, no direction
    with pytest.raises(ValueError, match=r"\(N, 4, 4\)"):
        relative_pose_errors(zero[:1], true)


def test_rotation_spread_by_hand():
    """Spread = RMS angle from each column's mean rotation: yaws of +-3 deg about one axis have mean 0 and
    spread 3; a constant column has spread 0 wherever it points; each column has its own mean."""
    from bss.evaluate.odometry import rotation_spread_deg

    def yaws(*degrees):
        return pose_vec2mat(torch.tensor([[0.0] * 4 + [math.radians(d), 0.0] for d in degrees],
                                         dtype=torch.float64))[:, :3, :3]

    spread_3 = torch.stack([yaws(3.0, 7.0), yaws(-3.0, 7.0)])  # (N=2, P=2): column 0 varies, column 1 is constant
    assert rotation_spread_deg(spread_3) == pytest.approx(3.0 / math.sqrt(2.0), rel=1e-9)  # RMS of (3, 0, 3, 0)
    assert rotation_spread_deg(torch.stack([yaws(7.0, -2.0)] * 5)) == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(ValueError, match=r"\(N, P, 3, 3\)"):
        rotation_spread_deg(yaws(1.0))


def test_snippet_motion_evaluator_and_table(tmp_path, tiny_data, tiny_params):
    """evaluate_snippet_motion scores a pose net that outputs the true motion at zero error and the baselines
    at their hand-computed values on a rendered probe split; the diagnostic table shows each model's row."""
    from bss.config import load_params
    from bss.data.snippets import PreparedSplit
    from bss.evaluate.experiment import (Setting, _predict_snippet_motion, _true_snippet_motion,
                                         evaluate_snippet_motion)
    from bss.evaluate.odometry import rotation_angle_deg, rotation_spread_deg
    from bss.nets import build_model, save_model
    from bss.report import tables

    data = tiny_data("k", splits={"test": 2, "probe": 2}, height=32, width=96)
    split = PreparedSplit(data, "probe")
    true = torch.stack([torch.linalg.inv(torch.from_numpy(split[i].poses[j]).double())
                        @ torch.from_numpy(split[i].poses[1]).double() for i in range(2) for j in (0, 2)])
    cfg = {"width": 0.125}
    save_model(tmp_path / "boot" / "pose.pt", build_model("posenet", **cfg), "posenet", cfg)
    setting = Setting.of("cs2k", data, "cs", "k", load_params(tiny_params({"device": "cpu"})).evaluate,
                         torch.device("cpu"), tmp_path / "out", tmp_path / "fig")
    with torch.inference_mode():
        section = evaluate_snippet_motion(setting, {"boot": tmp_path / "boot", "self": None})
    m = section.metrics
    assert m["n_rpe"] == 4 and "self_rpe_rot_deg" not in m and "zero_rpe_dir_deg" not in m
    assert m["zero_rpe_rot_deg"] == pytest.approx(float(rotation_angle_deg(true[:, :3, :3]).mean()), rel=1e-5)
    assert m["cv_rpe_rot_deg"] == pytest.approx(m["zero_rpe_rot_deg"])
    forward = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)  # cv: +z to the previous frame, -z to the next
    signs = torch.tensor([1.0, -1.0, 1.0, -1.0], dtype=torch.float64)[:, None]
    cos = (true[:, :3, 3] * forward * signs).sum(1) / true[:, :3, 3].norm(dim=1)
    assert m["cv_rpe_dir_deg"] == pytest.approx(float(torch.rad2deg(torch.arccos(cos)).mean()), rel=1e-5)
    assert m["cv_rpe_dir_deg"] < 20.0 and m["boot_rpe_rot_deg"] >= 0.0  # the rendered drive goes ahead
    assert m["zero_rpe_rot_spread_deg"] == 0.0 and m["cv_rpe_rot_spread_deg"] == pytest.approx(0.0, abs=1e-5)
    assert m["true_rpe_rot_spread_deg"] == pytest.approx(rotation_spread_deg(true[:, :3, :3].reshape(2, 2, 3, 3)))

    class TruePose(torch.nn.Module):  # each probe snippet's true motion, in the order the evaluator asks
        calls = iter(range(2))

        def forward(self, frames):
            i = next(self.calls)
            return mat2pose_vec(true[2 * i:2 * i + 2].float()).unsqueeze(0)

    with torch.inference_mode():
        rotation, direction, rotations = _predict_snippet_motion(setting, split, {"true": TruePose()},
                                                               _true_snippet_motion(split))["true"]
    assert rotation.tolist() == pytest.approx([0.0] * 4, abs=0.05)
    assert rotations.shape == (2, 2, 3, 3)
    assert direction.tolist() == pytest.approx([0.0] * 4, abs=0.5)

    info = {"test": "k", "data": {"dataset": "k", "source": "synthetic", "width": 96, "height": 32, "n_test": 2}}
    table = tables.snippet_motion_table({"cs2k": {"metrics": m, "info": info},
                                         "cs2cs": {"metrics": {"n_test": 4}, "info": {}}})
    frame = table.frame.set_index("Method")
    assert list(frame.index) == ["cs2k: bootstrapped", "cs2k: zero motion", "cs2k: constant velocity (straight ahead)",
                                 "cs2k: true motion"]
    assert pd.isna(frame.loc["cs2k: true motion", "Rotation error °"])
    assert frame.loc["cs2k: true motion", "Rotation spread °"] == round(m["true_rpe_rot_spread_deg"], 2)
    assert frame.loc["cs2k: zero motion", "Rotation error °"] == round(m["zero_rpe_rot_deg"], 2)
    assert pd.isna(frame.loc["cs2k: zero motion", "Direction error °"])
    assert tables.snippet_motion_table({"cs2cs": {"metrics": {"n_test": 4}, "info": {}}}) is None
