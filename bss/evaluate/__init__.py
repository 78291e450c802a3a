"""Evaluation protocols of the paper's §IV: class IoU (segmentation), Eigen depth metrics (depth), ATE (odometry)."""


def class_slug(name: str) -> str:
    """A class name as it appears in metric keys: ``sup_iou_<slug>`` ("shower curtain" -> "shower_curtain")."""
    return name.replace(" ", "_")
