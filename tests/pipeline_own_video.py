"""A user's own video, end to end as the README's "Your own video" says: an mp4 written with OpenCV from the
rendered k world (with its intrinsics) is added as a dataset and an experiment to the tiny project that
tests/test_pipeline_dvc.py ran (a copy of it, its DVC cache included), with no code edited; `python -m bss.graph`
and `dvc repro eval_<exp>` prepare, adapt and evaluate it without labels, reusing the tiny run's stage 1, and
`python -m bss.predict` writes the adapted networks' images and mp4 for the video.

The tests are collected by tests/test_pipeline_dvc.py (`from tests.pipeline_own_video import *`), whose tiny run
they extend; pytest-xdist's --dist loadfile then keeps them in the process that holds it."""
import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from bss.data import synthetic

__all__ = ["adapted", "test_dvc_repro_of_the_new_experiment_runs_its_stages_and_nothing_else",
           "test_the_evaluation_without_labels_reports_reprojection_changes_and_figures",
           "test_predict_writes_the_adapted_networks_images_and_mp4"]
FRAMES, FIRST = 40, 100  # drive 09 from frame 100, where the car drives at ~1 m a frame
SOURCE_H, SOURCE_W = 64, 192  # the video's own size: prepare halves it to the tiny profile's 32x96


def _write_video(path: Path) -> np.ndarray:
    """The rendered frames as an mp4 at 10 fps; returns their (3, 3) intrinsics in the video's pixels."""
    spec = synthetic.WorldSpec("k", 12, SOURCE_H, SOURCE_W, camera=True)
    items = [synthetic.render_item(spec, ("odom_09", "sequence", FIRST + i)) for i in range(FRAMES)]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 10, (SOURCE_W, SOURCE_H))
    for item in items:
        writer.write(cv2.cvtColor(item.images[0], cv2.COLOR_RGB2BGR))
    writer.release()
    return items[0].intrinsics


def _run(args, cwd, env):
    result = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True)
    assert result.returncode == 0, f"{' '.join(map(str, args))}:\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
    return result.stdout


@pytest.fixture(scope="module")
def adapted(project, tmp_path_factory):
    work = tmp_path_factory.mktemp("video") / "bss"
    shutil.copytree(project["dir"], work, symlinks=True)
    (work / "data" / "raw").mkdir(parents=True)
    K = _write_video(work / "data" / "raw" / "road.mp4")
    params = yaml.safe_load((work / "params.yaml").read_text())
    params["datasets"]["road"] = {
        "source": "video", "root": "data/raw/road.mp4", "height": 32, "width": 96, "seed": 0,
        "splits": {"snippets": 100, "heldout": 100}, "storage": "raw",
        "options": {"fx": float(K[0, 0]), "fy": float(K[1, 1]), "cx": float(K[0, 2]), "cy": float(K[1, 2]),
                    "heldout": 0.25, "chunk": 4}}
    params["experiments"]["cs2road"] = {"supervised": "cs", "video": "road", "test": "road", "weights": {},
                                        "bootstrap": {}, "selfsup": {}}
    (work / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    env = {key: value for key, value in project["env"].items() if key != "BSS_RECORD_PARAMS"}
    _run([sys.executable, "-m", "bss.graph"], work, env)
    for args in (["git", "add", "-A"], ["git", "commit", "-qm", "my video"]):
        _run(args, work, env)
    output = _run(["dvc", "repro", "eval_cs2road"], work, env)
    return {"dir": work, "env": env, "repro": output}


def test_dvc_repro_of_the_new_experiment_runs_its_stages_and_nothing_else(adapted):
    """Stage 1 is the tiny run's supervise_cs, unchanged: only the video's own stages run."""
    ran = {line.split("'")[1] for line in adapted["repro"].splitlines() if line.startswith("Running stage '")}
    assert ran == {"prepare_road", "bootstrap_cs2road", "eval_cs2road"}
    manifest = json.loads((adapted["dir"] / "data" / "prepared" / "road" / "manifest.json").read_text())
    assert manifest["source"] == "video" and manifest["resolution"] == [32, 96]
    assert {"snippets", "heldout"} <= set(manifest["splits"])


def test_the_evaluation_without_labels_reports_reprojection_changes_and_figures(adapted):
    work = adapted["dir"]
    metrics = json.loads((work / "reports" / "metrics" / "cs2road.json").read_text())
    for key in ("sup_reproj", "boot_reproj", "zero_reproj", "changed_share", "n_heldout"):
        assert np.isfinite(metrics[key]), key
    assert metrics["n_heldout"] > 0 and 0 <= metrics["changed_share"] <= 100
    assert "sup_miou" not in metrics  # no labels: no IoU
    figures = {p.name for p in (work / "reports" / "figures" / "cs2road").glob("*.png")}
    assert {"heldout.png", "trajectory.png"} <= figures
    info = json.loads((work / "reports" / "eval" / "cs2road" / "info.json").read_text())
    assert info["unlabelled"]["changed_by_class"]


def test_predict_writes_the_adapted_networks_images_and_mp4(adapted):
    work, env = adapted["dir"], adapted["env"]
    _run([sys.executable, "-m", "bss.predict", "models/bootstrap_cs2road", "data/raw/road.mp4", "--out", "predictions"],
         work, env)
    out = work / "predictions"
    segs = sorted((out / "road").glob("*_seg.png"))
    assert len(segs) == FRAMES and len(list((out / "road").glob("*_depth16.png"))) == FRAMES
    video = cv2.VideoCapture(str(out / "road.mp4"))
    assert int(video.get(cv2.CAP_PROP_FRAME_COUNT)) == FRAMES
    assert int(video.get(cv2.CAP_PROP_FRAME_WIDTH)) == 3 * SOURCE_W  # input | segmentation | depth
