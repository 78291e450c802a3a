"""bss.losses: the seven losses (eqs. 2-8) with hand-computed values, float64 gradchecks, the L_sc gradient
barrier, and the snippet total of §III-D."""
import dataclasses
from dataclasses import dataclass

import pytest
import torch

from bss.geometry import pose_vec2mat
from bss.losses import (
    SSIM_C1,
    SSIM_C2,
    TERM_NAMES,
    SnippetTerms,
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

F64 = torch.float64
DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


@dataclass(frozen=True)
class Weights:  # stands in for bss.config.LossWeights: any object with these attributes
    photometric: float = 1.0
    ssim: float = 0.15
    semantic_consistency: float = 0.8
    smoothness: float = 0.01
    outlier: float = 0.07
    depth_prior: float = 0.03
    semantic_prior: float = 1.5


def intrinsics(batch, h, w, dtype=F64, device="cpu"):
    K = torch.tensor([[0.8 * w, 0.0, w / 2 - 0.5], [0.0, 0.8 * w, h / 2 - 0.5], [0.0, 0.0, 1.0]], dtype=dtype,
                     device=device)
    return K.expand(batch, 3, 3).clone()


def make_snippet(batch=2, h=16, w=32, classes=4, seed=0, dtype=F64, device="cpu", semantic=True, grad=False,
                 scales=4):
    """Random network outputs: depth scales 0..scales-1, segmentation at full, 1/4 and 1/8 (those present)."""
    gen = torch.Generator().manual_seed(seed)

    def rand(*shape):
        return torch.rand(*shape, generator=gen, dtype=dtype).to(device)

    def leaf(t):
        return t.requires_grad_(grad)

    disp = [leaf(rand(batch, 3, 1, h >> s, w >> s) * 0.5 + 0.3) for s in range(scales)]
    mask = [leaf(rand(batch, 3, 1, h >> s, w >> s) * 0.8 + 0.1) for s in range(scales)]
    poses = leaf((rand(batch, 2, 6) - 0.5) * torch.tensor([0.2, 0.1, 0.2, 0.04, 0.04, 0.04], dtype=dtype,
                                                           device=device))
    probs = teacher_disp = teacher_probs = None
    if semantic:
        probs = [leaf((rand(batch, 3, classes, h >> s, w >> s) * 3).softmax(2)) for s in (0, 2, 3) if s < scales]
        teacher_probs = [(rand(*p.shape) * 3).softmax(2) for p in probs]
        teacher_disp = [rand(*d.shape) * 0.5 + 0.3 for d in disp]
    return SnippetTerms(images=rand(batch, 3, 3, h, w), K=intrinsics(batch, h, w, dtype, device), disp=disp,
                        mask=mask, poses=poses, probs=probs, teacher_disp=teacher_disp, teacher_probs=teacher_probs)


class TestSSIM:
    def test_self_similarity_is_one(self):
        x = torch.rand(2, 3, 7, 9, dtype=F64)
        torch.testing.assert_close(ssim(x, x), torch.ones_like(x))

    def test_hand_computed_3x3(self):
        # The centre pixel's 3x3 window is the whole 3x3 image (padding does not enter).
        x = torch.tensor([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6], [0.7, 0.8, 0.9]], dtype=F64)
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
        torch.testing.assert_close(ssim(x[None, None], y[None, None])[0, 0, 1, 1], torch.tensor(expected, dtype=F64))

    def test_anticorrelated_is_negative(self):
        x = torch.tensor([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6], [0.7, 0.8, 0.9]], dtype=F64)[None, None]
        assert ssim(x, 1.0 - x)[0, 0, 1, 1] < -0.98

    def test_bad_shapes(self):
        with pytest.raises(ValueError, match="y: expected the shape of x"):
            ssim(torch.rand(1, 3, 4, 4), torch.rand(1, 3, 4, 5))
        with pytest.raises(ValueError, match="H, W >= 2"):
            ssim(torch.rand(1, 3, 1, 4), torch.rand(1, 3, 1, 4))


