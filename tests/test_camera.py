"""bss.data.synthetic.camera: each effect against a hand-computed value, and a camera that leaves depth, labels
and poses exact."""
import dataclasses

import numpy as np
import pytest

from bss.data import synthetic
from bss.data.synthetic import camera as cameras
from bss.data.synthetic.scene import intrinsics

H, W = 16, 24
K = intrinsics(H, W, 60.0)
STILL = np.eye(4)
# a camera with every effect off: what each test switches on is all that acts
PLAIN = cameras.Camera(model="test", exposure_s=0.0, key=0.5, ae_lag=0.0, ae_hunt=0.0, wb_drift=0.0, read_noise=0.0,
                       shot_noise=0.0, vignetting=0.0, flare=0.0, bloom=0.0, tone=0.0)


def _view(radiance, depth=None, pose=STILL, earlier=STILL, t=0.0):
    depth = np.full((H, W), 5.0, np.float32) if depth is None else depth
    return cameras.View(np.asarray(radiance, np.float32), depth, pose, earlier, t)


def _expose(camera, views, between=1, fps=10.0, seed=0, **kw):
    return cameras.expose(camera, views, K, fps, between, np.random.default_rng(seed), **kw)


def test_auto_exposure_aims_the_metered_mean_at_its_key():
    grey = np.full((H, W, 3), 0.2)
    out = _expose(PLAIN, [_view(grey)])
    assert np.all(np.abs(out - 0.5 * 255) <= 1)  # gain 0.5 / 0.2: every pixel at the key (metering in fixed point)


def test_auto_exposure_lags_a_change_of_light_by_its_share_per_video_frame():
    """The light doubles between frames 3 video frames apart, lag 0.5: the gain closes 1 - 0.5^3 of its gap."""
    camera = dataclasses.replace(PLAIN, ae_lag=0.5)
    views = [_view(np.full((H, W, 3), 0.1)), _view(np.full((H, W, 3), 0.2))]
    out = _expose(camera, views, between=3)
    gain = 2.5 + 0.125 * (5.0 - 2.5)  # targets 5.0 then 2.5
    assert abs(out[0].mean() - 0.5 * 255) <= 1
    assert abs(out[1].mean() - gain * 0.2 * 255) <= 1 and gain * 0.2 > 0.55  # no lag would give 0.5


def test_vignetting_darkens_the_corners_by_its_share():
    camera = dataclasses.replace(PLAIN, vignetting=0.4)
    falloff = cameras._vignette(camera, H, W)[..., 0]
    assert falloff[0, 0] == pytest.approx(0.6) and falloff[-1, -1] == pytest.approx(0.6)
    assert falloff.max() == pytest.approx(1.0, abs=0.01) and np.all(falloff > 0.59)


def test_noise_has_the_sensor_models_spread_and_is_new_every_frame():
    camera = dataclasses.replace(PLAIN, read_noise=0.02, shot_noise=0.002)
    big = (200, 300)
    sigma = np.sqrt(0.02 ** 2 + 0.002 * 0.5)
    noise = cameras._gaussian(np.random.default_rng(1), big)
    assert abs(noise.mean()) < 0.01 and noise.std() == pytest.approx(1.0, abs=0.01)
    depth = np.full(big, 5.0, np.float32)
    views = [cameras.View(np.full((*big, 3), 0.25, np.float32), depth, STILL, STILL, 0.0)] * 2
    out = cameras.expose(camera, views, intrinsics(*big, 60.0), 10.0, 1, np.random.default_rng(2)).astype(float)
    assert (out[0] / 255).std() == pytest.approx(sigma, rel=0.05)  # at the key 0.5, plus rounding
    assert not np.array_equal(out[0], out[1])


