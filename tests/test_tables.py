"""Tables I-IV regenerate from the metrics files alone, in the paper's layout, with the paper's rows beside."""
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from bss.data.classes import CITYSCAPES_11, SCANNET_20, SUN_TO_SCANNET
from bss.evaluate.depth import METRICS
from bss.evaluate import class_slug
from bss.report import paper_results, tables

ROOT = Path(__file__).resolve().parents[1]


tabulate_stage = importlib.import_module("stages.tabulate")

EXPS = {"sn2sn": ("sn", "sn", "sn"), "sun2sn": ("sun", "sn", "sn"), "cs2cs": ("cs", "cs", "cs"),
        "cs2k": ("cs", "k", "k")}


def _fake_metrics(exp):
    sup, _, test = EXPS[exp]
    classes = SCANNET_20 if test == "sn" else CITYSCAPES_11
    if exp == "sun2sn":
        classes = [SCANNET_20[i] for i in sorted(SUN_TO_SCANNET.values())]
    m = {"n_test": 8, "sup_miou": 40.0, "boot_miou": 42.5}
    for i, c in enumerate(classes):
        m[f"sup_iou_{class_slug(c)}"] = 30.0 + i
        m[f"boot_iou_{class_slug(c)}"] = 30.0 + i + (1.0 if i % 2 else -0.5)
    for model, base in (("sup", 0.2), ("self", 0.3), ("boot", 0.15), ("const", 0.45)):
        m.update({f"{model}_{k}": base + j / 100 for j, k in enumerate(METRICS)})
        m[f"{model}_scale"] = 1.0 + base
    if exp == "cs2k":
        m.update({"boot_ate09_mean": 0.0123, "boot_ate09_std": 0.0045, "boot_ate10_mean": 0.02,
                  "boot_ate10_std": 0.01, "self_ate09_mean": 0.03, "self_ate09_std": 0.02,
                  "self_ate10_mean": 0.04, "self_ate10_std": 0.03, "zero_ate09_mean": 0.25,
                  "zero_ate09_std": 0.05, "zero_ate10_mean": 0.2, "zero_ate10_std": 0.04,
                  "cv_ate09_mean": 0.018, "cv_ate09_std": 0.011, "cv_ate10_mean": 0.016, "cv_ate10_std": 0.009})
    return m


def _fake_info(exp, root):
    sup, self_, test = EXPS[exp]
    fig = root / "figures" / exp / "qualitative.png"
    return {"exp": exp, "data": {"dataset": test, "source": "synthetic", "height": 64, "width": 128, "n_test": 8},
            "widths": {"adapnet": 0.125, "dispnet": 0.25, "posenet": 0.25},
            "figures": [{"path": str(fig), "caption": "input | ground truth | supervised | bootstrapped"}]}


def _write(root, exps=EXPS):
    (root / "metrics").mkdir(parents=True, exist_ok=True)
    for exp in exps:
        (root / "metrics" / f"{exp}.json").write_text(json.dumps(_fake_metrics(exp)))
        (root / "eval" / exp).mkdir(parents=True, exist_ok=True)
        (root / "eval" / exp / "info.json").write_text(json.dumps(_fake_info(exp, root)))


def _run(root):
    return tabulate_stage.main(["--metrics", str(root / "metrics"), "--info", str(root / "eval"),
                                "--out", str(root / "tables"), "--readme", str(root / "README.md")])


def _md_tables(text):
    """Blocks of consecutive '|' lines."""
    blocks, block = [], []
    for line in text.splitlines() + [""]:
        if line.startswith("|"):
            block.append(line)
        elif block:
            blocks.append(block)
            block = []
    return blocks