class TestConsistencyLosses:
    def test_photometric_known_values(self):
        target = torch.zeros(2, 3, 2, 4, dtype=F64)
        warped = torch.full_like(target, 0.5)
        valid = torch.zeros(2, 1, 2, 4, dtype=F64)
        valid[..., :2] = 1.0
        mask = torch.full_like(valid, 0.5)
        assert photometric_loss(target, warped, valid).item() == pytest.approx(0.5)
        # divided by |V|, not by sum(O): O = 0.5 halves the loss
        assert photometric_loss(target, warped, valid, mask).item() == pytest.approx(0.25)
        valid[1] = 0.0  # an image with no valid pixel contributes 0 to the batch mean
        assert photometric_loss(target, warped, valid).item() == pytest.approx(0.25)

    def test_ssim_loss_of_identical_images_is_zero(self):
        x = torch.rand(2, 3, 5, 6, dtype=F64)
        assert ssim_loss(x, x, torch.ones(2, 1, 5, 6, dtype=F64)).item() == pytest.approx(0.0, abs=1e-12)

    def test_semantic_consistency_identity_pose(self):
        probs = torch.rand(1, 4, 5, 6, dtype=F64).softmax(1)
        other = torch.rand(1, 4, 5, 6, dtype=F64).softmax(1)
        depth = torch.ones(1, 1, 5, 6, dtype=F64)
        eye = torch.eye(4, dtype=F64)[None]
        K = intrinsics(1, 5, 6)
        assert semantic_consistency_loss(probs, probs, depth, eye, K).item() == pytest.approx(0.0, abs=1e-12)
        expected = (probs - other).abs().sum(1).mean()  # L1 summed over classes, mean over pixels
        torch.testing.assert_close(semantic_consistency_loss(probs, other, depth, eye, K), expected)

    def test_semantic_consistency_sends_no_gradient_to_geometry(self):
        probs_t = torch.rand(1, 3, 6, 8, dtype=F64).softmax(1).requires_grad_()
        probs_s = torch.rand(1, 3, 6, 8, dtype=F64).softmax(1).requires_grad_()
        depth = (torch.rand(1, 1, 6, 8, dtype=F64) + 1.0).requires_grad_()
        vec = torch.tensor([[0.05, 0.0, 0.02, 0.01, 0.02, 0.0]], dtype=F64, requires_grad=True)
        mask = torch.rand(1, 1, 6, 8, dtype=F64, requires_grad=True)
        loss = semantic_consistency_loss(probs_t, probs_s, depth, pose_vec2mat(vec), intrinsics(1, 6, 8), mask)
        grads = torch.autograd.grad(loss, (probs_t, probs_s, depth, vec, mask), allow_unused=True)
        assert grads[0] is not None and grads[1] is not None and grads[1].abs().sum() > 0
        assert grads[2] is None and grads[3] is None and grads[4] is None

    def test_bad_shapes(self):
        x = torch.rand(2, 3, 4, 5)
        with pytest.raises(ValueError, match=r"valid: expected shape \(2, 1, 4, 5\)"):
            photometric_loss(x, x, torch.ones(2, 1, 4, 4))
        with pytest.raises(ValueError, match="warped: expected the shape of target"):
            ssim_loss(x, x[:1], torch.ones(2, 1, 4, 5))
        with pytest.raises(ValueError, match=r"mask: expected shape \(2, 1, 4, 5\)"):
            photometric_loss(x, x, torch.ones(2, 1, 4, 5), torch.ones(2, 3, 4, 5))


