"""bss.geometry: pose conversions, back-projection / projection (eq. 1), inverse warp and V, intrinsics.

Tests of eq. 1, p' ~ K T_{t->t'} D_t(p) K^-1 p, are named test_eq1_...; `intrinsics`, `device` and `dtype`
are the fixtures of tests/conftest.py."""
import math

import pytest
import torch

from bss.geometry import (
    BORDER_TOL,
    backproject,
    bilinear_sample,
    intrinsics_pyramid,
    inverse_warp,
    invert_pose,
    mat2pose_vec,
    pose_vec2mat,
    project,
    scale_intrinsics,
    transfer,
    valid_mask,
)


def rot(axis, angle, dtype=torch.float64):
    c, s = math.cos(angle), math.sin(angle)
    m = {"x": [[1, 0, 0], [0, c, -s], [0, s, c]], "y": [[c, 0, s], [0, 1, 0], [-s, 0, c]],
         "z": [[c, -s, 0], [s, c, 0], [0, 0, 1]]}[axis]
    return torch.tensor(m, dtype=dtype)


def pixel_grid(h, w, dtype, device):
    """(H, W, 2) integer pixel coordinates (x, y)."""
    y, x = torch.meshgrid(torch.arange(h, dtype=dtype, device=device), torch.arange(w, dtype=dtype, device=device),
                          indexing="ij")
    return torch.stack([x, y], -1)


class TestPoseVectors:
    def test_zero_vector_is_identity(self, dtype, device):
        eye = torch.eye(4, dtype=dtype, device=device).expand(2, 4, 4)
        assert torch.equal(pose_vec2mat(torch.zeros(2, 6, dtype=dtype, device=device)), eye)

    def test_sfmlearner_convention(self, dtype, device):
        vec = torch.tensor([[1.0, -2.0, 3.0, 0.3, -0.2, 0.5]], dtype=dtype, device=device)
        expected = torch.eye(4, dtype=dtype)
        expected[:3, :3] = rot("x", 0.3, dtype) @ rot("y", -0.2, dtype) @ rot("z", 0.5, dtype)  # R = Rx @ Ry @ Rz
        expected[:3, 3] = torch.tensor([1.0, -2.0, 3.0])  # translation applied after rotation
        torch.testing.assert_close(pose_vec2mat(vec)[0], expected.to(device))

    @pytest.mark.parametrize("batch", [1, 5])
    def test_round_trip(self, batch):
        vec = (torch.rand(batch, 6, dtype=torch.float64, generator=torch.Generator().manual_seed(batch)) * 2 - 1) * 1.5
        torch.testing.assert_close(mat2pose_vec(pose_vec2mat(vec)), vec)

    def test_invert_pose(self, dtype, device):
        mat = pose_vec2mat(torch.tensor([[0.5, -1.0, 2.0, 0.1, 0.7, -0.4]], dtype=dtype, device=device))
        torch.testing.assert_close(invert_pose(mat) @ mat, torch.eye(4, dtype=dtype, device=device)[None])

    def test_bad_shapes(self):
        with pytest.raises(ValueError, match=r"vec: expected shape \(B, 6\)"):
            pose_vec2mat(torch.zeros(2, 7))
        with pytest.raises(ValueError, match=r"mat: expected shape \(B, 4, 4\)"):
            mat2pose_vec(torch.zeros(3, 3))


