"""bss.config: loading, weight inheritance, and one clear error per bad input."""
import copy
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from bss import params_yaml
from bss.config import ConfigError, LossWeights, load_params, parse_params

ROOT = Path(__file__).resolve().parents[1]
PAPER_WEIGHTS = {  # paper §III-D, in the order pho, ssim, sc, sm, om, D, S
    "sn2sn": (1.0, 0.15, 0.8, 0.025, 0.08, 0.08, 1.5),
    "sun2sn": (1.0, 0.15, 0.8, 0.01, 0.07, 0.03, 1.5),
    "cs2cs": (1.0, 0.15, 0.8, 0.07, 0.08, 0.08, 1.5),
    "cs2k": (1.0, 0.15, 0.8, 0.01, 0.07, 0.03, 1.5),
}


@pytest.fixture
def raw():
    return yaml.safe_load((ROOT / "params.yaml").read_text())


@pytest.mark.parametrize("profile", ["params.yaml", "profiles/tiny.yaml", "profiles/paper.yaml"])
def test_every_profile_carries_the_papers_weight_sets(profile):
    params = load_params(ROOT / profile)
    for exp, expected in PAPER_WEIGHTS.items():
        got = params.resolved_weights(exp)
        assert tuple(got.as_dict().values()) == pytest.approx(expected), exp


def test_experiment_override_beats_default_and_default_reaches_the_rest(raw):
    raw["weights"]["depth_prior"] = 0.5
    params = parse_params(raw)
    assert params.resolved_weights("sn2sn").depth_prior == 0.5  # inherits
    assert params.resolved_weights("cs2k").depth_prior == 0.03  # overrides
    assert isinstance(params.resolved_weights("cs2k"), LossWeights)


def _error(raw) -> str:
    with pytest.raises(ConfigError) as info:
        parse_params(raw, "p.yaml")
    return str(info.value)


def test_unknown_key_names_itself_and_the_valid_keys(raw):
    raw["weights"]["photometrc"] = 1.0
    message = _error(raw)
    assert "weights.photometrc" in message and "unknown key" in message and "'photometric'" in message
    assert message.startswith("p.yaml")


def test_unknown_key_in_an_experiments_weights(raw):
    raw["experiments"]["cs2k"]["weights"]["depth_priors"] = 0.1
    assert "experiments.cs2k.weights.depth_priors: unknown key" in _error(raw)


def test_missing_key_is_named(raw):
    del raw["supervise"]["lr"]
    assert "supervise.lr: missing key" in _error(raw)


def test_negative_weight(raw):
    raw["experiments"]["sun2sn"]["weights"]["smoothness"] = -0.01
    assert "experiments.sun2sn.weights.smoothness: must be >= 0.0, got -0.01" in _error(raw)


@pytest.mark.parametrize("value", [0, 1.5])
def test_lr_drop_at_is_a_fraction_of_the_steps(raw, value):
    raw["selfsup"]["lr_drop_at"] = value
    assert f"selfsup.lr_drop_at: must be in (0, 1], got {value}" in _error(raw)


def test_an_experiments_schedule_key_beats_the_top_level_one_and_the_rest_is_inherited(raw):
    raw["bootstrap"]["steps"] = 777
    raw["bootstrap"]["pose_warmup_steps"] = 111
    raw["experiments"]["cs2k"]["bootstrap"] = {"pose_warmup_steps": 900, "batchnorm": "batch"}
    raw["experiments"]["cs2k"]["selfsup"] = {"steps": 1234}
    raw["experiments"]["sn2sn"]["selfsup"] = {}  # inherits every key
    params = parse_params(raw)
    cs2k, sn2sn = params.resolved_bootstrap("cs2k"), params.resolved_bootstrap("sn2sn")
    assert (cs2k.steps, cs2k.pose_warmup_steps, cs2k.batchnorm) == (777, 900, "batch")
    assert (sn2sn.steps, sn2sn.pose_warmup_steps) == (777, 111) and sn2sn.batchnorm == raw["bootstrap"]["batchnorm"]
    assert type(cs2k) is type(params.bootstrap)
    assert params.resolved_selfsup("cs2k").steps == 1234
    assert params.resolved_selfsup("sn2sn").steps == raw["selfsup"]["steps"]
    assert params.resolved_selfsup("cs2k").lr == raw["selfsup"]["lr"]


def test_the_default_keeps_cs2ks_long_pose_warm_up_alone():
    """Only cs2k's pose net is scored on trajectories (Table IV): it alone pays for the long warm-up."""
    params = load_params(ROOT / "params.yaml")
    warmups = {exp: params.resolved_bootstrap(exp).pose_warmup_steps for exp in params.experiments}
    assert warmups["cs2k"] > max(w for exp, w in warmups.items() if exp != "cs2k")