class TestPriorLosses:
    def test_smoothness_known_value_and_scale_invariance(self):
        disp = torch.arange(4, dtype=F64).add(1.0).expand(1, 1, 3, 4)  # 1 2 3 4 along x; mean 2.5
        image = torch.zeros(1, 3, 3, 4, dtype=F64)
        assert smoothness_loss(disp, image).item() == pytest.approx(1.0 / 2.5)  # |dx| = 1/2.5, dy = 0
        torch.testing.assert_close(smoothness_loss(7.0 * disp, image), smoothness_loss(disp, image))
        edge = torch.zeros(1, 3, 3, 4, dtype=F64)
        edge[..., 2:] = 1.0  # an image edge between columns 1 and 2 damps that step by e^-1
        expected = (2 + torch.exp(torch.tensor(-1.0, dtype=F64))) / 3 / 2.5
        torch.testing.assert_close(smoothness_loss(disp, edge), expected)

    def test_outlier(self):
        assert outlier_loss(torch.ones(1, 1, 2, 2)).item() == 0.0
        assert outlier_loss(torch.full((1, 1, 2, 2), torch.e**-1)).item() == pytest.approx(1.0)
        assert torch.isfinite(outlier_loss(torch.zeros(1, 1, 2, 2)))

    def test_depth_prior_detaches_teacher(self):
        disp = torch.full((1, 1, 2, 2), 0.5, requires_grad=True)
        teacher = torch.tensor([0.25, 0.5, 1.0, 0.5]).view(1, 1, 2, 2).requires_grad_()
        loss = depth_prior_loss(disp, teacher)
        assert loss.item() == pytest.approx((0.25 + 0 + 0.5 + 0) / 4)
        loss.backward()
        assert teacher.grad is None and disp.grad is not None

    def test_semantic_prior_sums_classes(self):
        probs = torch.tensor([1.0, 0.0, 0.0]).view(1, 3, 1, 1).expand(1, 3, 2, 2)
        teacher = torch.tensor([0.0, 1.0, 0.0]).view(1, 3, 1, 1).expand(1, 3, 2, 2)
        assert semantic_prior_loss(probs, teacher).item() == pytest.approx(2.0)

    def test_bad_shapes(self):
        with pytest.raises(ValueError, match=r"image: expected shape \(1, C, 3, 4\)"):
            smoothness_loss(torch.rand(1, 1, 3, 4), torch.rand(1, 3, 3, 5))
        with pytest.raises(ValueError, match="teacher_disp: expected the shape of disp"):
            depth_prior_loss(torch.rand(1, 1, 3, 4), torch.rand(1, 1, 3, 3))
        with pytest.raises(ValueError, match=r"mask: expected shape \(B, 1, H, W\)"):
            outlier_loss(torch.rand(1, 2, 3, 4))


class TestGradcheck:
    def test_pixel_losses(self):
        gen = torch.Generator().manual_seed(1)

        def rand(*shape):
            return torch.rand(*shape, dtype=F64, generator=gen).requires_grad_()

        target, warped, mask = rand(2, 2, 3, 4), rand(2, 2, 3, 4), rand(2, 1, 3, 4)
        valid = (torch.rand(2, 1, 3, 4, generator=gen) > 0.3).to(F64)
        assert torch.autograd.gradcheck(lambda a, b, m: photometric_loss(a, b, valid, m), (target, warped, mask))
        assert torch.autograd.gradcheck(lambda a, b, m: ssim_loss(a, b, valid, m), (target, warped, mask))
        assert torch.autograd.gradcheck(ssim, (target, warped))
        disp, teacher = rand(2, 1, 3, 4) + 0.1, rand(2, 1, 3, 4)
        assert torch.autograd.gradcheck(smoothness_loss, (disp, target))
        assert torch.autograd.gradcheck(outlier_loss, (mask * 0.8 + 0.1,))
        assert torch.autograd.gradcheck(lambda d: depth_prior_loss(d, teacher), (disp,))
        probs, teacher_probs = rand(2, 3, 3, 4), rand(2, 3, 3, 4)
        assert torch.autograd.gradcheck(lambda p: semantic_prior_loss(p, teacher_probs), (probs,))

    def test_semantic_consistency(self):
        gen = torch.Generator().manual_seed(2)
        probs_t = torch.rand(1, 3, 5, 6, dtype=F64, generator=gen).requires_grad_()
        probs_s = torch.rand(1, 3, 5, 6, dtype=F64, generator=gen).requires_grad_()
        depth = torch.rand(1, 1, 5, 6, dtype=F64, generator=gen) + 2.0
        T = pose_vec2mat(torch.tensor([[0.11, -0.05, 0.03, 0.01, 0.02, -0.01]], dtype=F64))
        K, mask = intrinsics(1, 5, 6), torch.rand(1, 1, 5, 6, dtype=F64, generator=gen)
        assert torch.autograd.gradcheck(
            lambda a, b: semantic_consistency_loss(a, b, depth, T, K, mask), (probs_t, probs_s))

    def test_snippet_total(self):
        # 3 depth scales (8x16 .. 2x4) keep it small; L_sc is excluded for the geometry inputs, on purpose
        # it has no gradient there (tested below). eps = 1e-7 keeps perturbations off the bilinear kinks.
        batch = make_snippet(batch=1, h=8, w=16, classes=2, grad=True, scales=3)
        no_sc = Weights(semantic_consistency=0.0)

        def total(disp0, mask0, poses):
            fields = dict(disp=[disp0] + batch.disp[1:], mask=[mask0] + batch.mask[1:], poses=poses)
            return snippet_loss(dataclasses.replace(batch, **fields), no_sc)[0]

        inputs = (batch.disp[0], batch.mask[0], batch.poses)
        assert torch.autograd.gradcheck(total, inputs, eps=1e-7, atol=1e-6, fast_mode=True)

        def semantic(probs0):
            return snippet_loss(dataclasses.replace(batch, probs=[probs0] + batch.probs[1:]), Weights())[0]

        assert torch.autograd.gradcheck(semantic, (batch.probs[0],), eps=1e-7, atol=1e-6, fast_mode=True)