def test_tabulate_writes_four_tables_in_the_papers_layout(tmp_path):
    _write(tmp_path)
    written = _run(tmp_path)
    names = sorted(p.name for p in written)
    assert names == sorted([f"table{i}.{s}" for i in range(1, 5) for s in ("csv", "md")] + ["README.md"])

    t1 = pd.read_csv(tmp_path / "tables" / "table1.csv")
    assert list(t1["numbers"]) == ["ours", "paper"] * 4
    assert list(t1["kind"]) == ["absolute", "absolute", "delta", "delta"] * 2
    assert t1.loc[0, "Mean"] == 40.0 and t1.loc[2, "Mean"] == 2.5  # boot - sup
    assert t1.loc[1, "Mean"] == 53.0 and t1.loc[3, "Mean"] == 2.7 and t1.loc[7, "Mean"] == 2.4  # paper
    assert t1.loc[0, "Floor"] == 31.0 and t1.loc[2, "Floor"] == 1.0 and t1.loc[2, "Wall"] == -0.5
    assert pd.isna(t1.loc[4, "Other furniture"]) and pd.isna(t1.loc[5, "Other furniture"])  # sun: n/a

    t2 = pd.read_csv(tmp_path / "tables" / "table2.csv")
    assert list(t2["Test"]) == ["cs"] * 4 + ["k"] * 4
    assert t2.loc[5, "Mean"] == 53.5 and t2.loc[7, "Cyclist"] == 2.9

    t3 = pd.read_csv(tmp_path / "tables" / "table3.csv")
    ours = t3[t3["numbers"] == "ours"]
    assert len(ours) == 8 and ours["Abs Rel"].tolist() == [0.45, 0.2, 0.3, 0.15] * 2
    assert ours["Scale"].tolist()[:4] == [1.45, 1.2, 1.3, 1.15]
    const = ours[ours["Method"].str.startswith("Constant depth")]
    assert const["Method"].tolist() == ["Constant depth, median-scaled (k test, 128x64)",
                                        "Constant depth, median-scaled (sn test, 128x64)"]
    assert const["Sup."].isna().all() and const["Self."].isna().all() and const["δ<1.25³"].tolist() == [0.51] * 2
    paper = t3[(t3["numbers"] == "paper") & t3["Method"].str.startswith("Paper")]
    assert paper["Abs Rel"].tolist() == [0.200, 0.181, 0.173, 0.159, 0.626, 0.156]

    t4 = pd.read_csv(tmp_path / "tables" / "table4.csv")
    assert t4["Seq. 09 mean"].tolist() == [0.021, 0.014, 0.0123, 0.03, 0.25, 0.018]
    assert t4["Method"].tolist()[-2:] == ["Zero motion", "Constant velocity (straight ahead)"]
    assert t4["Seq. 10 std"].tolist()[-2:] == [0.04, 0.009]

    md1 = (tmp_path / "tables" / "table1.md").read_text()
    assert "+2.7" in md1 and "-0.9" in md1 and "n/a" in md1 and "+2.5" in md1
    assert "synthetic stand-in for ScanNet, 128x64" in md1 and "paper — real ScanNet" in md1
    md4 = (tmp_path / "tables" / "table4.md").read_text()
    assert "0.014 ± 0.012" in md4 and "0.012 ± 0.004" in md4 and "chain windows (0,1,2) and (2,3,4)" in md4
    assert "| Zero motion " in md4 and "0.250 ± 0.050" in md4 and "0.016 ± 0.009" in md4
    md3 = (tmp_path / "tables" / "table3.md").read_text()
    assert "| Constant depth, median-scaled (sn test, 128x64) |" in md3 and "0.450" in md3


