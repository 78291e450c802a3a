"""The experiment graph, made from the params: `python -m bss.graph` writes dvc.yaml from params.yaml.

Every `datasets.<name>` and `experiments.<name>` makes its stages, named literally (`prepare_<ds>`,
`supervise_<ds>`, `bootstrap_<exp>`, `eval_<exp>`, ...) so that users type `dvc repro eval_cs2k`; DVC's
`foreach` would name them `eval@cs2k`, and could not make `supervise_` stages only for the datasets an experiment
learns from (docs/graph.md). Each stage declares exactly the params it reads: an
experiment's overridden keys under `experiments.<exp>`, the ones it inherits under the top-level group, so that
`dvc exp run -S weights.depth_prior=0.03` reruns the experiments that inherit that weight and nothing else.

    python -m bss.graph                      # params.yaml -> dvc.yaml
    python -m bss.graph --check              # exit 1, naming the stages that differ, if dvc.yaml is stale
    python -m bss.graph --params profiles/paper.yaml --out dvc.yaml
"""
from __future__ import annotations

import argparse
import difflib
import sys
from pathlib import Path
from typing import Any

from bss.config import (SELFSUP_TERMS, BootstrapConfig, ConfigError, LossWeights, Params, PoseScheduleConfig,
                        load_params, param_fields)
from bss.io import write_text_atomic
from bss.params_yaml import read_yaml

# The code each stage kind runs (its script, what it imports, the files it reads), one list per kind: a change in
# any of them reruns the stages of that kind. tests/test_graph.py holds each list to the modules the script imports.
# Every stage runs stages/__init__.py (the CPU pins, bss.launcher), stages/cli.py (errors, timings), reads params.
_BASE = ["stages/__init__.py", "bss/cpu_pins.py", "bss/launcher.py", "stages/cli.py", "bss/cli.py", "bss/errors.py",
         "bss/not_run.py", "bss/report/timings.py", "bss/io.py", "bss/config.py", "bss/schema.py", "bss/params_yaml.py"]
_SNIPPETS = "bss/data/snippets"
_NETS = ["bss/train", "bss/nets", "bss/losses.py", "bss/fused_losses.py", "bss/csrc", "bss/loss_equations.py",
         "bss/geometry.py", _SNIPPETS, "bss/data/classes.py", "bss/report/figures.py"]
_TRAIN = ["stages/training_cli.py", *_NETS]
_WORLDS = ["bss/data", "bss/evaluate/drives.py", "bss/evaluate/odometry.py", "bss/evaluate/baselines.py",
           "bss/geometry.py", "bss/loss_equations.py", "bss/report/figures.py"]
_REPORT = ["stages/report_cli.py", *_BASE, *_WORLDS, "bss/evaluate/__init__.py", "bss/report/markdown.py"]
CODE = {
    "prepare": ["stages/prepare.py", *_BASE, "bss/data", "bss/report/figures.py"],
    "drives": ["stages/drives.py", *_REPORT, "bss/report/drives.py"],
    "cameras": ["stages/cameras.py", *_REPORT, "bss/evaluate/cameras.py", "bss/report/cameras.py"],
    "supervise": ["stages/supervise.py", *_BASE, *_TRAIN],
    "freeze": ["stages/freeze.py", *_BASE, *_NETS],
    "bootstrap": ["stages/bootstrap.py", *_BASE, *_TRAIN],
    "selfsup": ["stages/selfsup.py", *_BASE, *_TRAIN],
    "evaluate": ["stages/evaluate.py", *_BASE, "bss/evaluate", "bss/report", "bss/nets", "bss/train",
                 "bss/geometry.py", "bss/loss_equations.py", _SNIPPETS, "bss/data/classes.py"],
    "tabulate": ["stages/tabulate.py", *_BASE, "bss/report", "bss/evaluate/__init__.py", _SNIPPETS,
                 "bss/data/classes.py"],
}
ODOMETRY_POSES = "splits/kitti/odometry_poses"  # KITTI's real trajectories, which the road worlds drive along
OUTDOOR_WORLDS = ("cs", "k")  # bss.data.synthetic.OUTDOOR, named here so that the graph imports no renderer
IMPORTED = "models/imported"  # models/imported/<ds>/: a segmentation checkpoint given to stage 1
RUN_SETTINGS = ["seed", "device", "precision", "reproducible"]
KIND_COMMENTS = {
    "drives": "The road world against KITTI's real test drives it follows: motion, Table IV's trivial rows, a warp "
              "check",
    "cameras": "Each world through a perfect camera and through its own: brightness constancy and SSIM on true warps",
    "selfsup": "Table III ablation: depth + ego-motion from scratch with the photometric, SSIM, smoothness and outlier "
               "losses only, on the data and with the schedule and weights of the bootstrapped run it is compared with",
    "tabulate": "Tables I-IV from the metrics files (and each evaluation's info.json: which data, resolution, widths); "
                "the experiments beyond the paper's four in reports/tables/experiments.md",
}

