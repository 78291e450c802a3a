"""The paper's configuration end to end: `dvc repro` of the whole graph on full-size fixtures of KITTI and Cityscapes
only, in the real layouts (tests/fixtures_paper.py), with profiles/paper.yaml: Cityscapes at 768x384 (cs) and at
416x128 (cs416, cs2k's stage 1), KITTI at 416x128, full-width networks, stage 1 given the public AdapNet++
checkpoint (a release zip in TF's format, imported), one step per training stage at batch 1 (the reduced version
of `make paper-dryrun`, which keeps the paper's batch sizes). ScanNet and SUN RGB-D are absent (source none), so Tables II-IV hold cs2cs and cs2k and the indoor rows say
"not run". Then the scale report's figures computed from that run."""
import json
import shutil
import sys
from pathlib import Path

import pytest
import yaml

from bench import paper_dryrun
from bss.data.snippets import PreparedSplit
from bss.io import file_sha256
from bss.nets import load_model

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
    project, seconds = paper_dryrun.dry_run(work, [], edit=_one_step_at_batch_one, kitti_train_frames=4,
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
    # cs2k's stage 1 learns from Cityscapes at KITTI's 416x128 (Table III), cs2cs's at 768x384: two datasets
    labelled = {name: PreparedSplit(run / "data/prepared" / name, "train")[0].images.shape for name in ("cs", "cs416")}
    assert labelled == {"cs": (1, 384, 768, 3), "cs416": (1, 128, 416, 3)}
    init = json.loads((run / "models/bootstrap_cs2k/config.json").read_text())["init"]
    assert init["depth"]["path"] == "models/supervise_cs416/depth.pt"
    assert json.loads((run / "models/bootstrap_cs2cs/config.json").read_text())["init"]["depth"]["path"] == \
        "models/supervise_cs/depth.pt"
    rows = {r["stage"]: r for r in paper_dryrun.stage_rows(run)}
    trained = {"supervise_cs", "supervise_cs416", "bootstrap_cs2cs", "bootstrap_cs2k", "selfsup_k"}
    assert trained | {"prepare_cs", "prepare_cs416", "prepare_k", "freeze_cs", "freeze_cs416", "eval_cs2cs",
                      "eval_cs2k", "tabulate"} <= set(rows)
    assert all(float(rows[s]["peak_rss_mib"]) > 300 for s in trained)
    assert rows["supervise_cs"]["train_steps"] == "1" and (run / "reports/metrics/cs2k.json").is_file()


def test_stage_one_is_given_the_imported_public_checkpoint_and_trains_depth_alone(run):
    given = run / "models/imported/cs/seg.pt"
    config = json.loads((run / "models/supervise_cs/config.json").read_text())
    assert config["segmentation"]["sha256"] == file_sha256(given)
    # cs416 is given the same release, imported into its own tracked folder
    assert file_sha256(run / "models/imported/cs416/seg.pt") == file_sha256(given)
    assert json.loads((run / "models/supervise_cs416/config.json").read_text())["segmentation"]["sha256"] == \
        file_sha256(given)
    assert config["segmentation"]["extra"]["source"] == "adapnet++_cityscapes_rgb.zip"
    imported, _ = load_model(given, "adapnet")
    supervised, meta = load_model(run / "models/supervise_cs/seg.pt", "adapnet")
    assert meta["cfg"]["variant"] == "public"
    for (name, a), b in zip(imported.state_dict().items(), supervised.state_dict().values()):
        assert (a == b).all(), name  # taken as it is: no segmentation step
    curves = {p.stem for p in (run / "reports/live/supervise_cs/plots/metrics").glob("*.tsv")}
    assert "depth" in curves and "segmentation" not in curves


def test_without_scannet_and_sun_the_tables_hold_cs2cs_and_cs2k_and_mark_the_rest_not_run(run):
    tables = run / "reports/tables"
    reason = "not run (datasets.sn.source is none"
    assert json.loads((run / "reports/metrics/sn2sn.json").read_text()) == {
        "not_run": "datasets.sn.source is none (the dataset is not available)"}
    table1 = (tables / "table1.md").read_text()
    assert f"sn2sn: {reason}" in table1 and "sun2sn: not run (datasets.s" in table1  # sn's video, or sun's labels
    ours = [[cell.strip() for cell in line.split("|")[5:-1]] for line in table1.splitlines() if line.startswith("| ours")]
    assert len(ours) == 8 and all(cells and set(cells) == {"not run"} for cells in ours)  # 2 exps x 2 rows x 2 halves
    table2 = (tables / "table2.md").read_text()
    assert "not run" not in table2
    ours = [line for line in table2.splitlines() if line.startswith("| ours")]
    assert len(ours) == 4 and all("—" not in line.split("|")[5] for line in ours)  # the Mean column is a number
    table3, table4 = (tables / "table3.md").read_text(), (tables / "table4.md").read_text()
    assert f"sn2sn: {reason}" in table3 and "real KITTI (kitti_raw)" in table3
    assert "not run" not in table4 and "Ours, bootstrapped (cs→k)" in table4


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
    assert stages["prepare_sn"]["cpu_hours_paper"] == stages["eval_sn2sn"]["cpu_hours_paper"] == "not run"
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
