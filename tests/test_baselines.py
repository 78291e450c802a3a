"""Trivial baselines through the real evaluation code: known values computed by hand, and the sign convention."""
import math

import numpy as np
import pytest
import torch

from bss.evaluate.baselines import ConstantDepth, ConstantVelocity, ZeroMotion
from bss.evaluate.depth import DepthMeter, DepthProtocol, disp_to_depth
from bss.evaluate.odometry import predict_windows, sequence_ate
from bss.geometry import pose_vec2mat

NO_CROP = DepthProtocol("outdoor", 1e-3, 80.0, False)
CPU = torch.device("cpu")


@pytest.mark.parametrize("batch", [1, 3])
def test_constant_depth_has_dispnets_output_shape(batch):
    disps = ConstantDepth()(torch.rand(batch, 3, 4, 6)).disps
    assert len(disps) == 1 and disps[0].shape == (batch, 1, 4, 6) and torch.equal(disps[0], torch.ones(batch, 1, 4, 6))


def test_constant_depth_abs_rel_is_every_pixel_at_the_median_gt_depth():
    images = torch.zeros(2, 3, 2, 3)
    disp = ConstantDepth()(images).disps[0]
    gts = [np.array([[1.0, 2.0, 0.0], [4.0, 8.0, 100.0]]),  # 0: no measurement, 100 > 80: outside the caps
           np.full((2, 3), 5.0)]
    meter = DepthMeter(NO_CROP)
    for j, gt in enumerate(gts):
        meter.update(gt, disp_to_depth(disp[j:j + 1], gt.shape)[0])
    result = meter.result()
    # image 1: valid 1, 2, 4, 8, median 3: |1-3|/1, |2-3|/2, |4-3|/4, |8-3|/8; image 2: exact (all at 5)
    assert result["abs_rel"] == pytest.approx(((2 + 1 / 2 + 1 / 4 + 5 / 8) / 4 + 0.0) / 2)
    assert result["scale"] == pytest.approx((3.0 + 5.0) / 2)  # median gt / median of ones
    # image 1's ratios max(gt/pred, pred/gt): 3, 1.5, 4/3, 8/3 -> none below 1.25, two below 1.25^2
    assert (result["a1"], result["a2"]) == pytest.approx(((0 + 1.0) / 2, (2 / 4 + 1.0) / 2))


def _c2w(steps: torch.Tensor, start: torch.Tensor | None = None) -> np.ndarray:
    """Camera-to-world (N, 4, 4) float64: C_0 = start (identity by default), C_{i+1} = C_i @ pose_vec2mat(step_i)."""
    poses = [torch.eye(4, dtype=torch.float64) if start is None else start]
    for step in pose_vec2mat(steps.double()):
        poses.append(poses[-1] @ step)
    return torch.stack(poses).numpy()


def _ate(net: torch.nn.Module, c2w: np.ndarray, snippet: int = 5) -> np.ndarray:
    """Per-snippet ATE of a pose net on a sequence, as evaluate_odometry computes it (frames are never looked at)."""
    windows = predict_windows({"net": net}, lambda i: np.zeros((4, 4, 3), np.uint8), len(c2w), CPU, batch_size=2)
    return sequence_ate(windows["net"], c2w, snippet)


def test_constant_velocity_moves_the_camera_forward():
    """T_{c->c+1} maps a point 5 ahead of the centre camera to 4 ahead of the next one (it moved 1 forward)."""
    to_prev, to_next = pose_vec2mat(ConstantVelocity()(torch.zeros(1, 3, 3, 4, 4))[0])
    point = torch.tensor([0.0, 0.0, 5.0, 1.0])
    assert torch.equal(to_next @ point, torch.tensor([0.0, 0.0, 4.0, 1.0]))
    assert torch.equal(to_prev @ point, torch.tensor([0.0, 0.0, 6.0, 1.0]))
    assert torch.equal(ZeroMotion()(torch.zeros(2, 3, 3, 4, 4)), torch.zeros(2, 2, 6))


def test_zero_motion_ate_on_a_straight_line_is_the_paths_size():
    step = 0.5
    c2w = _c2w(torch.tensor([[0.0, 0.0, step, 0.0, 0.0, 0.0]]).repeat(6, 1))  # 7 frames along +z
    # every snippet: positions 0, 0.5, 1, 1.5, 2 against all-zero; scale 0 -> sqrt(sum |gt|^2) / 5
    expected = step * math.sqrt(0 + 1 + 4 + 9 + 16) / 5
    np.testing.assert_allclose(_ate(ZeroMotion(), c2w), expected, rtol=1e-12)


def test_constant_velocity_ate_is_zero_straight_ahead_and_positive_when_turning():
    straight = _c2w(torch.tensor([[0.0, 0.0, 0.7, 0.0, 0.0, 0.0]]).repeat(8, 1))
    np.testing.assert_allclose(_ate(ConstantVelocity(), straight), 0.0, atol=1e-12)  # the LS scale fits 0.7
    turning = _c2w(torch.tensor([[0.0, 0.0, 0.7, 0.0, 0.2, 0.0]]).repeat(8, 1))  # yaw 0.2 rad per frame
    errors = _ate(ConstantVelocity(), turning)
    assert errors.shape == (5,) and (errors > 0.01).all()
    # the turn is the same at every frame, so every snippet's error is the same
    np.testing.assert_allclose(errors, errors[0], rtol=1e-9)
    assert (errors < _ate(ZeroMotion(), turning)).all()  # going straight beats standing still on a gentle turn


def test_zero_motion_ate_is_the_paths_size_on_any_trajectory():
    start = pose_vec2mat(torch.tensor([[3.1, -0.4, 17.3, 0.05, 1.1, -0.02]], dtype=torch.float64))[0]
    c2w = _c2w(torch.tensor([[0.01, 0.0, 0.5, 0.0, 0.03, 0.0]]).repeat(6, 1), start).astype(np.float32)  # as stored
    positions = [np.linalg.inv(c2w[s].astype(np.float64)) @ c2w[s:s + 5].astype(np.float64) for s in range(3)]
    expected = [np.sqrt(np.sum(p[:, :3, 3] ** 2)) / 5 for p in positions]
    np.testing.assert_allclose(_ate(ZeroMotion(), c2w), expected, rtol=1e-6)
