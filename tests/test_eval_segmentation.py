"""Class IoU: known values on small hand-computed label maps (void, absent classes, sun2sn mapping), and the
bincount confusion matrix against the boolean-gather one it replaced, on random labels with void."""
import numpy as np
import pytest
import torch

from bss.data.classes import SCANNET_20, SUN_TO_SCANNET, SUNRGBD_37, VOID
from bss.evaluate import class_slug
from bss.evaluate.segmentation import SegmentationMeter, confusion_matrix, eval_spec, iou_from_confusion

V = VOID


def t(rows):
    return torch.tensor([rows], dtype=torch.long)


def _gather_confusion_matrix(pred, gt, num_classes):
    """The implementation the bincount one replaced: gather the non-void pixels, then count gt * (C+1) + pred."""
    keep = gt != VOID
    index = gt[keep].long() * (num_classes + 1) + pred[keep].long()
    return torch.bincount(index, minlength=num_classes * (num_classes + 1)).reshape(num_classes, num_classes + 1)


def _random_labels(shape, num_classes, void_share, seed, device):
    gen = torch.Generator().manual_seed(seed)
    gt = torch.randint(0, num_classes, shape, generator=gen)
    gt[torch.rand(shape, generator=gen) < void_share] = VOID
    pred = torch.randint(0, num_classes + 1, shape, generator=gen)  # C = "other" included
    return pred.to(device), gt.to(device)


@pytest.mark.parametrize("num_classes,shape,void_share", [(3, (1, 5, 7), 0.3), (11, (2, 64, 128), 0.2),
                                                           (20, (3, 48, 40), 0.0), (20, (1, 9, 9), 1.0)])
def test_confusion_matrix_equals_the_boolean_gather_on_random_labels(num_classes, shape, void_share, device):
    pred, gt = _random_labels(shape, num_classes, void_share, seed=num_classes, device=device)
    cm = confusion_matrix(pred, gt, num_classes)
    assert cm.shape == (num_classes, num_classes + 1) and cm.dtype == torch.long and cm.device == pred.device
    assert torch.equal(cm, _gather_confusion_matrix(pred, gt, num_classes))
    assert int(cm.sum()) == int((gt != VOID).sum())


def test_meter_equals_the_plain_lookups_and_gather_on_random_labels(device):
    spec = eval_spec("sun", "sn")  # a many-to-few mapping with "other" predictions and voided gt classes
    pred = torch.randint(0, len(SUNRGBD_37), (2, 30, 40), generator=torch.Generator().manual_seed(1))
    _, gt = _random_labels((2, 30, 40), len(SCANNET_20), 0.2, seed=2, device="cpu")
    meter = SegmentationMeter(spec, device=device)
    meter.update(pred, gt)
    gt_lut = torch.full((256,), VOID, dtype=torch.long)
    gt_lut[: spec.num_classes] = torch.as_tensor(spec.gt_lut)
    expected = _gather_confusion_matrix(torch.as_tensor(spec.pred_lut)[pred], gt_lut[gt], spec.num_classes)
    assert torch.equal(meter.cm.cpu(), expected)


def test_confusion_matrix_of_nothing_is_zero():
    empty = torch.zeros(0, 4, 4, dtype=torch.long)
    assert torch.equal(confusion_matrix(empty, empty, 3), torch.zeros(3, 4, dtype=torch.long))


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
    for bad_gt in (3, 7, 254, 256, -1):  # neither a class 0..2 nor void: an error, never silently dropped
        with pytest.raises(ValueError, match=rf"gt holds labels outside 0..2 and 255 \(void\), e.g. {bad_gt}$"):
            confusion_matrix(t([[0, 1]]), t([[V, bad_gt]]), 3)
    for bad_pred in (4, -1):
        with pytest.raises(ValueError, match=rf"pred holds indices outside 0..3, e.g. {bad_pred}"):
            confusion_matrix(t([[0, bad_pred]]), t([[0, V]]), 3)  # checked under void pixels too
    meter = SegmentationMeter(eval_spec("cs", "cs"))
    for bad_gt in (11, 300, -2):
        with pytest.raises(ValueError, match=rf"gt holds labels outside 0..10 and 255 \(void\), e.g. {bad_gt}"):
            meter.update(t([[0, 0]]), t([[V, bad_gt]]))
    with pytest.raises(ValueError, match="pred holds indices outside 0..10, e.g. 11"):
        meter.update(t([[11]]), t([[0]]))


def test_class_slug():
    assert class_slug("shower curtain") == "shower_curtain"


def test_meter_on_device_matches_cpu(device):
    gen = torch.Generator().manual_seed(0)
    gt = torch.randint(0, 11, (2, 16, 16), generator=gen)
    gt[0, :4] = VOID
    pred = torch.randint(0, 11, (2, 16, 16), generator=gen)
    cpu = SegmentationMeter(eval_spec("cs", "k"))
    on_device = SegmentationMeter(eval_spec("cs", "k"), device=device)
    cpu.update(pred, gt)
    on_device.update(pred.to(device), gt.to(device))
    assert on_device.cm.device.type == device.type
    assert torch.equal(cpu.cm, on_device.cm.cpu())


def test_the_class_lists_of_datasets_of_other_names_map_by_class_name():
    from bss.data.classes import CITYSCAPES_11

    spec = eval_spec("cs", "mine", test_classes=("road", "car", "person"))  # a user's labels: "person" is not cs's
    road, car, sky = (CITYSCAPES_11.index(c) for c in ("road", "car", "sky"))
    assert spec.evaluated == (0, 1) and spec.gt_lut.tolist() == [0, 1, V]
    assert (spec.pred_lut[road], spec.pred_lut[car], spec.pred_lut[sky]) == (0, 1, 3)  # sky: "other", wrong
    assert "ground truth person -> void" in spec.note
    meter = SegmentationMeter(spec)
    meter.update(t([[road, sky, car, road]]), t([[0, 0, 1, 2]]))  # the last pixel (person) is void
    result = meter.result()  # road: TP 1, FN 1 (the sky pixel, in "other"); car: TP 1; person: never counted
    assert result.iou[:2].tolist() == [50.0, 100.0] and np.isnan(result.iou[2])
    assert result.miou == pytest.approx(75.0) and meter.cm[0, -1] == 1
    with pytest.raises(ValueError, match=r"unknown dataset 'mine': expected one of .*, or its class list"):
        eval_spec("cs", "mine")
    with pytest.raises(ValueError, match="they share no class name"):
        eval_spec("cs", "mine", test_classes=("wall",))
