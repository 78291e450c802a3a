"""bss.config: loading, weight inheritance, and one clear error per bad input."""
import copy
from pathlib import Path

import pytest
import yaml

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


def test_unknown_dataset(raw):
    raw["datasets"]["nyu"] = copy.deepcopy(raw["datasets"]["sn"])
    assert "datasets.nyu: unknown dataset; valid datasets are ['cs', 'k', 'sn', 'sun']" in _error(raw)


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
