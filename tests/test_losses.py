"""bss.losses, one test class per equation (paper §III-C, eqs. 2-8) and one for the snippet total (§III-D):
shapes, values computed by hand (float32 and float64, CPU and GPU), float64 gradchecks, the L_sc gradient
barrier. Each test that checks an equation is named after it (test_eqN_...). The fused view-synthesis path
is checked against these functions in tests/test_view_synthesis_reference.py."""
import dataclasses
from dataclasses import dataclass

import pytest
import torch

from bss.geometry import pose_vec2mat
from bss.losses import (
    SSIM_C1,
    SSIM_C2,
    TERM_NAMES,
    depth_prior_loss,
    outlier_loss,
    photometric_loss,
    semantic_consistency_loss,
    semantic_prior_loss,
    smoothness_loss,
    snippet_loss,
    ssim,
    ssim_loss,
)


@dataclass(frozen=True)
class Weights:  # stands in for bss.config.LossWeights: any object with these attributes
    photometric: float = 1.0
    ssim: float = 0.15
    semantic_consistency: float = 0.8
    smoothness: float = 0.01
    outlier: float = 0.07
    depth_prior: float = 0.03
    semantic_prior: float = 1.5


def _leaves(*shapes, seed=0):
    """Random float64 tensors in [0, 1) that require grad, for gradcheck."""
    gen = torch.Generator().manual_seed(seed)
    return [torch.rand(*shape, dtype=torch.float64, generator=gen).requires_grad_() for shape in shapes]


def _gradcheck_masked(loss):
    """float64 gradcheck of loss(target, warped, valid, mask) in target, warped and mask, V fixed at random."""
    target, warped, mask = _leaves((2, 2, 3, 4), (2, 2, 3, 4), (2, 1, 3, 4), seed=1)
    valid = (torch.rand(2, 1, 3, 4, generator=torch.Generator().manual_seed(1)) > 0.3).to(torch.float64)
    return torch.autograd.gradcheck(lambda a, b, m: loss(a, b, valid, m), (target, warped, mask))


def _scalar(value, like):
    return torch.tensor(value, dtype=like.dtype, device=like.device)


GRID_3X3 = [[0.1, 0.2, 0.3], [0.4, 0.5, 0.6], [0.7, 0.8, 0.9]]


class TestSSIM:
    """SSIM(p', p) of eq. 3: 3x3 box window, c1 = 0.01^2, c2 = 0.03^2."""

    @pytest.mark.parametrize("batch", [1, 3])
    def test_shape(self, batch, dtype, device):
        x = torch.rand(batch, 3, 5, 6, dtype=dtype, device=device)
        assert ssim(x, x.flip(-1)).shape == (batch, 3, 5, 6)

    def test_eq3_ssim_of_identical_images_is_one(self, dtype, device):
        x = torch.rand(2, 3, 7, 9, dtype=dtype, device=device)
        torch.testing.assert_close(ssim(x, x), torch.ones_like(x))

    def test_eq3_ssim_hand_computed_3x3(self, dtype, device):
        # The centre pixel's 3x3 window is the whole 3x3 image (padding does not enter).
        x = torch.tensor(GRID_3X3, dtype=dtype, device=device)
        y = 0.5 * x + 0.2
        mu_x = 4.5 / 9  # sum of x = 4.5
        mu_y = 0.5 * mu_x + 0.2  # 0.45
        var_x = 0.6 / 9  # squared deviations from 0.5: 2 * (0.4^2 + 0.3^2 + 0.2^2 + 0.1^2) = 0.6
        var_y = 0.25 * var_x
        cov = 0.5 * var_x
        expected = ((2 * mu_x * mu_y + 0.01**2) * (2 * cov + 0.03**2)) / (
            (mu_x**2 + mu_y**2 + 0.01**2) * (var_x + var_y + 0.03**2))
        assert abs(expected - 0.79771) < 1e-5  # (0.4501 * 0.067567) / (0.4526 * 0.084233)
        assert SSIM_C1 == 0.01**2 and SSIM_C2 == 0.03**2
        torch.testing.assert_close(ssim(x[None, None], y[None, None])[0, 0, 1, 1], _scalar(expected, x))

    def test_eq3_ssim_of_anticorrelated_patches_is_negative(self, dtype, device):
        x = torch.tensor(GRID_3X3, dtype=dtype, device=device)[None, None]
        assert ssim(x, 1.0 - x)[0, 0, 1, 1] < -0.98

    def test_gradcheck(self):
        assert torch.autograd.gradcheck(ssim, tuple(_leaves((2, 2, 3, 4), (2, 2, 3, 4))))

    def test_bad_shapes(self):
        with pytest.raises(ValueError, match="y: expected the shape of x"):
            ssim(torch.rand(1, 3, 4, 4), torch.rand(1, 3, 4, 5))
        with pytest.raises(ValueError, match="H, W >= 2"):
            ssim(torch.rand(1, 3, 1, 4), torch.rand(1, 3, 1, 4))


