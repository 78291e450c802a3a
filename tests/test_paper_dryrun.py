"""The paper's configuration end to end (issue 21): cs2k through `dvc repro eval_cs2k` on full-size fixtures in
the real layouts (tests/fixtures_paper.py) with profiles/paper.yaml: Cityscapes at 768x384 and KITTI at 416x128,
full-width networks, one step per training stage at batch 1 (the reduced version of `make paper-dryrun`, which
keeps the paper's batch sizes), then the scale report's figures computed from that run."""
import shutil
import sys
from pathlib import Path

import pytest
import yaml

from bench import paper_dryrun
from bss.data.snippets import PreparedSplit

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(shutil.which("dvc", path=str(Path(sys.executable).parent)) is None,
                                reason="dvc not installed")


def _one_step_at_batch_one(params: dict) -> None:
    for schedule in ("supervise", "bootstrap", "selfsup"):
        paper_dryrun.set_schedule(params, schedule, steps=1, batch_size=1, workers=0)
    paper_dryrun.set_schedule(params, "bootstrap", pose_warmup_steps=0)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    work = tmp_path_factory.mktemp("paper")
    project, seconds = paper_dryrun.dry_run(work, ["eval_cs2k"], edit=_one_step_at_batch_one, kitti_train_frames=4,
                                            odometry_frames=6, cityscapes_clip=5, indoor=False)
    return project


def test_dryrun_params_change_only_steps_caps_and_cadence(tmp_path):
    paper = yaml.safe_load((ROOT / "profiles" / "paper.yaml").read_text())
    raw = {name: tmp_path / name for name in ("cityscapes", "kitti_raw", "kitti_odometry", "kitti_semantics",
                                              "eigen_test_files", "scannet", "sunrgbd")}
    params = paper_dryrun.dryrun_params(paper, raw)
    for ds, cfg in params["datasets"].items():
        assert (cfg["height"], cfg["width"], cfg["options"].get("use_image_03")) == (
            paper["datasets"][ds]["height"], paper["datasets"][ds]["width"], paper["datasets"][ds]["options"].get("use_image_03"))
    for schedule in ("supervise", "bootstrap", "selfsup"):
        assert params[schedule]["batch_size"] == paper[schedule]["batch_size"]
        assert params[schedule]["steps"] == paper_dryrun.STEPS and params[schedule]["workers"] == paper[schedule]["workers"]
    assert params["models"] == paper["models"] and params["weights"] == paper["weights"]
    assert paper["launch"].startswith("torchrun") and params["launch"] == "python"
    for exp, cfg in params["experiments"].items():  # an experiment's own schedule keys follow the dry run's too
        assert cfg["bootstrap"].get("pose_warmup_steps", paper_dryrun.POSE_WARMUP_STEPS) == paper_dryrun.POSE_WARMUP_STEPS
        assert cfg["selfsup"].get("steps", paper_dryrun.STEPS) == paper_dryrun.STEPS
    assert params["datasets"]["cs"]["options"]["snippet_targets"] == "every_frame"


def test_cs2k_runs_at_the_papers_resolution_and_widths(run):
    cs, k = PreparedSplit(run / "data/prepared/cs", "snippets"), PreparedSplit(run / "data/prepared/k", "snippets")
    assert cs[0].images.shape == (3, 384, 768, 3) and k[0].images.shape == (3, 128, 416, 3)
    assert len(cs) == 2 and len(k) == 4  # one target per 5-frame clip at skip 2; frames 1, 2 of both cameras
    rows = {r["stage"]: r for r in paper_dryrun.stage_rows(run)}
    assert set(rows) == {"prepare_cs", "prepare_k", "supervise_cs", "freeze_cs", "bootstrap_cs2k", "selfsup_k",
                         "eval_cs2k"}
    assert all(float(r["peak_rss_mib"]) > 300 for r in rows.values())
    assert rows["supervise_cs"]["train_steps"] == "1" and (run / "reports/metrics/cs2k.json").is_file()


def test_scale_figures_from_the_run(run):
    paper = yaml.safe_load((ROOT / "profiles" / "paper.yaml").read_text())
    sizes = paper_dryrun.prepared_sizes(run)
    assert sizes["cs"]["snippets"]["bytes_per_frame"] < 384 * 768 * 3  # gzip on texture: below raw bytes
    assert sizes["k"]["test_depth"]["items"] == 3
    stages = {r["stage"]: r for r in paper_dryrun.extrapolate(paper_dryrun.stage_rows(run), sizes, paper, None)}
    supervise = stages["supervise_cs"]
    assert supervise["cpu_hours_paper"] == pytest.approx(supervise["s_per_step"] * paper["supervise"]["steps"] / 3600,
                                                         rel=0.01)
    assert supervise["gpu_hours_paper"] == "not measured"
    disk = {(r["dataset"], r["split"]): r for r in paper_dryrun.disk(sizes, paper)}
    assert disk[("cs", "snippets")]["paper_items"] == 2975 * 26


def test_loader_rate_per_worker_at_the_papers_resolution(run):
    paper = yaml.safe_load((ROOT / "profiles" / "paper.yaml").read_text())
    rates = paper_dryrun.loader_rates(run, paper)
    assert set(rates) == {"cs", "k"} and all(r > 0 for r in rates.values())  # the datasets with snippets
    text = paper_dryrun.markdown([], [], "x", 1.0, None, rates, {"cs": "768x384", "k": "416x128"})
    assert f"| cs | 768x384 | {rates['cs']:.1f} |" in text and "needs 6.25 a worker" in text


def test_gpu_hours_come_from_the_stages_own_entry_or_its_kinds():
    gpu = {"cuda": "12.8", "paper_scale": {"bootstrap": {"bf16": {"steps_per_s": 4.0}, "fp32": {"steps_per_s": 2.0}},
                                           "bootstrap_cs2k": {"bf16": None, "fp32": {"steps_per_s": 10.0}}}}
    assert paper_dryrun._gpu_steps_per_s(gpu, "bootstrap_cs2cs") == 4.0
    assert paper_dryrun._gpu_steps_per_s(gpu, "bootstrap_cs2k") == 10.0
    assert paper_dryrun._gpu_steps_per_s(gpu, "supervise_cs") is None
    assert paper_dryrun._gpu_steps_per_s({**gpu, "cuda": None}, "bootstrap_cs2cs") is None
