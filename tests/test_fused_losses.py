"""The fused CPU kernels of eqs. 2-4 (bss/csrc/pixel_losses.cpp via bss.fused_losses) against the torch path of the
same equations in bss.losses: values and gradients in float64, float64 gradchecks, the same bits at 1 and 2 threads,
frames and coordinates at the edges (2-pixel images, samples partly and wholly outside, points behind the camera,
zero weights), the switch and the fallback."""
import warnings

import pytest
import torch

import bss.fused_losses as fused
from bss.geometry import _OUTSIDE
from bss.losses import _TARGET_FRAMES, _SOURCE_FRAMES, _photometric_ssim_torch, _semantic_consistency_torch

pytestmark = pytest.mark.skipif(not fused.enabled(torch.device("cpu")), reason="the fused kernel cannot be built here")


def pixel_inputs(pairs=3, channels=3, maps=2, h=6, w=9, seed=0, dtype=torch.float64):
    """Warps near their targets, weights with zeros, inverse counts as the losses make them."""
    g = torch.Generator().manual_seed(seed)
    target = torch.rand(pairs, channels, h, w, generator=g, dtype=dtype)
    warped = (target.unsqueeze(2) + 0.3 * torch.randn(pairs, channels, maps, h, w, generator=g, dtype=dtype))
    keep = torch.rand(pairs, maps, h, w, generator=g) > 0.2
    weight = torch.rand(pairs, maps, h, w, generator=g, dtype=dtype) * keep
    inv_count = 1.0 / (1.0 + torch.rand(pairs, maps, generator=g, dtype=dtype) * h * w)
    return warped.requires_grad_(), target, weight.requires_grad_(), inv_count


def semantic_inputs(b=2, classes=4, maps=2, h=6, w=9, seed=0, dtype=torch.float64, sizes=None):
    """Softmax maps, at (h, w) or at `sizes` (one (h_s, w_s) per map, to be upsampled); coordinates inside, partly
    outside (within a pixel of the border), wholly outside and behind the camera (the _OUTSIDE value of
    bss.geometry.transfer), some exactly on pixel centres; weights with zeros."""
    g = torch.Generator().manual_seed(seed)
    sizes = sizes or [(h, w)] * maps
    probs = [torch.rand(b, 3, classes, *size, generator=g, dtype=dtype).softmax(2).requires_grad_() for size in sizes]
    n = b * len(_TARGET_FRAMES)
    x = torch.rand(n, maps, h, w, generator=g, dtype=dtype) * (w + 1) - 1.0  # [-1, w]: some corners outside
    y = torch.rand(n, maps, h, w, generator=g, dtype=dtype) * (h + 1) - 1.0
    x[:, :, 0, :3] = torch.tensor([0.0, 2.0, w - 1.0], dtype=dtype)  # on pixel centres and the last column
    x[:, :, 1, 0], y[:, :, 1, 1] = _OUTSIDE, 3.0 * h  # behind the camera; far below the frame
    coords = torch.stack([x, y], dim=-1)
    weight = torch.rand(n, maps, h, w, generator=g, dtype=dtype) * (torch.rand(n, maps, h, w, generator=g) > 0.2)
    weight[:, :, 1, :2] = 0.7  # the far-outside samples still count (the sample is 0 there)
    inv_count = 1.0 / (1.0 + torch.rand(n, maps, generator=g, dtype=dtype) * h * w)
    return probs, coords, weight, inv_count


def kernel_photometric_ssim(*args):
    return fused.photometric_ssim(*args, torch_path=_photometric_ssim_torch)


def kernel_semantic(probs, coords, weight, inv_count, scale=0.5):
    return fused.semantic_consistency(probs, coords, weight, inv_count, scale, _TARGET_FRAMES, _SOURCE_FRAMES,
                                      _semantic_consistency_torch)


@pytest.mark.parametrize("shape", [dict(), dict(maps=1, h=2, w=2), dict(pairs=1, channels=1, maps=3, h=3, w=11)])
def test_photometric_ssim_kernel_equals_the_torch_path_in_value_and_gradient(shape):
    warped, target, weight, inv_count = pixel_inputs(**shape)
    got = kernel_photometric_ssim(warped, target, weight, inv_count, 0.25)
    want = _photometric_ssim_torch(warped, target, weight, inv_count, 0.25)
    assert type(got[0].grad_fn).__name__ == "_PhotometricSSIMBackward"  # the kernel ran, not the torch path
    for g, w_ in zip(got, want):
        torch.testing.assert_close(g, w_, rtol=1e-12, atol=1e-14)
    for k in range(2):  # each loss alone, then both with other incoming gradients
        upstream = [(1.0, 0.0), (0.0, 1.0), (0.3, -2.0)][k]
        mix = lambda pair: upstream[0] * pair[0] + upstream[1] * pair[1]  # noqa: E731
        g_got = torch.autograd.grad(mix(got), (warped, weight), retain_graph=True)
        g_want = torch.autograd.grad(mix(want), (warped, weight), retain_graph=True)
        for a, b in zip(g_got, g_want):
            torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-13)


def test_photometric_ssim_kernel_passes_gradcheck():
    warped, target, weight, inv_count = pixel_inputs(pairs=2, maps=2, h=4, w=5, seed=3)
    assert torch.autograd.gradcheck(lambda y, w: kernel_photometric_ssim(y, target, w, inv_count, 0.5),
                                    (warped, weight), eps=1e-6, atol=1e-8)