HEADER = """\
# The experiment graph, written by `python -m bss.graph` from params.yaml: edit params.yaml (datasets, experiments)
# and rerun it; tests/test_graph.py fails, naming the stages, when this file and its output differ.
# prepare -> supervise -> freeze -> bootstrap / selfsup -> eval -> tabulate (README.md, "The graph").
# Stage names are literal so that users type `dvc repro eval_cs2k` (foreach would name it eval@cs2k).
# Each stage declares exactly the params it reads (tests/test_pipeline_dvc.py holds it to that): a loss weight or
# schedule key an experiment overrides is declared under experiments.<exp>, one it inherits under weights.<name>,
# bootstrap.<name> or selfsup.<name>.
# The training stages (supervise, bootstrap, selfsup) start with params.yaml's `launch`: `python` runs one process,
# `torchrun --standalone --nproc_per_node=gpu` one per GPU (DDP; docs/gpu.md); a changed launcher is a changed cmd.
# A dataset whose source is `none` is not available: its stages and those of the experiments that need it write
# "not run" placeholders as their outputs (bss/not_run.py), so `dvc repro` runs what the user's data allows.
# models/imported/<ds>/ holds a segmentation checkpoint given to stage 1 (supervise.segmentation.<ds>), if any.
# Model checkpoints and prepared data are DVC-cached; metrics, tables, figures and training logs are
# committed to git (cache: false) so that `dvc metrics diff` and `dvc plots show` work on a fresh clone.
# The prepare and training stages declare every such file as a metric or a plot (dvclive's metrics.json and
# TSVs, the figures): DVC saves a run to its run cache only then, and restores a stage from there, instead of
# running it, when its command, deps and params equal a run's it saved (another seed's, a reverted -S).
"""


def _inherited(group: str, keys: list[str], overridden: set[str]) -> list[str]:
    """`group` whole when the experiment overrides none of its keys, else each key it inherits."""
    return [group] if not overridden & set(keys) else [f"{group}.{k}" for k in keys if k not in overridden]


def _keys(raw: dict, group: str, schema: type) -> list[str]:
    """The keys of a top-level group in the params file's order (the schema's for any the file lacks)."""
    names = [f.name for f in param_fields(schema)]
    return [k for k in raw.get(group, {}) if k in names] + [k for k in names if k not in raw.get(group, {})]


def _training(name: str, script: str, args: str, deps: list[str], params: list[str]) -> dict[str, Any]:
    live, curves = f"reports/live/{name}", f"reports/figures/training/{name}.png"
    out = args.split("--out ")[1].split()[0]
    return {"cmd": f"${{launch}} -m stages.{script} {args} --live {live} --curves {curves}",
            "deps": deps, "params": params, "outs": [out],
            "metrics": [{f"{live}/metrics.json": {"cache": False}}],
            "plots": [{f"{live}/plots/metrics": {"cache": False, "x": "step"}}, {curves: {"cache": False}}]}


def ablations(params: Params) -> dict[str, str]:
    """{video dataset: experiment} of the experiments with the self-supervised-only ablation (Table III)."""
    found: dict[str, str] = {}
    for exp, cfg in params.experiments.items():
        if cfg.ablation:
            if cfg.video in found:
                raise ConfigError(f"{params.path}: experiments.{found[cfg.video]}.ablation and "
                                  f"experiments.{exp}.ablation both train selfsup_{cfg.video} on dataset "
                                  f"{cfg.video!r}; set ablation: true on one of them")
            found[cfg.video] = exp
    return found


def supervised_datasets(params: Params) -> list[str]:
    """The datasets some experiment learns from with labels, in the params' order (each gets supervise_, freeze_)."""
    wanted = {cfg.supervised for cfg in params.experiments.values()}
    return [ds for ds in params.datasets if ds in wanted]


