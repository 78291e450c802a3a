"""The seven losses of the bootstrapped self-supervised stage (paper §III-C, eqs. 2-8) and their total over
scales, frames and neighbours (§III-D).

Two layers: one small function per equation (:func:`photometric_loss` eq. 2, :func:`ssim_loss` eq. 3,
:func:`semantic_consistency_loss` eq. 4, :func:`smoothness_loss` eq. 5, :func:`outlier_loss` eq. 6,
:func:`depth_prior_loss` eq. 7, :func:`semantic_prior_loss` eq. 8) is the definition, in bss.loss_equations
with its conventions (means over pixels, the SSIM window, L_sm's normalisation) and re-exported here; the
training path in this module (:func:`snippet_loss` through :func:`view_synthesis_terms` and
:func:`prior_terms`) applies them to whole snippets. :func:`prior_terms` calls the per-equation functions;
:func:`view_synthesis_terms` fuses eqs. 1-4 over all pairs and scales for speed (one warp of every scale, and
on CPU the fused kernels of bss.fused_losses), and is tested against a per-pair loop over the per-equation
functions (bench/reference_view_synthesis.py) in value and gradient, with the kernels and without.

Conventions of the total:
- Where the consistency losses (eqs. 2-4) of a scale run (`at_input_resolution`, docs/training.md "Scales"):
  - at the input resolution (the bootstrapped stage, whose depth starts from the teacher): each scale's
    inverse depth, mask and softmax are upsampled bilinearly to it before the warp, as monodepth2 does;
    warping downsampled images instead left a checkerboard in the student's depth (cs2cs AbsRel 0.346 vs 0.213);
  - at each scale's own size (the self-supervised-only ablation, from scratch): the frames area-downsampled
    to it, the intrinsics scaled with :func:`bss.geometry.scale_intrinsics` (pixel-centre convention), as
    SfMLearner and vid2depth do; the blurred coarse frames widen the basin that a depth and motion from
    scratch must find (tests/test_overfit.py fails at the input resolution).
  The priors (eqs. 5-8) run at each scale's own size, eq. 5 on the frames area-downsampled to it.
- The snippet total (:func:`snippet_loss`) sums, per term, over scales and over the 3 frames (priors) or the 4
  directed pairs t1->t2, t2->t1, t2->t3, t3->t2 (consistency), each frame's or pair's value being its batch
  mean. L_pho, L_SSIM, L_sm, L_om, L_D run at every depth scale; L_sc and L_S at the segmentation scales,
  matched to depth scales by resolution.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import torch
import torch.nn.functional as F

from bss.fused_losses import photometric_ssim, semantic_consistency
from bss.geometry import (
    _check,
    bilinear_sample,
    inverse_warp,
    invert_pose,
    pose_vec2mat,
    scale_intrinsics,
    transfer,
    valid_mask,
)
# The per-equation losses, re-exported (see __all__): bss.losses is where the training code and tests import them.
from bss.loss_equations import (SSIM_C1, SSIM_C2, _check_like, depth_prior_loss, outlier_loss, photometric_loss,
                                semantic_consistency_loss, semantic_prior_loss, smoothness_loss, ssim, ssim_loss)

__all__ = [
    "SSIM_C1",
    "SSIM_C2",
    "TERM_NAMES",
    "photometric_loss",
    "ssim",
    "ssim_loss",
    "semantic_consistency_loss",
    "smoothness_loss",
    "outlier_loss",
    "depth_prior_loss",
    "semantic_prior_loss",
    "SnippetTerms",
    "view_synthesis_terms",
    "prior_terms",
    "snippet_loss",
    "RECON_TERMS",
    "reconstruction_errors",
]

# The weight names of LossWeights, in the paper's order (eqs. 2-8); also the keys of snippet_loss's terms.
TERM_NAMES = (
    "photometric", "ssim", "semantic_consistency", "smoothness", "outlier", "depth_prior", "semantic_prior",
)
NUM_FRAMES = 3
# Directed pairs (target t -> source t') of a 3-frame snippet: t1->t2, t2->t1, t2->t3, t3->t2.
NUM_PAIRS = 4


def _box3(x: torch.Tensor) -> torch.Tensor:
    """3x3 local mean with reflection padding; (N, C, H, W) -> (N, C, H, W), contiguous.

    A depthwise convolution in channels-last layout rather than avg_pool2d: on 2 CPU cores about 4x faster
    forward and backward at these sizes (the per-equation :func:`ssim` keeps avg_pool2d).
    The result is made contiguous again: elementwise ops that mix layouts take a slow path.
    """
    c = x.shape[1]
    padded = F.pad(x, (1, 1, 1, 1), mode="reflect").contiguous(memory_format=torch.channels_last)
    return F.conv2d(padded, x.new_full((c, 1, 3, 3), 1.0 / 9.0), groups=c).contiguous()


@dataclass(frozen=True)
class _TargetStats:
    """What SSIM needs of the target x alone: 2 mu_x, mu_x^2 + c1 and sigma_x^2 + c2, each (N, C, H, W).

    Computed once per target and reused by all S warps of it (:func:`_photometric_ssim_torch`).
    """

    two_mu: torch.Tensor
    mu_sq_c1: torch.Tensor
    var_c2: torch.Tensor

    @classmethod
    def of(cls, x: torch.Tensor) -> "_TargetStats":
        mu, xx = _box3(torch.cat([x, x * x], dim=1)).chunk(2, dim=1)
        mu_sq = mu * mu
        return cls(2.0 * mu, mu_sq + SSIM_C1, xx - mu_sq + SSIM_C2)

    def map(self, f: Callable[[torch.Tensor], torch.Tensor]) -> "_TargetStats":
        return _TargetStats(f(self.two_mu), f(self.mu_sq_c1), f(self.var_c2))


def _ssim_against(stats: _TargetStats, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """SSIM(x, y) from the target's precomputed stats; y: (N, C, H, W) or (N, C, S, H, W) (S warps of one
    target), x and the stats shaped like y or broadcasting over its S axis -> y's shape.

    With p = 2 mu_x mu_y and q = mu_y^2: SSIM = (p + c1)(2 s_xy - p + c2) / ((mu_x^2 + c1 + q)(s_x^2 + c2 + s_y^2)),
    where 2 s_xy = 2 E[xy] - p and s_y^2 = E[y^2] - q.
    """
    moments = torch.cat([y, y * y, x * y], dim=1)
    mu_y, yy, xy = _box3(moments.flatten(1, -3)).view(moments.shape).chunk(3, dim=1)
    p = stats.two_mu * mu_y
    q = mu_y * mu_y
    return (p + SSIM_C1) * (2.0 * xy - p + SSIM_C2) / ((stats.mu_sq_c1 + q) * (stats.var_c2 + yy - q))


def _photometric_ssim_torch(warped: torch.Tensor, target: torch.Tensor, weight: torch.Tensor,
                            inv_count: torch.Tensor, scale: float) -> tuple[torch.Tensor, torch.Tensor]:
    """L_pho and L_SSIM summed over pairs, scales and pixels, times `scale`, in torch ops: the path of
    :func:`bss.fused_losses.photometric_ssim` where its kernel does not run (its docstring has the shapes)."""
    x = target.unsqueeze(2)  # broadcasts over the S warps
    stats = _TargetStats.of(target).map(lambda t: t.unsqueeze(2))
    weight = weight * inv_count[:, :, None, None]
    pho = ((warped - x).abs().mean(dim=1) * weight).sum() * scale
    return pho, ((1.0 - _ssim_against(stats, x, warped).mean(dim=1)) * weight).sum() * scale


def _semantic_consistency_torch(probs: torch.Tensor, coords: torch.Tensor, weight: torch.Tensor,
                                inv_count: torch.Tensor, scale: float, target_frames: tuple[int, ...],
                                source_frames: tuple[int, ...]) -> torch.Tensor:
    """L_sc summed over pairs, scales and pixels, times `scale`, in torch ops: the path of
    :func:`bss.fused_losses.semantic_consistency` where its kernel does not run (its docstring has the shapes)."""
    n, s, h, w, _ = coords.shape
    stacked = torch.stack([upsampled(p, (h, w)) for p in probs], dim=2)  # (B, F, S, C, H, W)
    pick = lambda frames: _select_frames(stacked, frames).flatten(0, 2)  # noqa: E731  (B*Q*S, C, H, W)
    warped = bilinear_sample(pick(source_frames), coords.flatten(0, 1))
    error = (warped - pick(target_frames)).abs().sum(dim=1).view(n, s, h, w)
    return (error * weight * inv_count[:, :, None, None]).sum() * scale


@dataclass
class SnippetTerms:
    """Network outputs for a batch of 3-frame snippets (frame axis 1 = t1, t2, t3); validated on creation.

    Fields:
        images: (B, 3, 3, H, W) frames in [0, 1].
        K: (B, 3, 3) intrinsics at (H, W).
        disp: list over depth scales of (B, 3, 1, Hs, Ws) inverse depth (depth = 1 / disp).
        mask: list over depth scales of (B, 3, 1, Hs, Ws) outlier mask O in [0, 1].
        poses: (B, 2, 6) pose-net vectors of T_{t2->t1}, T_{t2->t3}.
        probs: list over segmentation scales of (B, 3, C, Hs, Ws) softmax, each at the resolution of one depth
            scale (matched by size), or None (self-supervised only: L_sc and L_S are skipped).
        teacher_disp: like ``disp`` (frozen teacher), or None (L_D skipped).
        teacher_probs: like ``probs`` (frozen teacher), or None (L_S skipped).
    """

    images: torch.Tensor
    K: torch.Tensor
    disp: list[torch.Tensor]
    mask: list[torch.Tensor]
    poses: torch.Tensor
    probs: list[torch.Tensor] | None = None
    teacher_disp: list[torch.Tensor] | None = None
    teacher_probs: list[torch.Tensor] | None = None
    _pyramid: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def images_at(self, size: tuple[int, int]) -> torch.Tensor:
        """The frames at (Hs, Ws): (B, 3, 3, Hs, Ws), area-downsampled once and shared by every loss."""
        size = tuple(size)
        if size not in self._pyramid:
            self._pyramid[size] = _resized(self.images, size)
        return self._pyramid[size]

    def __post_init__(self) -> None:
        _check("images", self.images, (None, NUM_FRAMES, 3, None, None), "(B, 3, 3, H, W)")
        b = self.images.shape[0]
        _check("K", self.K, (b, 3, 3), f"({b}, 3, 3)")
        _check("poses", self.poses, (b, 2, 6), f"({b}, 2, 6)")
        if not isinstance(self.disp, (list, tuple)) or not self.disp:
            raise ValueError("disp: expected a non-empty list over scales of (B, 3, 1, Hs, Ws)")
        for s, d in enumerate(self.disp):
            _check(f"disp[{s}]", d, (b, NUM_FRAMES, 1, None, None), f"({b}, 3, 1, Hs, Ws)")
            if min(d.shape[-2:]) < 2:
                raise ValueError(f"disp[{s}]: SSIM needs every scale to be at least 2x2, got {tuple(d.shape)}")
        self._check_list("mask", self.mask, self.disp, "disp", required=True)
        self._check_list("teacher_disp", self.teacher_disp, self.disp, "disp")
        if self.probs is None:
            if self.teacher_probs is not None:
                raise ValueError("teacher_probs: given without probs; pass both or neither")
            return
        if not isinstance(self.probs, (list, tuple)) or not self.probs:
            raise ValueError("probs: expected a non-empty list over scales of (B, 3, C, Hs, Ws) or None")
        sizes = [tuple(d.shape[-2:]) for d in self.disp]
        seen = set()
        for s, p in enumerate(self.probs):
            _check(f"probs[{s}]", p, (b, NUM_FRAMES, None, None, None), f"({b}, 3, C, Hs, Ws)")
            size = tuple(p.shape[-2:])
            if size not in sizes or size in seen:
                raise ValueError(
                    f"probs[{s}]: resolution {size} must match exactly one depth scale {sizes}, once per scale"
                )
            seen.add(size)
        self._check_list("teacher_probs", self.teacher_probs, self.probs, "probs")

    @staticmethod
    def _check_list(name, values, ref, ref_name, required=False) -> None:
        if values is None and not required:
            return
        if not isinstance(values, (list, tuple)) or len(values) != len(ref):
            raise ValueError(f"{name}: expected a list of {len(ref)} tensors shaped like {ref_name}")
        for s, (v, r) in enumerate(zip(values, ref)):
            _check_like(f"{name}[{s}]", v, r, f"{ref_name}[{s}]")


# Frame of each directed pair t1->t2, t2->t1, t2->t3, t3->t2: its target t and its source t'.
_TARGET_FRAMES = (0, 1, 1, 2)
_SOURCE_FRAMES = (1, 0, 2, 1)
_index_cache: dict[tuple[tuple[int, ...], torch.device], torch.Tensor] = {}


def _index(values: tuple[int, ...], device: torch.device) -> torch.Tensor:
    """`values` as an index tensor on `device`, made once (no host-to-device copy per call)."""
    key = (values, device)
    if key not in _index_cache:
        _index_cache[key] = torch.tensor(values, device=device)
    return _index_cache[key]


def _select_frames(x: torch.Tensor, frames: tuple[int, ...]) -> torch.Tensor:
    """x[:, frames] as one index_select: one copy forward and one index_add backward, where slicing and cat
    would zero-fill a full-size gradient per slice."""
    return x.index_select(1, _index(frames, x.device))


def _targets(x: torch.Tensor) -> torch.Tensor:
    """(B, 3, ...) per frame -> (B, 4, ...) per directed pair's target: t1, t2, t2, t3."""
    return _select_frames(x, _TARGET_FRAMES)