def test_unknown_schedule_key_of_an_experiment_names_itself_and_the_experiment(raw):
    raw["experiments"]["cs2k"]["bootstrap"] = {"pose_warmup": 900}
    message = _error(raw)
    assert "experiments.cs2k.bootstrap.pose_warmup: unknown key" in message and "'pose_warmup_steps'" in message
    raw["experiments"]["cs2k"]["bootstrap"] = {}
    raw["experiments"]["sn2sn"]["selfsup"] = {"pose_warmup_steps": 10}  # a bootstrap key, not an ablation one
    assert "experiments.sn2sn.selfsup.pose_warmup_steps: unknown key" in _error(raw)


@pytest.mark.parametrize("key, value, expected", [
    ("steps", 0, "must be positive, got 0"),
    ("steps", 1.5, "expected an integer, got 1.5"),
    ("lr_drop_at", 2.0, "must be in (0, 1], got 2.0"),
    ("batchnorm", "train", "expected one of ['frozen', 'batch', 'reestimate'], got 'train'"),
])
def test_an_experiments_schedule_value_is_checked_as_the_top_level_one(raw, key, value, expected):
    raw["experiments"]["sun2sn"]["bootstrap"] = {key: value}
    assert f"experiments.sun2sn.bootstrap.{key}: {expected}" in _error(raw)


def test_missing_schedule_overrides_are_named(raw):
    del raw["experiments"]["cs2cs"]["selfsup"]
    assert "experiments.cs2cs.selfsup: missing key" in _error(raw)


def test_a_dataset_name_must_suit_stage_names(raw):
    raw["datasets"]["nyu-v2"] = copy.deepcopy(raw["datasets"]["sn"])
    assert "datasets.nyu-v2: expected a name of letters, digits and _ starting with a letter" in _error(raw)


def test_unknown_source(raw):
    raw["datasets"]["k"]["source"] = "kitti"
    assert "datasets.k.source: expected one of" in _error(raw)


def test_real_source_needs_a_root(raw):
    raw["datasets"]["k"]["source"] = "kitti_raw"
    assert "datasets.k.root: source 'kitti_raw' reads a real dataset" in _error(raw)


def test_experiment_pointing_at_a_missing_dataset(raw):
    del raw["datasets"]["sun"]
    message = _error(raw)
    assert "experiments.sun2sn.supervised: names dataset 'sun', which is not under datasets" in message


def test_resolution_must_suit_the_networks(raw):
    raw["datasets"]["cs"]["width"] = 100
    assert "datasets.cs.width: must be a multiple of 32" in _error(raw)


def test_zero_split_size(raw):
    raw["datasets"]["cs"]["splits"]["train"] = 0
    assert "datasets.cs.splits.train: must be positive" in _error(raw)


