"""bss.graph: dvc.yaml is what params.yaml makes; any dataset or experiment in the params makes its stages; each
stage kind's code deps cover every module its script imports; bad names and links get one clear error."""
import ast
import copy
from pathlib import Path

import pytest
import yaml

from bss import graph
from bss.config import ConfigError, load_params

ROOT = Path(__file__).resolve().parents[1]


def test_the_committed_dvc_yaml_is_what_params_yaml_makes():
    committed = (ROOT / "dvc.yaml").read_text()
    generated = graph.generate(ROOT / "params.yaml", ROOT)
    assert committed == generated, (f"dvc.yaml is stale in stages {graph.stale_stages(committed, generated)}: "
                                    "run `python -m bss.graph` and commit dvc.yaml")


def test_the_tiny_profile_makes_the_default_graph():
    """tests/test_pipeline_dvc.py runs the tiny profile through the graph it makes; it must be the default's."""
    assert graph.generate(ROOT / "profiles" / "tiny.yaml", ROOT) == (ROOT / "dvc.yaml").read_text()


def _params_with(tmp_path, edit) -> Path:
    raw = yaml.safe_load((ROOT / "profiles" / "tiny.yaml").read_text())
    edit(raw)
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


def _add_road_experiment(raw):
    raw["datasets"]["road"] = {**copy.deepcopy(raw["datasets"]["k"]), "options": {"world": "k"}}
    raw["experiments"]["cs2road"] = {"supervised": "cs", "video": "road", "test": "road",
                                     "weights": {"depth_prior": 0.5}, "bootstrap": {"steps": 2}, "selfsup": {}}


def test_a_new_dataset_and_experiment_make_their_stages(tmp_path):
    stages = yaml.safe_load(graph.generate(_params_with(tmp_path, _add_road_experiment), ROOT))["stages"]
    new = {name for name in stages if "road" in name}
    assert new == {"prepare_road", "bootstrap_cs2road", "eval_cs2road"}  # no labels learnt from: no supervise_road
    boot = stages["bootstrap_cs2road"]
    assert boot["cmd"] == ("${launch} -m stages.bootstrap --exp cs2road --data data/prepared/road --init "
                           "models/supervise_cs --teacher models/freeze_cs --out models/bootstrap_cs2road --live "
                           "reports/live/bootstrap_cs2road --curves reports/figures/training/bootstrap_cs2road.png")
    assert {"data/prepared/road", "models/supervise_cs", "models/freeze_cs"} <= set(boot["deps"])
    # its overrides under experiments.cs2road, the rest inherited key by key
    assert "bootstrap.steps" not in boot["params"] and "bootstrap.lr" in boot["params"]
    assert "weights.depth_prior" not in boot["params"] and "weights.ssim" in boot["params"]
    assert "experiments.cs2road.weights" in boot["params"]
    assert "reports/metrics/cs2road.json" in stages["tabulate"]["deps"]
    assert stages["prepare_road"]["deps"][-1] == graph.ODOMETRY_POSES  # the road world drives KITTI's trajectories
    assert "--self" not in stages["eval_cs2road"]["cmd"]


def test_an_ablation_makes_selfsup_of_the_video_and_the_evaluation_reads_it(tmp_path):
    def edit(raw):
        _add_road_experiment(raw)
        raw["experiments"]["cs2road"]["ablation"] = True
    stages = yaml.safe_load(graph.generate(_params_with(tmp_path, edit), ROOT))["stages"]
    assert "selfsup_road" in stages and "--self models/selfsup_road" in stages["eval_cs2road"]["cmd"]
    assert "models/selfsup_road" in stages["eval_cs2road"]["deps"]
    assert "experiments.cs2road.selfsup" in stages["selfsup_road"]["params"]


