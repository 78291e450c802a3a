"""bench/stage_walls.py's parts that need no training: reading a stage from a dvc.yaml, and linking its inputs."""
from pathlib import Path

import pytest
import yaml

from bench import stage_walls


def write_dvc_yaml(tree: Path, deps: list[str]) -> None:
    stage = {"cmd": "python -m stages.bootstrap --exp cs2k", "deps": deps}
    (tree / "dvc.yaml").write_text(yaml.safe_dump({"stages": {"bootstrap_cs2k": stage}}))


def test_a_stage_is_read_from_its_dvc_yaml_and_an_unknown_one_is_named(tmp_path):
    write_dvc_yaml(tmp_path, ["bss/losses.py"])
    assert stage_walls.stage_spec(tmp_path, "bootstrap_cs2k")["cmd"].startswith("python ")
    with pytest.raises(SystemExit, match="no stage 'bootstrap_k'.*bootstrap_cs2k"):
        stage_walls.stage_spec(tmp_path, "bootstrap_k")


def test_every_default_stage_is_in_the_projects_dvc_yaml():
    for stage in stage_walls.STAGES:
        assert stage_walls.stage_spec(stage_walls.ROOT, stage)["cmd"].startswith(("python -m stages.",
                                                                                  "${launch} -m stages."))


def test_only_data_and_model_inputs_are_linked_and_a_missing_one_is_named(tmp_path, monkeypatch):
    checkout, tree = tmp_path / "checkout", tmp_path / "tree"
    (checkout / "data" / "prepared" / "k").mkdir(parents=True)
    (checkout / "models" / "supervise_cs").mkdir(parents=True)
    tree.mkdir()
    monkeypatch.setattr(stage_walls, "ROOT", checkout)
    spec = {"deps": ["bss/losses.py", "data/prepared/k", "models/supervise_cs"]}
    stage_walls.link_inputs(tree, spec)
    assert (tree / "data" / "prepared" / "k").resolve() == (checkout / "data" / "prepared" / "k").resolve()
    assert (tree / "models" / "supervise_cs").is_symlink()
    assert not (tree / "bss").exists()  # code comes from the version's own commit
    stage_walls.link_inputs(tree, spec)  # again: already linked, nothing to do
    with pytest.raises(SystemExit, match="models/freeze_cs: missing; run `make repro` first"):
        stage_walls.link_inputs(tree, {"deps": ["models/freeze_cs"]})