def test_markdown_renders_as_tables_a_person_can_read(tmp_path):
    _write(tmp_path)
    _run(tmp_path)
    for i in range(1, 5):
        text = (tmp_path / "tables" / f"table{i}.md").read_text()
        blocks = _md_tables(text)
        assert blocks, f"table{i}.md has no table"
        for block in blocks:
            widths = {line.count("|") for line in block}
            assert len(widths) == 1, f"table{i}.md: ragged rows"
            assert set(block[1].replace("|", "").replace(":", "").replace("-", "").strip()) == set()
            assert len(block) >= 3
    markdown_it = pytest.importorskip("markdown_it")  # a CommonMark + GFM-tables renderer (dvc brings it)
    renderer = markdown_it.MarkdownIt("commonmark").enable("table")
    html = renderer.render((tmp_path / "tables" / "table2.md").read_text())
    assert html.count("<table>") == 1 and html.count("<tr>") == 9  # header + 8 rows
    assert html.count("<th style") == 4 + 12 and "<td style=\"text-align:right\">+4.2</td>" in html
    readme = (tmp_path / "README.md").read_text()
    for title in ("Table I ", "Table II ", "Table III ", "Table IV "):
        assert title in readme
    assert "![cs2k: input | ground truth" in readme and "(figures/cs2k/qualitative.png)" in readme
    assert len(_md_tables(readme)) == 5  # Table I in two halves, as in the paper


def test_tables_regenerate_from_metrics_alone_and_show_missing_experiments(tmp_path):
    _write(tmp_path, exps=("cs2k",))
    _run(tmp_path)
    first = {p.name: p.read_text() for p in (tmp_path / "tables").iterdir()}
    for p in (tmp_path / "tables").iterdir():
        p.unlink()
    _run(tmp_path)
    assert {p.name: p.read_text() for p in (tmp_path / "tables").iterdir()} == first
    md1 = first["table1.md"]
    assert "sn2sn: not evaluated (no metrics file)" in md1 and tables.MISSING in md1
    assert "53.0" in md1  # the paper's rows are there regardless


def test_a_damaged_metrics_or_info_file_is_named_in_one_error(tmp_path):
    _write(tmp_path, exps=("cs2k",))
    (tmp_path / "eval" / "cs2k" / "info.json").write_text('{"data": ')
    with pytest.raises(ValueError, match=r"cs2k[/\\]info\.json: not a valid evaluation info file"):
        _run(tmp_path)
    (tmp_path / "eval" / "cs2k" / "info.json").unlink()
    (tmp_path / "metrics" / "cs2k.json").write_text("{")
    with pytest.raises(ValueError, match=r"cs2k\.json: not a valid metrics file .*line 1 column 2"):
        _run(tmp_path)


def test_tabulate_runs_as_dvc_runs_it(tmp_path):
    """`python -m stages.tabulate` from the repo root, as dvc.yaml runs it (pandas' Markdown needs `tabulate`)."""
    _write(tmp_path, exps=("cs2cs",))
    subprocess.run([sys.executable, "-m", "stages.tabulate", "--metrics", str(tmp_path / "metrics"),
                    "--info", str(tmp_path / "eval"), "--out", str(tmp_path / "tables"),
                    "--readme", str(tmp_path / "README.md")], check=True, cwd=ROOT)
    assert "| numbers" in (tmp_path / "tables" / "table2.md").read_text()


def test_paper_values_transcribed():
    assert paper_results.TABLE1["sn2sn"]["baseline"]["shower curtain"] == 54.9
    assert paper_results.TABLE1["sun2sn"]["delta"]["bookshelf"] == 13.1
    assert paper_results.TABLE2["cs2k"]["delta"]["pedestrian"] == 10.0
    assert paper_results.TABLE3["sn2sn"]["self"]["scale"] == 6.83
    assert paper_results.TABLE4["Zhou et al."]["10"] == (0.020, 0.015)