def test_motion_blur_averages_along_the_flow_of_the_exposure():
    """A sideways step of 1 m at 5 m is f / 5 pixels of flow; an exposure of half the frame time smears a
    vertical edge over half of it, and a still camera leaves the radiance as it is."""
    radiance = np.zeros((H, W, 3), np.float32)
    radiance[:, W // 2:] = 1.0
    earlier = np.eye(4)
    earlier[0, 3] = -1.0  # the camera was 1 m to the left a frame ago: points sat f/5 px further right
    blurred = cameras.motion_blur(_view(radiance, earlier=earlier), K, 0.5)
    flow = K[0, 0] * 1.0 / 5.0
    row = blurred[H // 2, :, 0]
    assert np.array_equal(cameras.motion_blur(_view(radiance), K, 0.5), radiance)
    smear = 0.5 * flow  # the camera moved right during the exposure: the bright half reaches further left
    assert row[: W // 2 - int(np.ceil(smear))].max() == 0 and row[W // 2:].min() == 1
    assert row.sum() == pytest.approx(W - W // 2 + smear / 2, abs=0.05)  # the edge moves by half the smear


def test_bloom_spreads_light_above_saturation_and_nothing_below():
    camera = dataclasses.replace(PLAIN, bloom=0.5, key=0.25)
    radiance = np.full((H, W, 3), 0.1, np.float32)
    radiance[8, 12] = 2.0  # a lamp
    out = _expose(camera, [_view(radiance)]).astype(float)
    plain = _expose(PLAIN.__class__(**{**dataclasses.asdict(camera), "bloom": 0.0}), [_view(radiance)]).astype(float)
    assert out[0, 8, 11].mean() > plain[0, 8, 11].mean() and out[0, 0, 0].mean() == plain[0, 0, 0].mean()


def test_flare_grows_as_the_camera_faces_the_sun():
    camera = dataclasses.replace(PLAIN, flare=0.3)
    ahead = cameras.flare(camera, STILL, K, (0.0, 0.0, 1.0), H, W)[..., 0]  # the sun on the optical axis
    aside = cameras.flare(camera, STILL, K, (1.0, 0.0, 1.0), H, W)[..., 0]  # 45 degrees off
    behind = cameras.flare(camera, STILL, K, (0.0, 0.0, -1.0), H, W)
    assert ahead.max() == pytest.approx(0.3, rel=0.02) and ahead.max() > aside.max() > 0 and not behind.any()
    f, veil = K[0, 0], cameras._FLARE_VEIL
    r2 = (f + K[0, 2]) ** 2 + K[1, 2] ** 2  # pixel (0, 0) from the sun's image point (f + cx, cy)
    assert aside[0, 0] == pytest.approx(0.3 * 0.5 * ((1 - veil) * f * f / (f * f + 4 * r2) + veil))  # cos^2 45


def test_tone_curve_compresses_highlights_and_keeps_black_and_white():
    camera = dataclasses.replace(PLAIN, tone=0.6)
    x = np.array([0.0, 0.25, 1.0, 3.0], np.float32)
    assert np.allclose(cameras._read_out(camera, x), [0.0, 1.6 * 0.25 / 1.15, 1.0, 1.0])


@pytest.mark.parametrize("world", synthetic.WORLDS)
def test_a_camera_changes_the_frames_only(world):
    skip = {"snippet_skip": 2} if world in synthetic.OUTDOOR else {}
    spec = synthetic.WorldSpec(world, 5, 32, 64, **skip)
    ref = ("probe", "labelled_snippets", 1) if world != "sun" else ("train", "frames", 1)
    clean, shot = synthetic.render_item(spec, ref), synthetic.render_item(dataclasses.replace(spec, camera=True), ref)
    assert np.array_equal(clean.depth, shot.depth) and np.array_equal(clean.labels, shot.labels)
    assert np.array_equal(clean.poses, shot.poses) and np.array_equal(clean.intrinsics, shot.intrinsics)
    assert not np.array_equal(clean.images, shot.images)
    assert np.abs(clean.images.astype(int) - shot.images.astype(int)).mean() > 2  # a visible change
    again = synthetic.render_item(dataclasses.replace(spec, camera=True), ref)
    assert np.array_equal(again.images, shot.images)  # seeded by the item