class TestProjection:
    """Eq. 1: backproject lifts D_t(p) K^-1 p, project maps it through K T_{t->t'}."""

    @pytest.mark.parametrize("batch", [1, 3])
    def test_shapes(self, batch, intrinsics):
        K = intrinsics(batch)
        points = backproject(torch.ones(batch, 1, 5, 7, dtype=torch.float64), torch.linalg.inv(K))
        assert points.shape == (batch, 3, 5, 7)
        assert project(points, K, torch.eye(4, dtype=torch.float64).expand(batch, 4, 4)).shape == (batch, 5, 7, 2)

    def test_eq1_backproject_known_point(self, dtype, device, intrinsics):
        depth = torch.full((1, 1, 6, 8), 4.0, dtype=dtype, device=device)
        K = intrinsics(1, dtype=dtype, device=device)
        points = backproject(depth, torch.linalg.inv(K))
        # pixel (x=5, y=1): X = (5 - 3.5) * 4 / 10, Y = (1 - 2.5) * 4 / 12, Z = 4
        torch.testing.assert_close(points[0, :, 1, 5], torch.tensor([0.6, -0.5, 4.0], dtype=dtype, device=device))

    def test_eq1_project_inverts_backproject(self, dtype, device, intrinsics):
        depth = torch.rand(2, 1, 5, 7, dtype=dtype, device=device) + 1.0
        K = intrinsics(2, dtype=dtype, device=device)
        eye = torch.eye(4, dtype=dtype, device=device).expand(2, 4, 4)
        coords = project(backproject(depth, torch.linalg.inv(K)), K, eye)
        torch.testing.assert_close(coords, pixel_grid(5, 7, dtype, device).expand(2, 5, 7, 2))

    def test_eq1_x_translation_shifts_by_fx_tx_over_z(self, dtype, device, intrinsics):
        # Constant depth Z = 5, T_{t->t'} = pure translation tx = 1 along x, fx = 10: p'_x = x + fx tx / Z = x + 2.
        h, w, z, tx = 4, 9, 5.0, 1.0
        K = intrinsics(1, fx=10.0, dtype=dtype, device=device)
        T = pose_vec2mat(torch.tensor([[tx, 0.0, 0.0, 0.0, 0.0, 0.0]], dtype=dtype, device=device))
        depth = torch.full((1, 1, h, w), z, dtype=dtype, device=device)
        coords = project(backproject(depth, torch.linalg.inv(K)), K, T)
        torch.testing.assert_close(coords[0], pixel_grid(h, w, dtype, device) + torch.tensor(
            [10.0 * tx / z, 0.0], dtype=dtype, device=device))
        src = torch.rand(1, 3, h, w, dtype=dtype, device=device)
        warped, valid = inverse_warp(src, depth, T, K)
        torch.testing.assert_close(warped[..., : w - 2], src[..., 2:])
        assert valid[0, 0, :, : w - 2].eq(1).all() and valid[0, 0, :, w - 2 :].eq(0).all()
        assert warped[..., w - 2 :].eq(0).all()  # zeros outside V

    def test_eq1_points_behind_the_camera_are_invalid(self, intrinsics):
        K = intrinsics(1)
        T = pose_vec2mat(torch.tensor([[0.0, 0.0, -3.0, 0.0, 0.0, 0.0]], dtype=torch.float64))  # moves the plane behind
        depth = torch.full((1, 1, 6, 8), 2.0, dtype=torch.float64)
        coords = project(backproject(depth, torch.linalg.inv(K)), K, T)
        assert valid_mask(coords, 6, 8).sum() == 0

    def test_valid_mask_borders(self):
        # closed rectangle [0, W-1] x [0, H-1] (W = 5, H = 4), widened by BORDER_TOL for float32 rounding
        corners = [[0.0, 0.0], [4.0, 3.0], [-1e-5, 1.0], [4.0 + 1e-5, 1.0]]
        outside = [[-0.01, 1.0], [4.01, 1.0], [2.0, 3.5], [2.0, -0.5], [float("nan"), 1.0]]
        coords = torch.tensor(corners + outside, dtype=torch.float64).view(1, 1, 9, 2)
        assert valid_mask(coords, 4, 5).flatten().tolist() == [1] * 4 + [0] * 5
        assert BORDER_TOL < 0.01

    def test_eq1_gradcheck(self, intrinsics):
        gen = torch.Generator().manual_seed(3)
        depth = (torch.rand(1, 1, 4, 5, dtype=torch.float64, generator=gen) + 2.0).requires_grad_()
        vec = torch.tensor([[0.13, -0.07, 0.05, 0.02, -0.03, 0.04]], dtype=torch.float64, requires_grad=True)
        K = intrinsics(1)

        def eq1(depth, vec):
            return project(backproject(depth, torch.linalg.inv(K)), K, pose_vec2mat(vec))

        assert torch.autograd.gradcheck(eq1, (depth, vec))

    def test_eq1_transfer_of_several_depth_maps_equals_project_of_backproject(self, dtype, device, intrinsics):
        gen = torch.Generator().manual_seed(5)
        depth = (torch.rand(2, 3, 4, 5, generator=gen, dtype=dtype) * 4 + 1).to(device).requires_grad_()
        vec = (torch.rand(2, 6, generator=gen, dtype=dtype) * 0.2 - 0.1).to(device).requires_grad_()
        K = intrinsics(2, dtype=dtype, device=device)
        T = pose_vec2mat(vec)
        got = transfer(depth, K, T)  # (2, 3, 4, 5, 2): the 3 maps at once
        want = torch.stack([project(backproject(depth[:, s:s + 1], torch.linalg.inv(K)), K, T) for s in range(3)], 1)
        torch.testing.assert_close(got, want)
        g_got = torch.autograd.grad(got.square().sum(), (depth, vec), retain_graph=True)  # T is shared
        g_want = torch.autograd.grad(want.square().sum(), (depth, vec))
        for a, b in zip(g_got, g_want):
            torch.testing.assert_close(a, b)

    def test_eq1_transfer_rejects_points_behind_the_camera_and_passes_gradcheck(self, intrinsics):
        K = intrinsics(1)
        T = pose_vec2mat(torch.tensor([[0.0, 0.0, -3.0, 0.0, 0.0, 0.0]], dtype=torch.float64))
        depth = torch.tensor([2.0, 5.0], dtype=torch.float64).view(1, 2, 1, 1).expand(1, 2, 6, 8)
        coords = transfer(depth, K, T)  # the plane at 2 m moves behind the camera, the one at 5 m stays in front
        assert valid_mask(coords[:, 0], 6, 8).sum() == 0 and valid_mask(coords[:, 1], 6, 8).sum() > 0
        gen = torch.Generator().manual_seed(4)
        depth = (torch.rand(1, 2, 3, 4, dtype=torch.float64, generator=gen) + 2.0).requires_grad_()
        vec = torch.tensor([[0.13, -0.07, 0.05, 0.02, -0.03, 0.04]], dtype=torch.float64, requires_grad=True)
        assert torch.autograd.gradcheck(lambda d, v: transfer(d, K, pose_vec2mat(v)), (depth, vec))

    def test_bad_shapes(self, intrinsics):
        K = intrinsics(2)
        with pytest.raises(ValueError, match=r"depth: expected shape \(B, 1, H, W\)"):
            backproject(torch.ones(2, 2, 4, 4, dtype=torch.float64), K)
        with pytest.raises(ValueError, match="K_inv: expected batch size 2"):
            backproject(torch.ones(2, 1, 4, 4, dtype=torch.float64), K[:1])
        with pytest.raises(ValueError, match=r"T: expected shape \(B, 4, 4\)"):
            project(torch.ones(2, 3, 4, 4, dtype=torch.float64), K, torch.eye(3, dtype=torch.float64).expand(2, 3, 3))
        with pytest.raises(ValueError, match=r"depth_t: expected shape \(B, 1, 4, 5\)"):
            inverse_warp(torch.ones(2, 3, 4, 5), torch.ones(2, 1, 4, 4), torch.eye(4).expand(2, 4, 4), K.float())
        with pytest.raises(ValueError, match=r"coords: expected shape \(B, H, W, 2\)"):
            bilinear_sample(torch.ones(1, 3, 4, 4), torch.ones(1, 4, 4, 3))