def _half_valid(dtype, device):
    """target 0, warped 0.5 (B=2, C=3, 2x4), V = the left two columns, O = 0.5."""
    target = torch.zeros(2, 3, 2, 4, dtype=dtype, device=device)
    valid = torch.zeros(2, 1, 2, 4, dtype=dtype, device=device)
    valid[..., :2] = 1.0
    return target, torch.full_like(target, 0.5), valid, torch.full_like(valid, 0.5)


class TestPhotometricLoss:
    """L_pho (eq. 2) = 1/|V| sum_{p in V} O_t(p) |I_t'(p') - I_t(p)|."""

    def test_eq2_photometric_known_values(self, dtype, device):
        target, warped, valid, mask = _half_valid(dtype, device)
        torch.testing.assert_close(photometric_loss(target, warped, valid), _scalar(0.5, target))
        # divided by |V|, not by sum(O): O = 0.5 halves the loss
        torch.testing.assert_close(photometric_loss(target, warped, valid, mask), _scalar(0.25, target))
        valid[1] = 0.0  # an image with no valid pixel contributes 0 to the batch mean
        torch.testing.assert_close(photometric_loss(target, warped, valid), _scalar(0.25, target))

    def test_eq2_photometric_ignores_pixels_outside_v(self, dtype, device):
        target, warped, valid, _ = _half_valid(dtype, device)
        warped[..., 2:] = 100.0  # outside V: any value
        torch.testing.assert_close(photometric_loss(target, warped, valid), _scalar(0.5, target))

    def test_eq2_photometric_gradcheck(self):
        assert _gradcheck_masked(photometric_loss)

    def test_bad_shapes(self):
        x = torch.rand(2, 3, 4, 5)
        with pytest.raises(ValueError, match=r"valid: expected shape \(2, 1, 4, 5\)"):
            photometric_loss(x, x, torch.ones(2, 1, 4, 4))
        with pytest.raises(ValueError, match=r"mask: expected shape \(2, 1, 4, 5\)"):
            photometric_loss(x, x, torch.ones(2, 1, 4, 5), torch.ones(2, 3, 4, 5))


class TestSSIMLoss:
    """L_SSIM (eq. 3) = 1/|V| sum_{p in V} O_t(p) [1 - SSIM(p', p)]."""

    def test_eq3_ssim_loss_of_identical_images_is_zero(self, dtype, device):
        x = torch.rand(2, 3, 5, 6, dtype=dtype, device=device)
        valid = torch.ones(2, 1, 5, 6, dtype=dtype, device=device)
        torch.testing.assert_close(ssim_loss(x, x, valid), _scalar(0.0, x))

    def test_eq3_ssim_loss_is_the_o_weighted_mean_of_one_minus_ssim_over_v(self):
        target, warped = _leaves((1, 3, 4, 5), (1, 3, 4, 5), seed=3)
        valid = torch.zeros(1, 1, 4, 5, dtype=torch.float64)
        valid[..., 1:3, :] = 1.0
        mask = torch.linspace(0.1, 1.0, 20, dtype=torch.float64).view(1, 1, 4, 5)
        per_pixel = (1.0 - ssim(target, warped)).mean(dim=1, keepdim=True)
        expected = (per_pixel * mask)[valid.bool()].sum() / valid.sum()
        torch.testing.assert_close(ssim_loss(target, warped, valid, mask), expected)

    def test_eq3_ssim_loss_gradcheck(self):
        assert _gradcheck_masked(ssim_loss)

    def test_bad_shapes(self):
        x = torch.rand(2, 3, 4, 5)
        with pytest.raises(ValueError, match="warped: expected the shape of target"):
            ssim_loss(x, x[:1], torch.ones(2, 1, 4, 5))