class TestSnippetLoss:
    def test_total_is_weighted_sum_and_each_weight_scales_its_term(self):
        batch = make_snippet()
        weights = Weights()
        total, terms = snippet_loss(batch, weights)
        assert list(terms) == list(TERM_NAMES)
        assert all(t.ndim == 0 and torch.isfinite(t) and t > 0 for t in terms.values())
        torch.testing.assert_close(total, sum(getattr(weights, k) * v for k, v in terms.items()))
        for name in TERM_NAMES:
            doubled = dataclasses.replace(weights, **{name: 2 * getattr(weights, name)})
            total2, _ = snippet_loss(batch, doubled)
            torch.testing.assert_close(total2 - total, getattr(weights, name) * terms[name])

    def test_sums_over_frames_pairs_and_scales(self):
        batch = make_snippet()
        _, terms = snippet_loss(batch, Weights())
        # L_om: 3 frames x 4 scales of per-frame batch means
        expected = sum(outlier_loss(m[:, t]) for m in batch.mask for t in range(3))
        torch.testing.assert_close(terms["outlier"], expected)
        expected = sum(semantic_prior_loss(p[:, t], q[:, t])
                       for p, q in zip(batch.probs, batch.teacher_probs) for t in range(3))
        torch.testing.assert_close(terms["semantic_prior"], expected)

    def test_static_scene_has_zero_photometric_loss(self):
        batch = make_snippet()
        still = batch.images[:, :1].expand(-1, 3, -1, -1, -1)
        batch = dataclasses.replace(batch, images=still, poses=torch.zeros_like(batch.poses))
        _, terms = snippet_loss(batch, Weights())
        assert terms["photometric"].item() == pytest.approx(0.0, abs=1e-12)
        assert terms["ssim"].item() == pytest.approx(0.0, abs=1e-12)

    def test_self_supervised_only_skips_semantic_and_teacher_terms(self):
        batch = make_snippet(semantic=False)
        total, terms = snippet_loss(batch, Weights())
        assert list(terms) == ["photometric", "ssim", "smoothness", "outlier"]
        torch.testing.assert_close(total, sum(getattr(Weights(), k) * v for k, v in terms.items()))

    def test_semantic_consistency_term_sends_no_gradient_to_depth_pose_or_mask(self):
        batch = make_snippet(grad=True)
        _, terms = snippet_loss(batch, Weights())
        geometry = (*batch.disp, *batch.mask, batch.poses)
        grads = torch.autograd.grad(terms["semantic_consistency"], geometry + tuple(batch.probs), allow_unused=True)
        assert all(g is None for g in grads[: len(geometry)])
        assert all(g is not None and g.abs().sum() > 0 for g in grads[len(geometry):])
        # while the photometric term does reach all of them
        grads = torch.autograd.grad(terms["photometric"], geometry, allow_unused=True)
        assert all(g is not None for g in grads)

    @pytest.mark.parametrize("device", DEVICES)
    def test_float32_on_device(self, device):
        batch = make_snippet(dtype=torch.float32, device=device, grad=True)
        total, terms = snippet_loss(batch, Weights())
        assert total.device.type == device and total.dtype == torch.float32
        total.backward()
        assert torch.isfinite(batch.poses.grad).all()

    def test_bad_inputs(self):
        batch = make_snippet()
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
