"""The training stages' launcher comes from params (`launch`, dvc.yaml's `${launch} -m stages...`): `dvc repro`
of the tiny profile with `launch: torchrun --standalone --nproc_per_node=2` trains its stages as two DDP
processes (gloo on the CPU), with the same stage names and lock; the launcher is part of each training stage's
command in dvc.lock, so changing it reruns exactly those."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from bench.paper_dryrun import copy_project

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
TWO = "torchrun --standalone --nproc_per_node=2"
pytestmark = pytest.mark.skipif(shutil.which("dvc", path=str(BIN)) is None or
                                shutil.which("torchrun", path=str(BIN)) is None, reason="dvc or torchrun missing")


def _run(args, cwd, env):
    result = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True)
    assert result.returncode == 0, f"{' '.join(args)}:\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
    return result.stdout


def test_dvc_repro_trains_each_stage_on_two_processes_through_the_params_launcher(tmp_path):
    work = copy_project(tmp_path / "bss")
    params = yaml.safe_load((ROOT / "profiles" / "tiny.yaml").read_text())
    params["launch"] = TWO
    (work / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}", "DVC_NO_ANALYTICS": "1",
           "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@t"}
    _run(["git", "init", "-q"], work, env)
    _run(["git", "add", "-A"], work, env)
    _run(["git", "commit", "-qm", "tiny on two processes"], work, env)
    out = _run(["dvc", "repro", "bootstrap_cs2cs"], work, env)
    assert {"supervise_cs", "bootstrap_cs2cs"} <= set(line.split("'")[1] for line in out.splitlines()
                                                       if line.startswith("Running stage"))
    lock = yaml.safe_load((work / "dvc.lock").read_text())["stages"]
    for stage in ("supervise_cs", "bootstrap_cs2cs"):
        assert lock[stage]["cmd"].startswith(f"{TWO} -m stages.")
        config = json.loads((work / "models" / stage / "config.json").read_text())
        assert config["world_size"] == 2
    assert lock["prepare_cs"]["cmd"].startswith("python -m stages.prepare")  # not a training stage
    # back to one process: DVC sees the training stages' changed commands, and only theirs
    params["launch"] = "python"
    (work / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    status = json.loads(_run(["dvc", "status", "--json", "--with-deps", "bootstrap_cs2cs"], work, env))
    assert set(status) == {"supervise_cs", "bootstrap_cs2cs"}
    assert all("changed command" in entries for entries in status.values())