def test_evaluate_stage_then_tabulate_end_to_end(tmp_path, tiny_data, tiny_params):
    from PIL import Image

    from bss.nets import build_model, save_model
    from bss.report import figures

    evaluate_stage = importlib.import_module("stages.evaluate")
    data = tiny_data("k", splits={"test": 3, "odom_09": 7, "odom_10": 6}, height=32, width=96)
    params = tiny_params({"device": "cpu"})
    cfgs = {"adapnet": {"num_classes": 11, "width": 0.0625}, "dispnet": {"width": 0.125}, "posenet": {"width": 0.125}}
    files = {"sup": (("depth.pt", "dispnet"), ("seg.pt", "adapnet")),
             "boot": (("depth.pt", "dispnet"), ("seg.pt", "adapnet"), ("pose.pt", "posenet")),
             "self": (("depth.pt", "dispnet"), ("pose.pt", "posenet"))}
    for folder, items in files.items():
        for name, arch in items:
            save_model(tmp_path / folder / name, build_model(arch, **cfgs[arch]), arch, cfgs[arch])
    (tmp_path / "boot" / "config.json").write_text(json.dumps(
        {"stage": "bootstrap_cs2k", "schedule": {"steps": 300, "pose_warmup_steps": 1500, "batchnorm": "batch"}}))
    (tmp_path / "sup" / "config.json").write_text(json.dumps({"stage": "supervise_cs", "camera": "perfect"}))
    reports = tmp_path / "reports"
    metrics = evaluate_stage.main([
        "--exp", "cs2k", "--data", str(data), "--sup", str(tmp_path / "sup"), "--boot", str(tmp_path / "boot"),
        "--self", str(tmp_path / "self"), "--metrics", str(reports / "metrics" / "cs2k.json"),
        "--out", str(reports / "eval" / "cs2k"), "--figures", str(reports / "figures" / "cs2k"),
        "--params", str(params)])
    saved = json.loads((reports / "metrics" / "cs2k.json").read_text())
    assert saved == pytest.approx(metrics)
    assert all(isinstance(v, (int, float)) for v in saved.values())
    for key in ("sup_miou", "boot_miou", "sup_abs_rel", "self_a3", "boot_scale", "boot_ate09_mean",
                "self_ate10_std", "n_test", "const_abs_rel", "const_scale", "zero_ate09_mean", "zero_ate10_std",
                "cv_ate09_mean", "cv_ate10_std"):
        assert key in saved, key
    assert saved["n_ate09"] == 3 and saved["n_ate10"] == 2 and saved["n_test_depth"] == 3
    _assert_constant_depth_scored_by_hand(data, saved, params)
    info = json.loads((reports / "eval" / "cs2k" / "info.json").read_text())
    assert set(info["depth"]["baselines"]) == {"const"} and set(info["odometry"]["baselines"]) == {"zero", "cv"}
    assert info["data"]["source"] == "synthetic" and info["depth"]["protocol"].startswith("eigen")
    assert info["widths"] == {"adapnet": 0.0625, "dispnet": 0.125, "posenet": 0.125}
    assert info["training"] == {"boot": {"stage": "bootstrap_cs2k", "schedule": {
        "steps": 300, "pose_warmup_steps": 1500, "batchnorm": "batch"}},
        "sup": {"stage": "supervise_cs", "camera": "perfect"}}  # the self folder has no config.json
    assert info["data"]["camera"] == "perfect"  # tiny_data renders without the camera
    sizes = {Path(f["path"]).name: Image.open(f["path"]).size for f in info["figures"]}
    w, h = figures.figure_size(2, 5, 1 / 3, figures.legend_height(11 + 4))
    assert sizes["qualitative.png"] == (round(w * figures.DPI), round(h * figures.DPI))
    w, h = figures.figure_size(2, 5, 1 / 3)
    assert sizes["depth.png"] == (round(w * figures.DPI), round(h * figures.DPI))

    _run(reports)
    t2 = pd.read_csv(reports / "tables" / "table2.csv")
    assert t2.loc[4, "Mean"] == round(saved["sup_miou"], 1)
    md3 = (reports / "tables" / "table3.md").read_text()
    assert "Ours (96x32)" in md3 and "cs2k: synthetic stand-in for KITTI through a perfect camera, 96x32" in md3
    assert "stage 1's frames through a perfect camera" in md3
    assert "stage 2: 1500 pose warm-up + 300 joint steps, student BatchNorm batch" in md3
    t3 = pd.read_csv(reports / "tables" / "table3.csv")
    const = t3[t3["Method"] == "Constant depth, median-scaled (k test, 96x32)"]
    assert const["Abs Rel"].tolist() == [round(saved["const_abs_rel"], 3)]
    t4 = pd.read_csv(reports / "tables" / "table4.csv").set_index("Method")
    assert t4.loc["Zero motion", "Seq. 09 mean"] == round(saved["zero_ate09_mean"], 4)
    assert t4.loc["Constant velocity (straight ahead)", "Seq. 10 std"] == round(saved["cv_ate10_std"], 4)