class TestSemanticConsistencyLoss:
    """L_sc (eq. 4) = 1/|V| sum_{p in V} O_t(p) |S_t'(p') - S_t(p)|_1, no gradient into depth, pose or O."""

    def test_eq4_semantic_consistency_identity_pose(self, dtype, device, intrinsics):
        probs = torch.rand(1, 4, 5, 6, dtype=dtype, device=device).softmax(1)
        other = torch.rand(1, 4, 5, 6, dtype=dtype, device=device).softmax(1)
        depth = torch.ones(1, 1, 5, 6, dtype=dtype, device=device)
        eye = torch.eye(4, dtype=dtype, device=device)[None]
        K = intrinsics(1, size=(5, 6), dtype=dtype, device=device)
        torch.testing.assert_close(semantic_consistency_loss(probs, probs, depth, eye, K), _scalar(0.0, probs))
        expected = (probs - other).abs().sum(1).mean()  # L1 summed over classes, mean over pixels
        torch.testing.assert_close(semantic_consistency_loss(probs, other, depth, eye, K), expected)

    def test_eq4_semantic_consistency_sends_no_gradient_to_geometry(self, intrinsics):
        probs_t, probs_s = (p.detach().softmax(1).requires_grad_() for p in _leaves((1, 3, 6, 8), (1, 3, 6, 8)))
        depth = (torch.rand(1, 1, 6, 8, dtype=torch.float64) + 1.0).requires_grad_()
        vec = torch.tensor([[0.05, 0.0, 0.02, 0.01, 0.02, 0.0]], dtype=torch.float64, requires_grad=True)
        mask = torch.rand(1, 1, 6, 8, dtype=torch.float64, requires_grad=True)
        loss = semantic_consistency_loss(probs_t, probs_s, depth, pose_vec2mat(vec), intrinsics(1, size=(6, 8)), mask)
        grads = torch.autograd.grad(loss, (probs_t, probs_s, depth, vec, mask), allow_unused=True)
        assert grads[0] is not None and grads[1] is not None and grads[1].abs().sum() > 0
        assert grads[2] is None and grads[3] is None and grads[4] is None

    def test_eq4_semantic_consistency_gradcheck(self, intrinsics):
        probs_t, probs_s = _leaves((1, 3, 5, 6), (1, 3, 5, 6), seed=2)
        gen = torch.Generator().manual_seed(2)
        depth = torch.rand(1, 1, 5, 6, dtype=torch.float64, generator=gen) + 2.0
        T = pose_vec2mat(torch.tensor([[0.11, -0.05, 0.03, 0.01, 0.02, -0.01]], dtype=torch.float64))
        K, mask = intrinsics(1, size=(5, 6)), torch.rand(1, 1, 5, 6, dtype=torch.float64, generator=gen)
        assert torch.autograd.gradcheck(
            lambda a, b: semantic_consistency_loss(a, b, depth, T, K, mask), (probs_t, probs_s))


class TestSmoothnessLoss:
    """L_sm (eq. 5): edge-aware smoothness of mean-normalised inverse depth."""

    def test_eq5_smoothness_known_value_and_scale_invariance(self, dtype, device):
        disp = torch.arange(4, dtype=dtype, device=device).add(1.0).expand(1, 1, 3, 4)  # 1 2 3 4 along x; mean 2.5
        image = torch.zeros(1, 3, 3, 4, dtype=dtype, device=device)
        torch.testing.assert_close(smoothness_loss(disp, image), _scalar(1.0 / 2.5, disp))  # |dx| = 1/2.5, dy = 0
        torch.testing.assert_close(smoothness_loss(7.0 * disp, image), smoothness_loss(disp, image))
        edge = torch.zeros_like(image)
        edge[..., 2:] = 1.0  # an image edge between columns 1 and 2 damps that step by e^-1
        expected = (2 + torch.exp(_scalar(-1.0, disp))) / 3 / 2.5
        torch.testing.assert_close(smoothness_loss(disp, edge), expected)

    def test_eq5_smoothness_gradcheck(self):
        disp, image = _leaves((2, 1, 3, 4), (2, 3, 3, 4), seed=1)
        assert torch.autograd.gradcheck(smoothness_loss, (disp.detach().add(0.1).requires_grad_(), image))

    def test_bad_shapes(self):
        with pytest.raises(ValueError, match=r"image: expected shape \(1, C, 3, 4\)"):
            smoothness_loss(torch.rand(1, 1, 3, 4), torch.rand(1, 3, 3, 5))