def test_unknown_experiment_name():
    params = load_params(ROOT / "params.yaml")
    with pytest.raises(ConfigError, match="unknown experiment 'cs2x'"):
        params.resolved_weights("cs2x")


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_params(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("seed: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_params(bad)


def test_paper_profile_options_are_the_ones_its_real_adapters_take():
    from bss.data import cityscapes, kitti, scannet, sunrgbd
    from bss.data.realio import check_options

    adapters = {"kitti_raw": kitti, "cityscapes": cityscapes, "scannet": scannet, "sunrgbd": sunrgbd}
    params = load_params(ROOT / "profiles" / "paper.yaml")
    for name, cfg in params.datasets.items():
        module = adapters[cfg.source]
        options = check_options(name, cfg.source, cfg.options, module.DEFAULTS)
        assert set(options) >= set(cfg.options), name


def test_paper_profile_prepares_data_as_the_papers_pipeline():
    """docs/real_datasets.md's table: vid2depth's Cityscapes snippets, both KITTI cameras, caps above every count."""
    params = load_params(ROOT / "profiles" / "paper.yaml")
    cs, k, sn = params.datasets["cs"], params.datasets["k"], params.datasets["sn"]
    assert cs.options["snippet_targets"] == "every_frame" and cs.options["snippet_skip"] == 2
    assert cs.splits["snippets"] >= 77_000 and k.splits["snippets"] >= 44_540  # vid2depth's ~77k, SfMLearner's 44.5k
    assert k.options["use_image_03"] is True
    assert sn.root.endswith("scannet_frames_25k")
    assert (cs.height, cs.width, k.height, k.width, sn.height, sn.width) == (384, 768, 128, 416, 384, 768)


# --- reading the file as DVC does (issue 15) -----------------------------------------------------------------

def _with_bootstrap(tmp_path, key: str, text: str) -> Path:
    """params.yaml with bootstrap.<key> typed as `text`, the way a user (or `dvc exp run -S`) writes it."""
    head, marker, tail = (ROOT / "params.yaml").read_text().partition("\nbootstrap:")
    tail, n = re.subn(rf"(?m)^(  {key}:) [^ #\n]+", rf"\g<1> {text}", tail, count=1)
    assert n == 1, key
    path = tmp_path / "params.yaml"
    path.write_text(head + marker + tail)
    return path


@pytest.mark.parametrize("text,value", [("1e-4", 1e-4), ("2e-05", 2e-05), ("1E3", 1000.0), (".5", 0.5),
                                        ("5e+1", 50.0), ("1.", 1.0), ("3", 3.0), ("0.00005", 5e-05)])
def test_a_float_in_any_spelling_is_a_float(tmp_path, text, value):
    lr = load_params(_with_bootstrap(tmp_path, "lr", text)).bootstrap.lr
    assert lr == value and type(lr) is float


def test_a_negative_exponent_float_is_read_as_a_number(tmp_path):
    # Read as -0.0015, not as the string '-1.5e-3': the message is about its sign.
    with pytest.raises(ConfigError, match=r"bootstrap\.lr: must be positive, got -0\.0015"):
        load_params(_with_bootstrap(tmp_path, "lr", "-1.5e-3"))


def test_numbers_read_as_dvc_reads_them():
    """Same numbers as ruamel.yaml's safe loader, which DVC reads params with (`dvc params diff`, `exp show`)."""
    ruamel = pytest.importorskip("ruamel.yaml")
    texts = ["1e-4", "2e-05", "1E3", ".5", "-1.5e-3", "+1.5E+3", "1.", "0.001", "10", "-3", "012", "0o12",
             "0x1F", "0b101", "1_000", "1_0.5", "1:30", "-.inf", ".inf", "abc", "1e", "null"]
    reader = ruamel.YAML(typ="safe", pure=True)
    for text in texts:
        ours = yaml.load(f"x: {text}", Loader=lambda stream: params_yaml._ParamsLoader(stream, "t.yaml"))["x"]
        theirs = reader.load(f"x: {text}")["x"]
        assert (ours, type(ours)) == (theirs, type(theirs)), text


def test_what_dvc_exp_run_set_param_writes_is_accepted(tmp_path):
    hydra = pytest.importorskip("dvc.utils.hydra")
    path = tmp_path / "params.yaml"
    shutil.copy(ROOT / "params.yaml", path)
    hydra.apply_overrides(str(path), ["bootstrap.lr=2e-05", "supervise.scale_max=1.5"])  # `dvc exp run -S` does
    assert re.search(r"(?m)^  lr: 2e-05 ", path.read_text())
    params = load_params(path)
    assert params.bootstrap.lr == 2e-05 and params.supervise.scale_max == 1.5


@pytest.mark.parametrize("key,text", [("lr", ".nan"), ("scale_max", ".nan"), ("scale_max", ".inf"),
                                      ("lr", ".inf"), ("lr", "-.inf"), ("lr", "1e400")])
def test_non_finite_numbers_are_refused_by_key(tmp_path, key, text):
    with pytest.raises(ConfigError, match=rf"params.yaml: bootstrap\.{key}: expected a finite number, got"):
        load_params(_with_bootstrap(tmp_path, key, text))


def test_a_key_written_twice_names_it_and_both_lines(tmp_path):
    lines = (ROOT / "params.yaml").read_text().splitlines()
    start = lines.index(next(line for line in lines if line.startswith("bootstrap:")))
    lr = next(i for i in range(start, len(lines)) if lines[i].startswith("  lr:"))
    lines.insert(lr + 2, "  lr: 0.001")  # two lines below the first
    path = tmp_path / "params.yaml"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ConfigError) as info:
        load_params(path)
    assert str(info.value) == (f"{path}: bootstrap.lr: written twice in one mapping, on lines {lr + 1} and "
                               f"{lr + 3}; keep one")


def test_a_key_written_twice_in_a_flow_mapping_or_at_the_top(tmp_path):
    text = (ROOT / "params.yaml").read_text()
    path = tmp_path / "params.yaml"
    path.write_text(text.replace("{width: 0.25, init: null}", "{width: 0.25, init: null, width: 0.5}"))
    line = next(i for i, row in enumerate(text.splitlines(), 1) if row.startswith("  dispnet:"))
    with pytest.raises(ConfigError, match=rf"models\.dispnet\.width: written twice in one mapping, on lines {line} "
                                          rf"and {line};"):
        load_params(path)
    path.write_text(text + "seed: 1\n")
    seed = next(i for i, row in enumerate(text.splitlines(), 1) if row.startswith("seed:"))
    with pytest.raises(ConfigError, match=rf": seed: written twice in one mapping, on lines {seed} and "
                                          rf"{len(text.splitlines()) + 1};"):
        load_params(path)


# --- recording what a stage reads ------------------------------------------------------------------------------

def test_reads_are_recorded_by_dotted_key(tmp_path):
    """BSS_RECORD_PARAMS: each process dumps the keys it read (tests/test_pipeline_dvc.py holds them to dvc.yaml)."""
    script = ("from bss.config import load_params\n"
              "p = load_params('params.yaml')\n"
              "p.bootstrap.lr; p.models.adapnet.dropout; p.datasets['k'].splits['test']\n"
              "p.resolved_weights('cs2k', only=('photometric', 'smoothness'))\n")
    env = {**os.environ, "BSS_RECORD_PARAMS": str(tmp_path / "rec")}
    subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=env, check=True)
    (dump,) = (tmp_path / "rec").glob("*.json")
    assert json.loads(dump.read_text())["keys"] == [
        "bootstrap.lr", "datasets.k.splits.test", "experiments.cs2k.weights.smoothness", "models.adapnet.dropout",
        "weights.photometric"]