@pytest.mark.parametrize("shape", [
    dict(), dict(b=1, classes=2, maps=1, h=2, w=3),
    # coarse maps upsampled inside the kernel: the default's x4 and x8, uneven ratios, a single row and column
    dict(classes=5, maps=3, h=16, w=24, sizes=[(16, 24), (4, 6), (2, 3)]),
    dict(maps=3, sizes=[(4, 5), (1, 9), (6, 1)]),
])
def test_semantic_kernel_equals_the_torch_path_in_value_and_gradient(shape):
    probs, coords, weight, inv_count = semantic_inputs(**shape)
    got = kernel_semantic(probs, coords, weight, inv_count)
    want = _semantic_consistency_torch(probs, coords, weight, inv_count, 0.5, _TARGET_FRAMES, _SOURCE_FRAMES)
    assert type(got.grad_fn).__name__ == "_SemanticConsistencyBackward"
    torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-14)
    for a, b in zip(torch.autograd.grad(2.0 * got, probs), torch.autograd.grad(2.0 * want, probs)):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-13)


def test_semantic_kernel_passes_gradcheck():
    probs, coords, weight, inv_count = semantic_inputs(b=1, classes=3, maps=2, h=4, w=5, seed=2, sizes=[(4, 5), (2, 3)])
    assert torch.autograd.gradcheck(lambda *p: kernel_semantic(list(p), coords, weight, inv_count), tuple(probs),
                                    eps=1e-6, atol=1e-8)


def test_kernels_give_the_same_bits_at_1_and_2_threads():
    before = torch.get_num_threads()
    results = []
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            warped, target, weight, inv_count = pixel_inputs(pairs=8, maps=4, h=16, w=24, dtype=torch.float32)
            losses = kernel_photometric_ssim(warped, target, weight, inv_count, 0.25)
            pixel_grads = torch.autograd.grad(losses[0] + 0.7 * losses[1], (warped, weight))
            probs, coords, sweight, sinv = semantic_inputs(b=4, maps=3, h=16, w=24, dtype=torch.float32,
                                                           sizes=[(16, 24), (4, 6), (2, 3)])
            sc = kernel_semantic(probs, coords, sweight, sinv)
            results.append([*losses, *pixel_grads, sc, *torch.autograd.grad(sc, probs)])
    finally:
        torch.set_num_threads(before)
    for a, b in zip(*results):
        assert torch.equal(a, b)


def test_the_switch_and_a_failed_build_fall_back_to_the_torch_path(monkeypatch):
    warped, target, weight, inv_count = pixel_inputs()
    want = _photometric_ssim_torch(warped, target, weight, inv_count, 1.0)
    monkeypatch.setenv(fused.ENV_SWITCH, "0")
    assert fused.pixel_loss_path("cpu") == "torch"
    assert fused.photometric_ssim(warped, target, weight, inv_count, 1.0, lambda *a: "torch path") == "torch path"
    monkeypatch.delenv(fused.ENV_SWITCH)
    assert fused.pixel_loss_path("cpu").startswith("fused")
    assert not fused.enabled(torch.device("meta"))  # any device but the CPU takes the torch path

    def fail(**kwargs):
        raise OSError("no compiler")

    monkeypatch.setattr(fused, "_state", {})
    monkeypatch.setattr("torch.utils.cpp_extension.load", fail)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        got = kernel_photometric_ssim(warped, target, weight, inv_count, 1.0)
    assert [str(w.message) for w in caught] == [
        "bss: the fused loss kernel pixel_losses.cpp could not be built (OSError: no compiler); using the torch path"]
    assert all(torch.equal(a, b) for a, b in zip(got, want))
    assert fused.pixel_loss_path("cpu") == "torch"


def test_the_kernels_reject_inputs_of_other_shapes():
    warped, target, weight, inv_count = pixel_inputs()
    with pytest.raises(RuntimeError, match=r"weight: expected \(P, S, H, W\)"):
        kernel_photometric_ssim(warped, target, weight[:, :1], inv_count, 1.0)
    probs, coords, sweight, sinv = semantic_inputs()
    with pytest.raises(RuntimeError, match=r"coords: expected \(B\*Q, S, H, W, 2\)"):
        kernel_semantic(probs, coords[:, :1], sweight, sinv)


def test_processes_with_either_ninja_first_on_path_share_one_build(tmp_path):
    """A process whose PATH finds another ninja first (the system's, where the environment's bin/ is not on PATH)
    loads the build the environment's ninja made instead of rebuilding it: ninja's log gains no line."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    load = "import torch, bss.fused_losses as f; f._extension(); print(f._state['module'].__file__)"
    env_bin = str(Path(sys.executable).parent)
    other = tmp_path / "bin"  # a ninja of its own first on PATH, whatever this machine has
    other.mkdir()
    (other / "ninja").write_text("#!/bin/sh\necho 'the wrong ninja ran' >&2\nexit 1\n")
    (other / "ninja").chmod(0o755)
    paths = {"env first": os.pathsep.join([env_bin, os.environ["PATH"]]),
             "another ninja first": os.pathsep.join([str(other), os.environ["PATH"]])}
    def load_in_process(path: str) -> Path:
        done = subprocess.run([sys.executable, "-c", load], env={**os.environ, "PATH": path}, capture_output=True,
                              text=True, cwd=Path(fused.__file__).parents[1], timeout=300)
        assert done.returncode == 0 and "could not be built" not in done.stderr, (path, done.stderr[-1000:])
        return Path(done.stdout.strip())

    first = load_in_process(paths["env first"])  # builds if this machine has no build yet
    log = (first.parent / ".ninja_log").read_text()
    assert load_in_process(paths["another ninja first"]) == first
    assert (first.parent / ".ninja_log").read_text() == log
