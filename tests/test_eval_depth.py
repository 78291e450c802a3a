"""Eigen depth protocol: Garg crop indices, the seven metrics, median scaling before clipping, Scale column."""
import math

import numpy as np
import pytest
import torch

from bss.evaluate.depth import (DepthMeter, DepthProtocol, depth_errors, disp_to_depth, evaluate_image,
                                garg_crop, protocol_for, valid_mask)

EIGEN = DepthProtocol("eigen", 1e-3, 80.0, True)
NO_CROP = DepthProtocol("outdoor", 1e-3, 80.0, False)


@pytest.mark.parametrize("size, bounds", [((375, 1242), (153, 371, 44, 1197)),
                                          # 0.99189189 * 370 = 366.99999 and 0.96405229 * 1224 = 1180.000003
                                          ((370, 1224), (151, 366, 43, 1180))])
def test_garg_crop_bounds_as_sfmlearner_casts_them(size, bounds):
    assert garg_crop(*size) == bounds
    top, bottom, left, right = bounds
    mask = valid_mask(np.full(size, 10.0), EIGEN)
    assert mask.sum() == (bottom - top) * (right - left)
    assert mask[top, left] and mask[bottom - 1, right - 1]
    assert not mask[top - 1, left] and not mask[bottom, left] and not mask[top, left - 1] and not mask[top, right]


def test_seven_metrics_known_values():
    gt = np.array([1.0, 2.0, 4.0, 2.0])
    pred = np.array([1.0, 1.0, 8.0, 3.0])  # ratios max(gt/pred, pred/gt) = 1, 2, 2, 1.5
    e = depth_errors(gt, pred)
    assert e["abs_rel"] == pytest.approx((0 + 0.5 + 1 + 0.5) / 4)
    assert e["sq_rel"] == pytest.approx((0 + 1 / 2 + 16 / 4 + 1 / 2) / 4)
    assert e["rmse"] == pytest.approx(math.sqrt((0 + 1 + 16 + 1) / 4))
    assert e["rmse_log"] == pytest.approx(math.sqrt((0 + 2 * math.log(2) ** 2 + math.log(1.5) ** 2) / 4))
    assert (e["a1"], e["a2"], e["a3"]) == pytest.approx((0.25, 0.5, 0.5))  # 1.5 < 1.5625; 2 > 1.953


def test_median_scaling_happens_before_clipping_and_invalid_gt_is_ignored():
    gt = np.array([[10.0, 20.0], [30.0, 0.0], [100.0, 20.0]])  # 0: no measurement; 100 > 80: outside caps
    pred = np.array([[90.0, 100.0], [110.0, 1.0], [1.0, 500.0]])
    # valid pixels: gt 10, 20, 30, 20 with pred 90, 100, 110, 500; medians 20 and 105 -> scale 20/105
    errors, scale = evaluate_image(gt, pred, NO_CROP)
    assert scale == pytest.approx(20 / 105)
    scaled = np.clip(np.array([90.0, 100.0, 110.0, 500.0]) * scale, 1e-3, 80.0)  # 500*0.19 = 95.2 -> clipped 80
    assert scaled[-1] == 80.0
    assert errors == pytest.approx(depth_errors(np.array([10.0, 20.0, 30.0, 20.0]), scaled))
    # clipping first would give medians over (80, 80, 80, 80): a different scale
    assert scale != pytest.approx(20 / 80)


def test_prediction_below_the_cap_is_clipped_up():
    gt = np.array([[1.0, 1.0, 1.0]])
    pred = np.array([[1.0, 1.0, 1e-6]])
    errors, scale = evaluate_image(gt, pred, NO_CROP)
    assert scale == 1.0
    assert errors["abs_rel"] == pytest.approx((1 - 1e-3) / 3)


def test_garg_crop_excludes_errors_outside_it():
    gt = np.full((375, 1242), 10.0)
    pred = gt.copy()
    pred[:153] = 1.0  # wrong only above the crop
    errors, scale = evaluate_image(gt, pred, EIGEN)
    assert scale == 1.0 and errors["abs_rel"] == pytest.approx(0.0) and errors["a1"] == 1.0
    errors, _ = evaluate_image(gt, pred, NO_CROP)
    assert errors["abs_rel"] > 0


def test_scale_column_is_the_mean_of_per_image_factors_and_empty_images_are_skipped():
    meter = DepthMeter(NO_CROP)
    gt = np.full((2, 2), 4.0)
    meter.update(gt, gt / 2)  # factor 2
    meter.update(gt, gt / 4)  # factor 4
    meter.update(np.zeros((2, 2)), gt)  # no valid ground truth
    result = meter.result()
    assert result["scale"] == pytest.approx(3.0)
    assert result["abs_rel"] == pytest.approx(0.0)
    assert meter.count == 2 and meter.skipped == 1


def test_protocols_by_test_dataset():
    out, ind = (1e-3, 80.0), (1e-3, 10.0)
    assert protocol_for("k", out, ind).garg_crop
    assert not protocol_for("cs", out, ind).garg_crop
    sn = protocol_for("sn", out, ind)
    assert (sn.max_depth, sn.garg_crop) == (10.0, False)
    indoor = protocol_for("sn", out, ind)
    errors, _ = evaluate_image(np.array([[2.0, 12.0]]), np.array([[2.0, 1.0]]), indoor)  # 12 m > 10 m cap
    assert errors["abs_rel"] == 0.0
    with pytest.raises(ValueError, match="no depth protocol"):
        protocol_for("x", out, ind)


def test_disp_to_depth_inverts_then_resizes_to_gt_size():
    disp = torch.full((2, 1, 4, 8), 0.5)
    depth = disp_to_depth(disp, (6, 10))
    assert depth.shape == (2, 6, 10)
    np.testing.assert_allclose(depth, 2.0)
    ramp = torch.tensor([[[[1.0, 0.5]]]])  # depths 1 and 2: bilinear on depth gives 1.5 in the middle
    assert disp_to_depth(ramp, (1, 2))[0].tolist() == [[1.0, 2.0]]
    with pytest.raises(ValueError, match=r"\(B, 1, h, w\)"):
        disp_to_depth(torch.ones(2, 4, 8), (4, 8))