@pytest.mark.parametrize("edit, message", [
    (lambda r: r["datasets"].update(cs2k=r["datasets"]["k"]), "'cs2k' names both a dataset and an experiment"),
    (lambda r: r["experiments"]["cs2k"].update(video="road"), "experiments.cs2k.video: names dataset 'road', which"),
    (lambda r: r["experiments"]["cs2k"].update(supervised="k"),
     "experiments.cs2k.supervised: names dataset 'k', which has no train split"),
    (lambda r: r["experiments"]["sun2sn"].update(ablation=True),
     "experiments.sn2sn.ablation and experiments.sun2sn.ablation both train selfsup_sn"),
    (lambda r: r["datasets"].update({"my video": r["datasets"]["k"]}), "datasets.my video: expected a name of"),
    (lambda r: r["supervise"]["segmentation"].update(road="train"), "supervise.segmentation.road: names dataset"),
])
def test_bad_graphs_get_one_clear_error(tmp_path, edit, message):
    path = _params_with(tmp_path, edit)
    with pytest.raises(ConfigError, match="^" + str(path).replace(".", r"\.") + ": .*"):
        graph.generate(path, ROOT)
    with pytest.raises(ConfigError) as err:
        graph.generate(path, ROOT)
    assert message in str(err.value)


def test_check_names_the_stale_stages(tmp_path, capsys):
    (tmp_path / "dvc.yaml").write_text((ROOT / "dvc.yaml").read_text().replace("--exp cs2k ", "--exp cs2k2 ", 1))
    params = tmp_path / "params.yaml"
    params.write_text((ROOT / "params.yaml").read_text())
    for ds in ("cs", "sn", "sun"):
        (tmp_path / graph.IMPORTED / ds).mkdir(parents=True)
    assert graph.main(["--params", str(params), "--out", str(tmp_path / "dvc.yaml"), "--check"]) == 1
    err = capsys.readouterr().err
    assert "differs from what" in err and "['bootstrap_cs2k']" in err and "python -m bss.graph" in err
    assert graph.main(["--params", str(params), "--out", str(tmp_path / "dvc.yaml")]) == 0
    assert graph.main(["--params", str(params), "--out", str(tmp_path / "dvc.yaml"), "--check"]) == 0


def _imports(path: Path) -> set[str]:
    """The project modules (bss.*, stages.*) `path` imports anywhere in it, functions included."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
    return {m for m in found if m.split(".")[0] in ("bss", "stages")}


def _files(module: str) -> list[Path]:
    base = ROOT / Path(*module.split("."))
    return [p for p in (base.with_suffix(".py"), base / "__init__.py") if p.is_file()]


def _docstring_only(path: Path) -> bool:
    """A package's __init__ that only documents it: no stage's result depends on it."""
    body = ast.parse(path.read_text()).body
    return all(isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant) for n in body)


def _closure(script: Path) -> set[Path]:
    seen, todo = set(), [script]
    while todo:
        path = todo.pop()
        if path in seen:
            continue
        seen.add(path)
        for module in _imports(path):
            parts = module.split(".")
            for i in range(1, len(parts) + 1):  # a package's __init__ runs before its modules
                todo += _files(".".join(parts[:i]))
    return seen


@pytest.mark.parametrize("kind", sorted(graph.CODE))
def test_each_stage_kinds_deps_cover_every_module_its_script_imports(kind):
    deps = graph.CODE[kind]

    def covered(path: str) -> bool:
        return any(path == d or path.startswith(d + "/") for d in deps)

    files = {str(p.relative_to(ROOT)) for p in _closure(ROOT / "stages" / f"{kind}.py") if not _docstring_only(p)}
    missing = sorted(f for f in files if not covered(f))
    assert not missing, f"bss.graph.CODE[{kind!r}] lacks modules stages/{kind}.py imports: {missing}"


def test_load_params_accepts_any_dataset_name(tmp_path):
    params = load_params(_params_with(tmp_path, _add_road_experiment))
    assert "road" in params.datasets and params.experiments["cs2road"].video == "road"