class TestOutlierLoss:
    """L_om (eq. 6) = -mean log O."""

    def test_eq6_outlier_known_values(self, dtype, device):
        ones = torch.ones(1, 1, 2, 2, dtype=dtype, device=device)
        torch.testing.assert_close(outlier_loss(ones), _scalar(0.0, ones))
        torch.testing.assert_close(outlier_loss(ones * torch.e**-1), _scalar(1.0, ones))
        assert torch.isfinite(outlier_loss(torch.zeros_like(ones)))  # O is floored inside the log

    def test_eq6_outlier_gradcheck(self):
        (mask,) = _leaves((2, 1, 3, 4), seed=1)
        assert torch.autograd.gradcheck(outlier_loss, (mask.detach().mul(0.8).add(0.1).requires_grad_(),))

    def test_bad_shapes(self):
        with pytest.raises(ValueError, match=r"mask: expected shape \(B, 1, H, W\)"):
            outlier_loss(torch.rand(1, 2, 3, 4))


class TestDepthPriorLoss:
    """L_D (eq. 7) = mean |disp - disp_pre|, teacher detached."""

    def test_eq7_depth_prior_known_value_and_detached_teacher(self, dtype, device):
        disp = torch.full((1, 1, 2, 2), 0.5, dtype=dtype, device=device, requires_grad=True)
        teacher = torch.tensor([0.25, 0.5, 1.0, 0.5], dtype=dtype, device=device).view(1, 1, 2, 2).requires_grad_()
        loss = depth_prior_loss(disp, teacher)
        torch.testing.assert_close(loss, _scalar((0.25 + 0 + 0.5 + 0) / 4, disp))
        loss.backward()
        assert teacher.grad is None and disp.grad is not None

    def test_eq7_depth_prior_gradcheck(self):
        disp, teacher = _leaves((2, 1, 3, 4), (2, 1, 3, 4), seed=1)
        assert torch.autograd.gradcheck(lambda d: depth_prior_loss(d, teacher), (disp,))

    def test_bad_shapes(self):
        with pytest.raises(ValueError, match="teacher_disp: expected the shape of disp"):
            depth_prior_loss(torch.rand(1, 1, 3, 4), torch.rand(1, 1, 3, 3))


class TestSemanticPriorLoss:
    """L_S (eq. 8) = mean over pixels of |S - S_pre|_1 (summed over classes), teacher detached."""

    def test_eq8_semantic_prior_sums_classes(self, dtype, device):
        probs = torch.tensor([1.0, 0.0, 0.0], dtype=dtype, device=device).view(1, 3, 1, 1).expand(1, 3, 2, 2)
        teacher = torch.tensor([0.0, 1.0, 0.0], dtype=dtype, device=device).view(1, 3, 1, 1).expand(1, 3, 2, 2)
        torch.testing.assert_close(semantic_prior_loss(probs, teacher), _scalar(2.0, probs))

    def test_eq8_semantic_prior_gradcheck(self):
        probs, teacher = _leaves((2, 3, 3, 4), (2, 3, 3, 4), seed=1)
        assert torch.autograd.gradcheck(lambda p: semantic_prior_loss(p, teacher), (probs,))


