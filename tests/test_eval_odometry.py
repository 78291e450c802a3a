"""ATE as SfMLearner: first-frame alignment, least-squares scale, /N; 5-frame trajectories from 3-frame windows."""
import math

import numpy as np
import pytest
import torch

from bss.evaluate.odometry import (chain_windows, compute_ate, predict_windows, relative_to_first, sequence_ate,
                                   summarize)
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