def _sources(x: torch.Tensor) -> torch.Tensor:
    """(B, 3, ...) per frame -> (B, 4, ...) per directed pair's source: t2, t1, t3, t2."""
    return _select_frames(x, _SOURCE_FRAMES)


def _pair_transforms(poses: torch.Tensor) -> torch.Tensor:
    """(B, 2, 6) T_{t2->t1}, T_{t2->t3} -> (B*4, 4, 4) T_{t->t'} of the pairs t1->t2, t2->t1, t2->t3, t3->t2."""
    b = poses.shape[0]
    t21, t23 = pose_vec2mat(poses.reshape(b * 2, 6)).unflatten(0, (b, 2)).unbind(1)
    return torch.stack([invert_pose(t21), t21, t23, invert_pose(t23)], dim=1).flatten(0, 1)


def _resized(images: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """(B, F, C, H, W) frames at another resolution by area interpolation (identity at the same size)."""
    if tuple(images.shape[-2:]) == size:
        return images
    return F.interpolate(images.flatten(0, 1), size=size, mode="area").unflatten(0, images.shape[:2])


def upsampled(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """(B, F, C, Hs, Ws) per-frame maps at the input resolution (H, W) = size: bilinear, align_corners=False
    (identity at the same size). The one upsampling of the consistency losses, shared with the reference."""
    if tuple(x.shape[-2:]) == tuple(size):
        return x
    return F.interpolate(x.flatten(0, 1), size=size, mode="bilinear", align_corners=False).unflatten(0, x.shape[:2])


def _scale_intrinsics_to(K: torch.Tensor, full: tuple[int, int], size: tuple[int, int]) -> torch.Tensor:
    return scale_intrinsics(K, size[1] / full[1], size[0] / full[0])


def view_synthesis_terms(batch: SnippetTerms, at_input_resolution: bool = True,
                         diagnostics: bool = False) -> dict[str, torch.Tensor]:
    """Consistency losses (eqs. 2-4) summed over depth scales and the 4 directed pairs, each pair's value being
    its batch mean; at the input resolution or at each scale's own size (module docstring). L_sc only at
    scales that have segmentation (and only when probs is given). With `diagnostics`, also the untrained
    :data:`RECON_TERMS` of the finest scale, from the warp the losses made (:func:`reconstruction_errors` is their
    definition).

    Returns:
        {"photometric", "ssim"[, "semantic_consistency"][, "recon_error", "recon_identity"]} -> scalar.
    """
    full = tuple(batch.images.shape[-2:])
    t_pairs = _pair_transforms(batch.poses)
    probs_at = {} if batch.probs is None else {tuple(p.shape[-2:]): p for p in batch.probs}
    if at_input_resolution:
        # Every scale's inverse depth and mask upsampled to the input resolution, scales on axis 2 (the softmax is
        # upsampled inside semantic_consistency, fused with L_sc on CPU).
        seg_scales = [s for s, d in enumerate(batch.disp) if tuple(d.shape[-2:]) in probs_at]
        return _consistency_terms(batch.images, batch.K, torch.cat([upsampled(d, full) for d in batch.disp], dim=2),
                                  torch.cat([upsampled(m, full) for m in batch.mask], dim=2), t_pairs,
                                  [probs_at[tuple(batch.disp[s].shape[-2:])] for s in seg_scales], seg_scales,
                                  diagnostics)
    # At each scale's own size (SfMLearner, vid2depth): the frames area-downsampled, the intrinsics scaled.
    totals: dict[str, torch.Tensor] = {}
    for s, (disp, mask) in enumerate(zip(batch.disp, batch.mask)):
        size = tuple(disp.shape[-2:])
        probs = [probs_at[size]] if size in probs_at else []
        terms = _consistency_terms(batch.images_at(size), _scale_intrinsics_to(batch.K, full, size), disp, mask,
                                   t_pairs, probs, [0] if probs else [], diagnostics and s == 0)
        for name, value in terms.items():
            totals[name] = totals[name] + value if name in totals else value
    return totals


def _consistency_terms(images: torch.Tensor, K: torch.Tensor, disp: torch.Tensor, mask: torch.Tensor,
                       t_pairs: torch.Tensor, probs: list[torch.Tensor], seg_scales: list[int],
                       diagnostics: bool = False) -> dict[str, torch.Tensor]:
    """Eqs. 2-4 for S depth maps per frame at the frames' resolution, summed over the S maps and the 4 directed
    pairs, each pair's value being its batch mean.

    Every map of a directed pair warps the same source frame, so the S maps ride along the rows of one sampling
    grid: the source (B*4, 3, H, W) is sampled at a (B*4, S*H, W) grid and nothing is repeated per map.
    Coordinates come from :func:`bss.geometry.transfer` (no point cloud); the losses from bss.fused_losses.

    Args:
        images: (B, 3, 3, H, W) frames; K: (B, 3, 3) at (H, W); t_pairs: (B*4, 4, 4) T_{t->t'} of the pairs.
        disp, mask: (B, 3, S, H, W) inverse depth and outlier mask of every frame, S maps.
        probs: softmax (B, 3, C, Hs, Ws) of the maps listed in `seg_scales` (indices into S), each at (H, W) or
            smaller (upsampled bilinearly to it inside L_sc), or [] (no L_sc).
        diagnostics: also the :data:`RECON_TERMS` of map 0 (no gradient).
    """
    b, _, n_maps, h, w = disp.shape
    pairs = b * NUM_PAIRS
    depth = _targets(1.0 / disp).flatten(0, 1)  # (B*4, S, H, W) of each pair's target
    coords = transfer(depth, K.repeat_interleave(NUM_PAIRS, 0), t_pairs)  # (B*4, S, H, W, 2)
    grid = coords.view(pairs, n_maps * h, w, 2)
    # Per-pixel weight O * V of each pair and map, (B*4, S, H, W), and 1/|V| of each, (B*4, S).
    valid = valid_mask(grid, h, w).view(pairs, n_maps, h, w)
    weight = _targets(mask).flatten(0, 1) * valid
    inv_count = 1.0 / valid.sum(dim=(2, 3)).clamp_min(1.0)
    source, target = _sources(images).flatten(0, 1), _targets(images).flatten(0, 1)  # (B*4, 3, H, W)
    warped = bilinear_sample(source, grid).view(pairs, 3, n_maps, h, w)
    # Each sum over pairs, maps and pixels divided by B: the sum over maps and pairs of each pair's batch mean.
    pho, ssim_ = photometric_ssim(warped, target, weight, inv_count, 1.0 / b, _photometric_ssim_torch)
    terms = {"photometric": pho, "ssim": ssim_}
    if diagnostics:
        terms.update(_recon_terms(warped[:, :, 0].detach(), target, source, valid[:, :1]))
    if seg_scales:
        # Detached geometry and mask: L_sc trains the segmentation network only (paper §III-C).
        rows = _index(tuple(seg_scales), coords.device)
        terms["semantic_consistency"] = semantic_consistency(
            probs, coords.detach().index_select(1, rows), weight.detach().index_select(1, rows),
            inv_count.index_select(1, rows), 1.0 / b, _TARGET_FRAMES, _SOURCE_FRAMES, _semantic_consistency_torch)
    return terms


def prior_terms(batch: SnippetTerms) -> dict[str, torch.Tensor]:
    """Prior losses (eqs. 5-8) summed over scales and the 3 frames, each frame's value being its batch mean.

    Returns:
        {"smoothness", "outlier"[, "depth_prior"][, "semantic_prior"]} -> scalar; L_D needs teacher_disp,
        L_S needs teacher_probs.
    """
    smooth, outlier, depth_prior, semantic_prior = [], [], [], []
    for s, (disp, mask) in enumerate(zip(batch.disp, batch.mask)):
        images = batch.images_at(disp.shape[-2:])
        smooth.append(smoothness_loss(disp.flatten(0, 1), images.flatten(0, 1)))
        outlier.append(outlier_loss(mask.flatten(0, 1)))
        if batch.teacher_disp is not None:
            depth_prior.append(depth_prior_loss(disp.flatten(0, 1), batch.teacher_disp[s].flatten(0, 1)))
    if batch.teacher_probs is not None:
        for probs, teacher in zip(batch.probs, batch.teacher_probs):
            semantic_prior.append(semantic_prior_loss(probs.flatten(0, 1), teacher.flatten(0, 1)))
    # x3: the sum over frames of batch means (each call averaged over the B*3 stacked frames).
    terms = {"smoothness": torch.stack(smooth).sum(), "outlier": torch.stack(outlier).sum()}
    if depth_prior:
        terms["depth_prior"] = torch.stack(depth_prior).sum()
    if semantic_prior:
        terms["semantic_prior"] = torch.stack(semantic_prior).sum()
    return {name: NUM_FRAMES * value for name, value in terms.items()}


def snippet_loss(batch: SnippetTerms, weights: Any, at_input_resolution: bool = True,
                 diagnostics: bool = False) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The total of §III-D: L = sum_s sum_t [L^s_prior,t + sum_{t' in n(t)} L^s_{t->t'}].

    Args:
        batch: the snippets' network outputs (:class:`SnippetTerms`).
        weights: any object with float attributes named as :data:`TERM_NAMES` (bss.config.LossWeights).
        at_input_resolution: where eqs. 2-4 of each scale run (:func:`view_synthesis_terms`).
        diagnostics: also return the untrained :data:`RECON_TERMS` (:func:`view_synthesis_terms`).
    Returns:
        total: scalar, sum of weight * term.
        terms: unweighted scalars keyed by :data:`TERM_NAMES`, each summed over scales and frames / directed
            pairs (see :func:`view_synthesis_terms`, :func:`prior_terms`), then the RECON_TERMS if asked for. Terms
            whose inputs are None (probs, teacher_disp, teacher_probs) are absent, not zero.
    """
    missing = [name for name in TERM_NAMES if not hasattr(weights, name)]
    if missing:
        raise ValueError(f"weights: missing attribute(s) {missing}; expected all of {list(TERM_NAMES)}")
    found = {**view_synthesis_terms(batch, at_input_resolution, diagnostics), **prior_terms(batch)}
    terms = {name: found[name] for name in TERM_NAMES if name in found}
    total = sum(float(getattr(weights, name)) * value for name, value in terms.items())
    return total, {**terms, **{name: found[name] for name in RECON_TERMS if name in found}}


RECON_TERMS = ("recon_error", "recon_identity")  # logged beside the losses, not trained


@torch.no_grad()
def reconstruction_errors(images: torch.Tensor, disp: torch.Tensor, poses: torch.Tensor,
                          K: torch.Tensor) -> dict[str, torch.Tensor]:
    """Unweighted full-resolution reconstruction error of the 4 directed pairs, beside not warping at all.

    The trained L_pho is weighted by the outlier mask O, which the optimiser can lower instead of the error;
    these two numbers show whether the warp itself explains the frames: `recon_error` = mean |I_t - I_t'->t|
    over valid pixels (V only, no O), `recon_identity` = mean |I_t - I_t'| (the zero-motion warp), both in
    [0, 1] intensity units, averaged over pairs and colour channels. A warp that learned must be below identity.
    The definition: training takes the same numbers from the warp its losses made (view_synthesis_terms'
    `diagnostics`), which tests hold to this function.

    images: (B, 3, 3, H, W); disp: (B, 3, 1, H, W) finest-scale inverse depth; poses: (B, 2, 6); K: (B, 3, 3).
    """
    target, source = _targets(images).flatten(0, 1), _sources(images).flatten(0, 1)  # (B*4, 3, H, W)
    depth_t = _targets(1.0 / disp).flatten(0, 1)
    warped, valid = inverse_warp(source, depth_t, _pair_transforms(poses), K.repeat_interleave(4, 0))
    return _recon_terms(warped, target, source, valid)


def _recon_terms(warped: torch.Tensor, target: torch.Tensor, source: torch.Tensor,
                 valid: torch.Tensor) -> dict[str, torch.Tensor]:
    """:data:`RECON_TERMS` of P pairs: warped, target, source (P, 3, H, W), valid (P, 1, H, W)."""
    error = ((warped - target).abs().mean(dim=1, keepdim=True) * valid).sum(dim=(1, 2, 3))
    return dict(zip(RECON_TERMS, ((error / valid.sum(dim=(1, 2, 3)).clamp_min(1.0)).mean(),
                                  (source - target).abs().mean())))