def stages(params: Params, raw: dict, root: Path) -> dict[str, dict[str, Any]]:
    """The graph's stages, in dvc.yaml's order: {name: DVC stage}. `raw`: the params file as read (its key order);
    `root`: the project, where models/imported/<ds>/ may hold a given checkpoint."""
    out: dict[str, dict[str, Any]] = {}
    for ds, cfg in params.datasets.items():
        world = (cfg.options or {}).get("world", ds) if cfg.source == "synthetic" else None
        poses = [ODOMETRY_POSES] if world in OUTDOOR_WORLDS else []
        figure = f"reports/figures/prepared_{ds}.png"
        out[f"prepare_{ds}"] = {
            "cmd": f"python -m stages.prepare --dataset {ds} --out data/prepared/{ds} --figure {figure}",
            "deps": CODE["prepare"] + poses, "params": [f"datasets.{ds}"], "outs": [f"data/prepared/{ds}"],
            "plots": [{figure: {"cache": False}}]}
    roads = [ds for ds, cfg in params.datasets.items()
             if cfg.source == "synthetic" and (cfg.options or {}).get("world", ds) == "k"]
    if roads:
        out["drives"] = {
            "cmd": f"python -m stages.drives --dataset {roads[0]} --md reports/drives.md --metrics reports/drives.json "
                   "--figure reports/figures/drives.png",
            "deps": CODE["drives"] + [ODOMETRY_POSES], "params": [f"datasets.{roads[0]}", "evaluate.ate_snippet"],
            "metrics": [{"reports/drives.json": {"cache": False}}],
            "outs": [{"reports/drives.md": {"cache": False}}, {"reports/figures/drives.png": {"cache": False}}]}
    if any(cfg.source == "synthetic" for cfg in params.datasets.values()):
        out["cameras"] = {
            "cmd": "python -m stages.cameras --md reports/cameras.md --metrics reports/cameras.json "
                   "--figure reports/figures/cameras.png",
            "deps": CODE["cameras"] + [ODOMETRY_POSES], "params": [f"datasets.{ds}" for ds in params.datasets],
            "metrics": [{"reports/cameras.json": {"cache": False}}],
            "outs": [{"reports/cameras.md": {"cache": False}}, {"reports/figures/cameras.png": {"cache": False}}]}
    supervised = supervised_datasets(params)
    for ds in supervised:
        imported = f"{IMPORTED}/{ds}"
        given = [imported] if (root / imported).is_dir() or params.supervise.segmentation_of(ds) != "train" else []
        out[f"supervise_{ds}"] = _training(
            f"supervise_{ds}", "supervise", f"--dataset {ds} --data data/prepared/{ds} --imported {imported} "
            f"--out models/supervise_{ds}", CODE["supervise"] + [f"data/prepared/{ds}"] + given,
            RUN_SETTINGS + ["models.dispnet", "models.adapnet", "supervise"])
    for ds in supervised:
        out[f"freeze_{ds}"] = {
            "cmd": f"python -m stages.freeze --dataset {ds} --checkpoint models/supervise_{ds} "
                   f"--out models/freeze_{ds}",
            "deps": CODE["freeze"] + [f"models/supervise_{ds}"], "outs": [f"models/freeze_{ds}"]}
    boot_keys, self_keys = _keys(raw, "bootstrap", BootstrapConfig), _keys(raw, "selfsup", PoseScheduleConfig)
    weight_keys = _keys(raw, "weights", LossWeights)
    for exp, cfg in params.experiments.items():
        sup, video = cfg.supervised, cfg.video
        out[f"bootstrap_{exp}"] = _training(
            f"bootstrap_{exp}", "bootstrap", f"--exp {exp} --data data/prepared/{video} --init models/supervise_{sup} "
            f"--teacher models/freeze_{sup} --out models/bootstrap_{exp}",
            CODE["bootstrap"] + [f"data/prepared/{video}", f"models/supervise_{sup}", f"models/freeze_{sup}"],
            RUN_SETTINGS + ["models"] + _inherited("bootstrap", boot_keys, set(cfg.bootstrap))
            + [f"experiments.{exp}.weights", f"experiments.{exp}.bootstrap"]
            + _inherited("weights", weight_keys, set(cfg.weights)))
    ablated = ablations(params)
    for video, exp in ablated.items():
        cfg = params.experiments[exp]
        terms = [k for k in weight_keys if k in SELFSUP_TERMS]
        out[f"selfsup_{video}"] = _training(
            f"selfsup_{video}", "selfsup", f"--exp {exp} --data data/prepared/{video} --out models/selfsup_{video}",
            CODE["selfsup"] + [f"data/prepared/{video}"],
            RUN_SETTINGS + ["models.dispnet", "models.posenet"] + _inherited("selfsup", self_keys, set(cfg.selfsup))
            + [f"experiments.{exp}.selfsup"] + [f"weights.{k}" for k in terms if k not in cfg.weights]
            + [f"experiments.{exp}.weights.{k}" for k in terms if k in cfg.weights])
    for exp, cfg in params.experiments.items():
        sup, test = cfg.supervised, cfg.test
        ablation = ablated.get(cfg.video) == exp
        self_arg = f" --self models/selfsup_{cfg.video}" if ablation else ""
        out[f"eval_{exp}"] = {
            "cmd": f"python -m stages.evaluate --exp {exp} --data data/prepared/{test} --sup models/supervise_{sup} "
                   f"--boot models/bootstrap_{exp}{self_arg} --metrics reports/metrics/{exp}.json "
                   f"--out reports/eval/{exp} --figures reports/figures/{exp}",
            "deps": CODE["evaluate"] + [f"data/prepared/{test}", f"models/supervise_{sup}", f"models/bootstrap_{exp}"]
            + ([f"models/selfsup_{cfg.video}"] if ablation else []),
            "params": ["device", "evaluate", f"experiments.{exp}.supervised", f"experiments.{exp}.test"],
            "metrics": [{f"reports/metrics/{exp}.json": {"cache": False}}],
            "outs": [{f"reports/eval/{exp}": {"cache": False}}, {f"reports/figures/{exp}": {"cache": False}}]}
    out["tabulate"] = {
        "cmd": "python -m stages.tabulate --metrics reports/metrics --info reports/eval --out reports/tables "
               "--readme reports/README.md",
        "deps": CODE["tabulate"] + [f"reports/metrics/{exp}.json" for exp in params.experiments]
        + [f"reports/eval/{exp}/info.json" for exp in params.experiments],
        "outs": [{"reports/tables": {"cache": False}}, {"reports/README.md": {"cache": False}}]}
    return out