def _assert_constant_depth_scored_by_hand(data, saved, params):
    """The stage's constant-depth AbsRel equals the one computed from the prepared ground truth directly:
    every valid pixel at its image's median depth (the ATE baselines' values: tests/test_baselines.py)."""
    import numpy as np

    from bss.config import load_params
    from bss.data.snippets import PreparedSplit
    from bss.evaluate.depth import protocol_for, valid_mask

    cfg = load_params(params).evaluate
    protocol = protocol_for("k", cfg.outdoor_depth, cfg.indoor_depth)
    abs_rel = []
    split = PreparedSplit(data, "test")
    for i in range(len(split)):
        gt = split[i].depth[0].astype(np.float64)
        gt = gt[valid_mask(gt, protocol)]
        abs_rel.append(np.mean(np.abs(gt - np.median(gt)) / gt))
    assert saved["const_abs_rel"] == pytest.approx(np.mean(abs_rel), rel=1e-6)


def test_evaluate_stage_sun2sn_scores_19_shared_classes_with_indoor_caps(tmp_path, tiny_data, tiny_params):
    from bss.nets import build_model, save_model

    data = tiny_data("sn", splits={"test": 2})
    cfgs = {"adapnet": {"num_classes": 37, "width": 0.0625}, "dispnet": {"width": 0.125},
            "posenet": {"width": 0.125}}
    for folder, arch, name in (("sup", "adapnet", "seg.pt"), ("sup", "dispnet", "depth.pt"),
                               ("boot", "adapnet", "seg.pt"), ("boot", "dispnet", "depth.pt"),
                               ("boot", "posenet", "pose.pt")):
        save_model(tmp_path / folder / name, build_model(arch, **cfgs[arch]), arch, cfgs[arch])
    out = tmp_path / "reports"
    metrics = importlib.import_module("stages.evaluate").main([
        "--exp", "sun2sn", "--data", str(data), "--sup", str(tmp_path / "sup"), "--boot", str(tmp_path / "boot"),
        "--metrics", str(out / "metrics.json"), "--out", str(out / "eval"), "--figures", str(out / "figures"),
        "--params", str(tiny_params({"device": "cpu"}))])
    info = json.loads((out / "eval" / "info.json").read_text())
    assert len(info["segmentation"]["evaluated_classes"]) == 19
    assert "otherfurniture" not in info["segmentation"]["evaluated_classes"]
    assert not any(k.endswith("_iou_otherfurniture") for k in metrics)
    assert info["depth"]["protocol"].startswith("indoor") and "10 m" in info["depth"]["protocol"]
    assert not any("ate" in k or k.startswith("self_") for k in metrics)
    header = (out / "eval" / "confusion_sup.csv").read_text().splitlines()[0]
    assert header.endswith(",otherfurniture,other")


def test_evaluate_stage_resolves_the_device_as_training_does(tmp_path, tiny_params, monkeypatch):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    args = ["--exp", "cs2k", "--data", str(tmp_path / "k"), "--sup", str(tmp_path / "sup"), "--boot",
            str(tmp_path / "boot"), "--metrics", str(tmp_path / "m.json"), "--out", str(tmp_path / "eval"),
            "--figures", str(tmp_path / "figures"), "--params", str(tiny_params({"device": "cuda"}))]
    with pytest.raises(ValueError, match=r"params device: 'cuda' requested but torch sees no CUDA device"):
        importlib.import_module("stages.evaluate").main(args)
    assert not (tmp_path / "m.json").exists()


