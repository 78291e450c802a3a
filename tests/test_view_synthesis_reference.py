"""Eqs. 1-4: the fused view-synthesis path of bss.losses (view_synthesis_terms, what trains) equals the per-pair
loop over the per-equation functions (bench/reference_view_synthesis.py), in value and in gradient (float64), with
the fused kernels of bss.fused_losses and with the torch path that replaces them off the CPU."""
import pytest
import torch

from bss.fused_losses import ENV_SWITCH

from bench.reference_view_synthesis import reference_view_synthesis
from bss.losses import RECON_TERMS, reconstruction_errors, view_synthesis_terms


@pytest.fixture(params=["kernels", "torch"])
def loss_path(request, monkeypatch):
    """Both paths of the fused losses: the C++ kernels (where they build) and the torch ops."""
    monkeypatch.setenv(ENV_SWITCH, "1" if request.param == "kernels" else "0")
    return request.param


@pytest.mark.parametrize("at_input_resolution", [True, False])
@pytest.mark.parametrize("semantic", [True, False])
@pytest.mark.parametrize("batch", [1, 3])
def test_eqs2_4_fused_path_equals_the_per_equation_functions_in_value_and_gradient(snippet, batch, semantic,
                                                                                    at_input_resolution, loss_path):
    terms = snippet(batch=batch, seed=batch, semantic=semantic, grad=True)
    fused = view_synthesis_terms(terms, at_input_resolution)
    reference = reference_view_synthesis(terms, at_input_resolution)
    assert sorted(fused) == sorted(reference)
    assert ("semantic_consistency" in fused) == semantic
    inputs = (*terms.disp, *terms.mask, terms.poses, *(terms.probs or []))
    for name in fused:
        torch.testing.assert_close(fused[name], reference[name], rtol=1e-10, atol=1e-12)
        grads_fused = torch.autograd.grad(fused[name], inputs, retain_graph=True, allow_unused=True)
        grads_ref = torch.autograd.grad(reference[name], inputs, retain_graph=True, allow_unused=True)
        for g_fused, g_ref in zip(grads_fused, grads_ref):
            assert (g_fused is None) == (g_ref is None)
            if g_fused is not None:
                torch.testing.assert_close(g_fused, g_ref, rtol=1e-8, atol=1e-12)


@pytest.mark.parametrize("at_input_resolution", [True, False])
def test_eqs2_4_fused_path_equals_the_per_equation_functions_in_float32(snippet, device, at_input_resolution,
                                                                        loss_path):
    terms = snippet(batch=2, dtype=torch.float32, device=device)
    fused = view_synthesis_terms(terms, at_input_resolution)
    reference = reference_view_synthesis(terms, at_input_resolution)
    for name in fused:
        torch.testing.assert_close(fused[name], reference[name], rtol=1e-4, atol=1e-5)


def test_the_two_resolutions_differ_and_agree_where_every_scale_is_the_input(snippet):
    terms = snippet(batch=2, seed=5, semantic=True)
    at_input, at_scale = view_synthesis_terms(terms, True), view_synthesis_terms(terms, False)
    assert all(not torch.allclose(at_input[name], at_scale[name]) for name in at_input)  # coarse scales differ
    finest = type(terms)(images=terms.images, K=terms.K, disp=terms.disp[:1], mask=terms.mask[:1], poses=terms.poses,
                         probs=[p for p in terms.probs if p.shape[-2:] == terms.disp[0].shape[-2:]])
    for name, value in view_synthesis_terms(finest, True).items():
        torch.testing.assert_close(value, view_synthesis_terms(finest, False)[name])


@pytest.mark.parametrize("at_input_resolution", [True, False])
def test_the_diagnostics_from_the_losses_warp_equal_reconstruction_errors(snippet, at_input_resolution, loss_path):
    terms = snippet(batch=2, seed=7, grad=True)
    with_diagnostics = view_synthesis_terms(terms, at_input_resolution, diagnostics=True)
    without = view_synthesis_terms(terms, at_input_resolution)
    want = reconstruction_errors(terms.images, terms.disp[0].detach(), terms.poses.detach(), terms.K)
    assert sorted(with_diagnostics) == sorted([*without, *RECON_TERMS])
    for name in RECON_TERMS:
        assert not with_diagnostics[name].requires_grad  # logged, never trained
        torch.testing.assert_close(with_diagnostics[name], want[name], rtol=1e-10, atol=1e-12)
    for name, value in without.items():  # asking for them changes no loss
        assert torch.equal(with_diagnostics[name], value)
