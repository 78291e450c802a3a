"""The batched view-synthesis path of bss.losses equals the plain per-scale, per-pair reference of the benchmark
(bench/reference_view_synthesis.py), in value and in gradient (float64)."""
import sys
from pathlib import Path

import pytest
import torch

from bss.losses import view_synthesis_terms

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench/ is not installed: import it from the root
from bench.reference_view_synthesis import reference_view_synthesis  # noqa: E402
from test_losses import DEVICES, make_snippet  # noqa: E402


@pytest.mark.parametrize("semantic", [True, False])
@pytest.mark.parametrize("batch", [1, 3])
def test_fast_equals_reference(batch, semantic):
    snippet = make_snippet(batch=batch, seed=batch, semantic=semantic, grad=True)
    fast = view_synthesis_terms(snippet)
    reference = reference_view_synthesis(snippet)
    assert sorted(fast) == sorted(reference)
    assert ("semantic_consistency" in fast) == semantic
    inputs = (*snippet.disp, *snippet.mask, snippet.poses, *(snippet.probs or []))
    for name in fast:
        torch.testing.assert_close(fast[name], reference[name], rtol=1e-10, atol=1e-12)
        grads_fast = torch.autograd.grad(fast[name], inputs, retain_graph=True, allow_unused=True)
        grads_ref = torch.autograd.grad(reference[name], inputs, retain_graph=True, allow_unused=True)
        for g_fast, g_ref in zip(grads_fast, grads_ref):
            assert (g_fast is None) == (g_ref is None)
            if g_fast is not None:
                torch.testing.assert_close(g_fast, g_ref, rtol=1e-8, atol=1e-12)


@pytest.mark.parametrize("device", DEVICES)
def test_fast_equals_reference_float32(device):
    snippet = make_snippet(batch=2, dtype=torch.float32, device=device)
    fast, reference = view_synthesis_terms(snippet), reference_view_synthesis(snippet)
    for name in fast:
        torch.testing.assert_close(fast[name], reference[name], rtol=1e-4, atol=1e-5)