def test_adaptation_table_sets_the_bootstrapped_gain_beside_the_videos_statistics_alone():
    info = {"data": {"dataset": "cs", "source": "synthetic"},
            "training": {"boot": {"schedule": {"steps": 300, "pose_warmup_steps": 600, "batchnorm": "reestimate"}}}}
    reports = {"cs2cs": {"metrics": {"sup_miou": 40.0, "adabn_miou": 41.25, "boot_miou": 41.5}, "info": info},
               "sn2sn": {"metrics": {"sup_miou": 20.0, "boot_miou": 20.0}, "info": {}}}  # evaluated before AdaBN
    table = tables.adaptation_table(reports)
    row = table.frame.iloc[0]
    assert len(table.frame) == 1 and (row["Experiment"], row["Student BatchNorm"]) == ("cs2cs", "reestimate")
    assert (row["AdaBN - Sup."], row["Boot. - Sup."], row["Boot. - AdaBN"]) == (1.25, 1.5, 0.25)
    assert "reestimate" in table.markdown and "+0.25" in table.markdown and "+1.25" in table.markdown
    assert tables.adaptation_table({"sn2sn": reports["sn2sn"]}) is None


def test_another_experiment_gets_a_row_in_experiments_md_and_tables_1_to_4_stay_as_they_were(tmp_path):
    _write(tmp_path)
    _run(tmp_path)
    paper_only = {p.name: p.read_bytes() for p in (tmp_path / "tables").iterdir()}
    assert "experiments.md" not in paper_only
    (tmp_path / "metrics" / "cs2mine.json").write_text(json.dumps(
        {"sup_reproj": 0.123456, "boot_reproj": 0.1, "self_reproj": 0.2, "zero_reproj": 0.15, "changed_share": 3.456,
         "n_heldout": 40}))
    (tmp_path / "eval" / "cs2mine").mkdir()
    (tmp_path / "eval" / "cs2mine" / "info.json").write_text(json.dumps(
        {"exp": "cs2mine", "supervised": "cs", "test": "mine",
         "data": {"dataset": "mine", "source": "video", "height": 64, "width": 128, "splits": {"heldout": 40}},
         "training": {"boot": {"stage": "bootstrap_cs2mine", "data": "data/prepared/mine"}}}))
    (tmp_path / "metrics" / "k2far.json").write_text(json.dumps({"not_run": "datasets.far.source is none"}))
    _run(tmp_path)
    tables_dir = tmp_path / "tables"
    for name, data in paper_only.items():
        assert (tables_dir / name).read_bytes() == data, name
    frame = pd.read_csv(tables_dir / "experiments.csv")
    assert frame["Experiment"].tolist() == ["cs2mine", "k2far"]
    row = frame.iloc[0]
    assert (row["Supervised"], row["Video"], row["Test"]) == ("cs", "mine", "mine")
    measured = (row["Reproj. sup."], row["Reproj. boot."], row["Reproj. zero"], row["Changed %"])
    assert measured == (0.1235, 0.1, 0.15, 3.46)
    assert pd.isna(row["mIoU sup."]) and pd.isna(row["AbsRel boot."])  # no labels, no depth
    md = (tables_dir / "experiments.md").read_text()
    assert "| cs2mine" in md and "0.1235" in md and "3.46" in md and tables.MISSING in md
    assert md.count(tables.NOT_RUN) >= 11 and "k2far: not run (datasets.far.source is none)" in md
    assert "cs2mine: the video mine, 128x64 (WxH), no test split, 40 held-out snippets" in md
    assert "Experiments beyond the paper's" in (tmp_path / "README.md").read_text()
    for name in ("cs2mine", "k2far"):  # back to the paper's four: the table goes with them
        (tmp_path / "metrics" / f"{name}.json").unlink()
    _run(tmp_path)
    assert {p.name: p.read_bytes() for p in tables_dir.iterdir()} == paper_only