def _flow(value: Any) -> str:
    """A YAML flow value: lists on one line, so that each stage reads as a block of a few lines."""
    if isinstance(value, list):
        return "[" + ", ".join(_flow(v) for v in value) + "]"
    if isinstance(value, dict):
        return ", ".join(f"{k}: {_flow(v) if not isinstance(v, dict) else '{' + _flow(v) + '}'}"
                         for k, v in value.items())
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def render(graph: dict[str, dict[str, Any]]) -> str:
    """dvc.yaml's text: the header, then one block per stage."""
    lines, kinds = [HEADER, "stages:"], set()
    for name, stage in graph.items():
        kind = name.split("_")[0]
        if kind in KIND_COMMENTS and kind not in kinds:
            lines.append(f"  # {KIND_COMMENTS[kind]}")
        kinds.add(kind)
        lines.append(f"  {name}:")
        for key, value in stage.items():
            if isinstance(value, list):
                lines.append(f"    {key}: [{', '.join(_flow(v) for v in value)}]")  # [path: {cache: false}]
            else:
                lines.append(f"    {key}: {value}")
    return "\n".join(lines) + "\n"


def generate(params_path: str | Path = "params.yaml", root: str | Path = ".") -> str:
    """dvc.yaml's text for the params file `params_path`, in the project folder `root`."""
    params = load_params(params_path)
    return render(stages(params, read_yaml(Path(params_path)), Path(root)))


def stale_stages(committed: str, generated: str) -> list[str]:
    """The names of the stages whose blocks differ between two dvc.yaml texts (added, removed or changed)."""
    import yaml

    old, new = (yaml.safe_load(text).get("stages", {}) for text in (committed, generated))
    return sorted(name for name in set(old) | set(new) if old.get(name) != new.get(name))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("--out", default="dvc.yaml")
    ap.add_argument("--check", action="store_true", help="compare --out with the output instead of writing it")
    args = ap.parse_args(argv)
    text = generate(args.params, Path(args.out).resolve().parent)
    if args.check:
        current = Path(args.out).read_text() if Path(args.out).exists() else ""
        if current == text:
            print(f"{args.out} is what {args.params} makes")
            return 0
        differ = stale_stages(current, text) or ["(comments or layout only)"]
        diff = "".join(list(difflib.unified_diff(current.splitlines(True), text.splitlines(True), args.out,
                                                 "generated"))[:40])
        print(f"{args.out} differs from what {args.params} makes, in stages {differ}; run "
              f"`python -m bss.graph --params {args.params} --out {args.out}`\n{diff}", file=sys.stderr)
        return 1
    write_text_atomic(args.out, text)
    print(f"{args.out}: {text.count(chr(10) + '    cmd: ')} stages from {args.params}")
    return 0


if __name__ == "__main__":
    try:
        raise SystemExit(main())
    except ConfigError as e:
        raise SystemExit(f"bss.graph: {e}") from None