class TestInverseWarp:
    """Eq. 1 with bilinear sampling of frame t' at p', and V."""

    @pytest.mark.parametrize("batch", [1, 3])
    def test_eq1_identity_pose_reproduces_source(self, batch, dtype, device, intrinsics):
        src = torch.rand(batch, 3, 6, 8, dtype=dtype, device=device)
        depth = torch.rand(batch, 1, 6, 8, dtype=dtype, device=device) + 0.5
        eye = torch.eye(4, dtype=dtype, device=device).expand(batch, 4, 4)
        warped, valid = inverse_warp(src, depth, eye, intrinsics(batch, dtype=dtype, device=device))
        assert warped.shape == src.shape and valid.shape == (batch, 1, 6, 8)
        assert valid.dtype == src.dtype and bool(valid.all())  # V keeps the last row and column
        torch.testing.assert_close(warped * valid, src * valid, atol=1e-5, rtol=0)

    def test_eq1_gradcheck(self, intrinsics):
        gen = torch.Generator().manual_seed(0)
        src = torch.rand(1, 2, 5, 6, dtype=torch.float64, generator=gen, requires_grad=True)
        depth = (torch.rand(1, 1, 5, 6, dtype=torch.float64, generator=gen) + 2.0).requires_grad_()
        vec = torch.tensor([[0.13, -0.07, 0.05, 0.02, -0.03, 0.04]], dtype=torch.float64, requires_grad=True)
        K = intrinsics(1, cx=2.5, cy=2.0)

        def warp(src, depth, vec):
            return inverse_warp(src, depth, pose_vec2mat(vec), K)[0]

        assert torch.autograd.gradcheck(warp, (src, depth, vec))


class TestIntrinsics:
    def test_scale_keeps_pixel_centres(self, intrinsics):
        K = intrinsics(1, fx=100.0, fy=80.0, cx=63.5, cy=31.5)  # principal point at the centre of 128x64
        half = scale_intrinsics(K, 0.5, 0.5)[0]
        # fx' = fx/2; cx' = (cx + 0.5)/2 - 0.5 = 31.5, the centre of 64x32
        expected = torch.tensor([[50.0, 0, 31.5], [0, 40.0, 15.5], [0, 0, 1]], dtype=torch.float64)
        torch.testing.assert_close(half, expected)

    def test_pyramid(self, intrinsics):
        K = intrinsics(2, fx=100.0, fy=80.0, cx=63.5, cy=31.5)
        pyramid = intrinsics_pyramid(K, 4)
        assert len(pyramid) == 4 and pyramid[0] is K
        torch.testing.assert_close(pyramid[3][:, 0], torch.tensor([12.5, 0.0, 7.5], dtype=torch.float64).expand(2, 3))
        with pytest.raises(ValueError, match="num_scales"):
            intrinsics_pyramid(K, 0)