class TestSnippetLoss:
    """The total of §III-D: L = sum_s sum_t [L^s_prior,t + sum_{t' in n(t)} L^s_{t->t'}]."""

    def test_total_is_weighted_sum_and_each_weight_scales_its_term(self, snippet):
        batch = snippet()
        weights = Weights()
        total, terms = snippet_loss(batch, weights)
        assert list(terms) == list(TERM_NAMES)
        assert all(t.ndim == 0 and torch.isfinite(t) and t > 0 for t in terms.values())
        torch.testing.assert_close(total, sum(getattr(weights, k) * v for k, v in terms.items()))
        for name in TERM_NAMES:
            doubled = dataclasses.replace(weights, **{name: 2 * getattr(weights, name)})
            total2, _ = snippet_loss(batch, doubled)
            torch.testing.assert_close(total2 - total, getattr(weights, name) * terms[name])

    def test_total_sums_priors_over_frames_and_scales(self, snippet):
        batch = snippet()
        _, terms = snippet_loss(batch, Weights())
        # L_om (eq. 6): 3 frames x 4 scales of per-frame batch means
        expected = sum(outlier_loss(m[:, t]) for m in batch.mask for t in range(3))
        torch.testing.assert_close(terms["outlier"], expected)
        # L_S (eq. 8): 3 frames x the 3 segmentation scales
        expected = sum(semantic_prior_loss(p[:, t], q[:, t])
                       for p, q in zip(batch.probs, batch.teacher_probs) for t in range(3))
        torch.testing.assert_close(terms["semantic_prior"], expected)

    def test_total_of_a_static_scene_has_zero_photometric_and_ssim_terms(self, snippet):
        batch = snippet()
        still = batch.images[:, :1].expand(-1, 3, -1, -1, -1)
        batch = dataclasses.replace(batch, images=still, poses=torch.zeros_like(batch.poses))
        _, terms = snippet_loss(batch, Weights())
        assert terms["photometric"].item() == pytest.approx(0.0, abs=1e-12)
        assert terms["ssim"].item() == pytest.approx(0.0, abs=1e-12)

    def test_self_supervised_only_skips_semantic_and_teacher_terms(self, snippet):
        batch = snippet(semantic=False)
        total, terms = snippet_loss(batch, Weights())
        assert list(terms) == ["photometric", "ssim", "smoothness", "outlier"]
        torch.testing.assert_close(total, sum(getattr(Weights(), k) * v for k, v in terms.items()))

    def test_eq4_semantic_consistency_term_sends_no_gradient_to_depth_pose_or_mask(self, snippet):
        batch = snippet(grad=True)
        _, terms = snippet_loss(batch, Weights())
        geometry = (*batch.disp, *batch.mask, batch.poses)
        grads = torch.autograd.grad(terms["semantic_consistency"], geometry + tuple(batch.probs), allow_unused=True)
        assert all(g is None for g in grads[: len(geometry)])
        assert all(g is not None and g.abs().sum() > 0 for g in grads[len(geometry):])
        # while the photometric term does reach all of them
        grads = torch.autograd.grad(terms["photometric"], geometry, allow_unused=True)
        assert all(g is not None for g in grads)

    def test_float32_on_device(self, snippet, device):
        batch = snippet(dtype=torch.float32, device=device, grad=True)
        total, terms = snippet_loss(batch, Weights())
        assert total.device.type == device.type and total.dtype == torch.float32
        total.backward()
        assert torch.isfinite(batch.poses.grad).all()

    def test_total_gradcheck(self, snippet):
        # 3 depth scales (8x16 .. 2x4) keep it small; L_sc is excluded for the geometry inputs, on purpose
        # it has no gradient there (tested above). eps = 1e-7 keeps perturbations off the bilinear kinks.
        batch = snippet(batch=1, h=8, w=16, classes=2, grad=True, scales=3)
        no_sc = Weights(semantic_consistency=0.0)

        def total(disp0, mask0, poses):
            fields = dict(disp=[disp0] + batch.disp[1:], mask=[mask0] + batch.mask[1:], poses=poses)
            return snippet_loss(dataclasses.replace(batch, **fields), no_sc)[0]

        inputs = (batch.disp[0], batch.mask[0], batch.poses)
        assert torch.autograd.gradcheck(total, inputs, eps=1e-7, atol=1e-6, fast_mode=True)

        def semantic(probs0):
            return snippet_loss(dataclasses.replace(batch, probs=[probs0] + batch.probs[1:]), Weights())[0]

        assert torch.autograd.gradcheck(semantic, (batch.probs[0],), eps=1e-7, atol=1e-6, fast_mode=True)

    def test_bad_inputs(self, snippet):
        batch = snippet()
        with pytest.raises(ValueError, match=r"images: expected shape \(B, 3, 3, H, W\)"):
            dataclasses.replace(batch, images=batch.images[:, :2])
        with pytest.raises(ValueError, match=r"poses: expected shape \(2, 2, 6\)"):
            dataclasses.replace(batch, poses=batch.poses[:, :1])
        with pytest.raises(ValueError, match=r"mask\[1\]: expected the shape of disp\[1\]"):
            dataclasses.replace(batch, mask=[batch.mask[0]] * 4)
        with pytest.raises(ValueError, match=r"probs\[1\]: resolution \(6, 12\) must match exactly one"):
            dataclasses.replace(batch, probs=[batch.probs[0], torch.rand(2, 3, 4, 6, 12)], teacher_probs=None)
        with pytest.raises(ValueError, match=r"probs\[1\]: resolution \(16, 32\) must match exactly one"):
            dataclasses.replace(batch, probs=[batch.probs[0]] * 2, teacher_probs=None)
        with pytest.raises(ValueError, match=r"disp\[0\]: SSIM needs every scale to be at least 2x2"):
            dataclasses.replace(batch, disp=[d[..., :1, :] for d in batch.disp])
        with pytest.raises(ValueError, match="teacher_probs: given without probs"):
            dataclasses.replace(batch, probs=None)
        with pytest.raises(ValueError, match="teacher_disp: expected a list of 4"):
            dataclasses.replace(batch, teacher_disp=batch.teacher_disp[:3])
        with pytest.raises(ValueError, match=r"weights: missing attribute\(s\) \['semantic_prior'\]"):
            snippet_loss(batch, type("W", (), {n: 1.0 for n in TERM_NAMES[:-1]})())
