"""Class IoU: known values on small hand-computed label maps (void, absent classes, sun2sn mapping)."""
import numpy as np
import pytest
import torch

from bss.data.classes import SCANNET_20, SUN_TO_SCANNET, SUNRGBD_37, VOID
from bss.evaluate import class_slug
from bss.evaluate.segmentation import SegmentationMeter, confusion_matrix, eval_spec, iou_from_confusion

V = VOID


def t(rows):
    return torch.tensor([rows], dtype=torch.long)


def test_confusion_matrix_ignores_void_and_counts_by_hand():
    gt = t([[0, 0, 1], [1, V, 2]])
    pred = t([[0, 1, 1], [1, 2, 2]])  # the void pixel's prediction (2) must not count
    cm = confusion_matrix(pred, gt, 3)
    assert cm.tolist() == [[1, 1, 0, 0], [0, 2, 0, 0], [0, 0, 1, 0]]
    result = iou_from_confusion(cm, ("a", "b", "c"))
    # IoU_a = 1 / (2 + 1 - 1); IoU_b = 2 / (2 + 3 - 2); IoU_c = 1 / 1
    np.testing.assert_allclose(result.iou, [50.0, 200 / 3, 100.0])
    assert result.miou == pytest.approx((50 + 200 / 3 + 100) / 3)
    assert result.skipped == []


def test_class_absent_from_both_is_skipped_but_false_positive_class_counts_as_zero():
    gt = t([[0, 0, 1, 1]])
    pred = t([[0, 0, 1, 2]])  # class 2 predicted but never in gt -> IoU 0, counted; class 3 absent -> skipped
    result = iou_from_confusion(confusion_matrix(pred, gt, 4), ("a", "b", "c", "d"))
    assert result.skipped == ["d"]
    assert np.isnan(result.iou[3])
    np.testing.assert_allclose(result.iou[:3], [100.0, 50.0, 0.0])
    assert result.miou == pytest.approx(50.0)
    assert result.per_class() == {"a": 100.0, "b": 50.0, "c": 0.0}


def test_one_matrix_over_the_test_set_not_a_mean_of_images():
    spec = eval_spec("cs", "cs")
    meter = SegmentationMeter(spec)
    meter.update(t([[0, 0]]), t([[0, 1]]))  # image 1: class 0 IoU 1/2
    meter.update(t([[0, 0, 0, 0]]), t([[0, 0, 0, 0]]))  # image 2: class 0 IoU 1
    result = meter.result()
    # pooled: TP 5, FP 1, FN 0 for class 0 -> 5/6 (a per-image mean would give 3/4)
    assert result.iou[0] == pytest.approx(500 / 6)
    assert result.iou[1] == 0.0


def test_sun2sn_maps_shared_classes_counts_sun_only_as_wrong_and_voids_otherfurniture():
    spec = eval_spec("sun", "sn")
    assert len(spec.evaluated) == 19 and SCANNET_20.index("otherfurniture") not in spec.evaluated
    wall_sun, ceiling_sun = SUNRGBD_37.index("wall"), SUNRGBD_37.index("ceiling")
    wall_sn, other_sn = SCANNET_20.index("wall"), SCANNET_20.index("otherfurniture")
    chair_sun, chair_sn = SUNRGBD_37.index("chair"), SCANNET_20.index("chair")
    assert SUN_TO_SCANNET[chair_sun] == chair_sn
    meter = SegmentationMeter(spec)
    gt = t([[wall_sn, wall_sn, chair_sn, other_sn]])
    pred = t([[wall_sun, ceiling_sun, chair_sun, chair_sun]])  # last pixel: gt otherfurniture -> void
    meter.update(pred, gt)
    result = meter.result()
    assert result.iou[wall_sn] == pytest.approx(50.0)  # the "ceiling" pixel is a miss, not ignored
    assert result.iou[chair_sn] == pytest.approx(100.0)  # the otherfurniture pixel is not a false positive
    assert result.miou == pytest.approx(75.0)
    assert "otherfurniture" not in result.skipped and "otherfurniture" not in result.per_class()
    assert len(result.skipped) == 17
    assert meter.cm[wall_sn, -1] == 1  # counted in the "other" column


def test_unknown_mapping_and_bad_shapes_raise():
    with pytest.raises(ValueError, match="no class mapping"):
        eval_spec("cs", "sn")
    with pytest.raises(ValueError, match=r"\(B, H, W\)"):
        confusion_matrix(torch.zeros(1, 2, 2, dtype=torch.long), torch.zeros(1, 2, 3, dtype=torch.long), 3)
    with pytest.raises(ValueError, match="gt holds labels"):
        confusion_matrix(t([[0]]), t([[7]]), 3)
    with pytest.raises(ValueError, match="gt holds labels"):
        SegmentationMeter(eval_spec("cs", "cs")).update(t([[0]]), t([[11]]))


def test_class_slug():
    assert class_slug("shower curtain") == "shower_curtain"


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu():
    gen = torch.Generator().manual_seed(0)
    gt = torch.randint(0, 11, (2, 16, 16), generator=gen)
    gt[0, :4] = VOID
    pred = torch.randint(0, 11, (2, 16, 16), generator=gen)
    cpu = SegmentationMeter(eval_spec("cs", "k"))
    cuda = SegmentationMeter(eval_spec("cs", "k"), device="cuda")
    cpu.update(pred, gt)
    cuda.update(pred.cuda(), gt.cuda())
    assert torch.equal(cpu.cm, cuda.cm.cpu())
