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

stages:
  prepare_cs:
    cmd: python -m stages.prepare --dataset cs --out data/prepared/cs --figure reports/figures/prepared_cs.png
    deps: [stages/prepare.py, stages/__init__.py, bss/cpu_pins.py, bss/launcher.py, stages/cli.py, bss/cli.py, bss/errors.py, bss/not_run.py, bss/report/timings.py, bss/io.py, bss/config.py, bss/schema.py, bss/params_yaml.py, bss/data, bss/report/figures.py, splits/kitti/odometry_poses]
    params: [datasets.cs]
    outs: [data/prepared/cs]
    plots: [reports/figures/prepared_cs.png: {cache: false}]
  prepare_k:
    cmd: python -m stages.prepare --dataset k --out data/prepared/k --figure reports/figures/prepared_k.png
    deps: [stages/prepare.py, stages/__init__.py, bss/cpu_pins.py, bss/launcher.py, stages/cli.py, bss/cli.py, bss/errors.py, bss/not_run.py, bss/report/timings.py, bss/io.py, bss/config.py, bss/schema.py, bss/params_yaml.py, bss/data, bss/report/figures.py, splits/kitti/odometry_poses]
    params: [datasets.k]
    outs: [data/prepared/k]
    plots: [reports/figures/prepared_k.png: {cache: false}]
  prepare_sn:
    cmd: python -m stages.prepare --dataset sn --out data/prepared/sn --figure reports/figures/prepared_sn.png
    deps: [stages/prepare.py, stages/__init__.py, bss/cpu_pins.py, bss/launcher.py, stages/cli.py, bss/cli.py, bss/errors.py, bss/not_run.py, bss/report/timings.py, bss/io.py, bss/config.py, bss/schema.py, bss/params_yaml.py, bss/data, bss/report/figures.py]
    params: [datasets.sn]
    outs: [data/prepared/sn]
    plots: [reports/figures/prepared_sn.png: {cache: false}]
  prepare_sun:
    cmd: python -m stages.prepare --dataset sun --out data/prepared/sun --figure reports/figures/prepared_sun.png
    deps: [stages/prepare.py, stages/__init__.py, bss/cpu_pins.py, bss/launcher.py, stages/cli.py, bss/cli.py, bss/errors.py, bss/not_run.py, bss/report/timings.py, bss/io.py, bss/config.py, bss/schema.py, bss/params_yaml.py, bss/data, bss/report/figures.py]
    params: [datasets.sun]
    outs: [data/prepared/sun]
    plots: [reports/figures/prepared_sun.png: {cache: false}]
  # The road world against KITTI's real test drives it follows: motion, Table IV's trivial rows, a warp check
  drives:
    cmd: python -m stages.drives --dataset k --md reports/drives.md --metrics reports/drives.json --figure reports/figures/drives.png
    deps: [stages/drives.py, stages/report_cli.py, stages/__init__.py, bss/cpu_pins.py, bss/launcher.py, stages/cli.py, bss/cli.py, bss/errors.py, bss/not_run.py, bss/report/timings.py, bss/io.py, bss/config.py, bss/schema.py, bss/params_yaml.py, bss/data, bss/evaluate/drives.py, bss/evaluate/odometry.py, bss/evaluate/baselines.py, bss/geometry.py, bss/loss_equations.py, bss/report/figures.py, bss/evaluate/__init__.py, bss/report/markdown.py, bss/report/drives.py, splits/kitti/odometry_poses]
    params: [datasets.k, evaluate.ate_snippet]
    metrics: [reports/drives.json: {cache: false}]
    outs: [reports/drives.md: {cache: false}, reports/figures/drives.png: {cache: false}]
  # Each world through a perfect camera and through its own: brightness constancy and SSIM on true warps
  cameras:
    cmd: python -m stages.cameras --md reports/cameras.md --metrics reports/cameras.json --figure reports/figures/cameras.png
    deps: [stages/cameras.py, stages/report_cli.py, stages/__init__.py, bss/cpu_pins.py, bss/launcher.py, stages/cli.py, bss/cli.py, bss/errors.py, bss/not_run.py, bss/report/timings.py, bss/io.py, bss/config.py, bss/schema.py, bss/params_yaml.py, bss/data, bss/evaluate/drives.py, bss/evaluate/odometry.py, bss/evaluate/baselines.py, bss/geometry.py, bss/loss_equations.py, bss/report/figures.py, bss/evaluate/__init__.py, bss/report/markdown.py, bss/evaluate/cameras.py, bss/report/cameras.py, splits/kitti/odometry_poses]
    params: [datasets.cs, datasets.k, datasets.sn, datasets.sun]
    metrics: [reports/cameras.json: {cache: false}]
    outs: [reports/cameras.md: {cache: false}, reports/figures/cameras.png: {cache: false}]
  supervise_cs:
    cmd: ${launch} -m stages.supervise --dataset cs --data data/prepared/cs --imported models/imported/cs --out models/supervise_cs --live reports/live/supervise_cs --curves reports/figures/training/supervise_cs.png
    deps: [stages/supervise.py, stages/__init__.py, bss/cpu_pins.py, bss/launcher.py, stages/cli.py, bss/cli.py, bss/errors.py, bss/not_run.py, bss/report/timings.py, bss/io.py, bss/config.py, bss/schema.py, bss/params_yaml.py, stages/training_cli.py, bss/train, bss/nets, bss/losses.py, bss/fused_losses.py, bss/csrc, bss/loss_equations.py, bss/geometry.py, bss/data/snippets, bss/data/classes.py, bss/report/figures.py, data/prepared/cs, models/imported/cs]
    params: [seed, device, precision, reproducible, models.dispnet, models.adapnet, supervise]
    outs: [models/supervise_cs]
    metrics: [reports/live/supervise_cs/metrics.json: {cache: false}]
    plots: [reports/live/supervise_cs/plots/metrics: {cache: false, x: step}, reports/figures/training/supervise_cs.png: {cache: false}]
  supervise_sn:
    cmd: ${launch} -m stages.supervise --dataset sn --data data/prepared/sn --imported models/imported/sn --out models/supervise_sn --live reports/live/supervise_sn --curves reports/figures/training/supervise_sn.png
    deps: [stages/supervise.py, stages/__init__.py, bss/cpu_pins.py, bss/launcher.py, stages/cli.py, bss/cli.py, bss/errors.py, bss/not_run.py, bss/report/timings.py, bss/io.py, bss/config.py, bss/schema.py, bss/params_yaml.py, stages/training_cli.py, bss/train, bss/nets, bss/losses.py, bss/fused_losses.py, bss/csrc, bss/loss_equations.py, bss/geometry.py, bss/data/snippets, bss/data/classes.py, bss/report/figures.py, data/prepared/sn, models/imported/sn]
    params: [seed, device, precision, reproducible, models.dispnet, models.adapnet, supervise]
    outs: [models/supervise_sn]
    metrics: [reports/live/supervise_sn/metrics.json: {cache: false}]
    plots: [reports/live/supervise_sn/plots/metrics: {cache: false, x: step}, reports/figures/training/supervise_sn.png: {cache: false}]
  supervise_sun:
    cmd: ${launch} -m stages.supervise --dataset sun --data data/prepared/sun --imported models/imported/sun --out models/supervise_sun --live reports/live/supervise_sun --curves reports/figures/training/supervise_sun.png
    deps: [stages/supervise.py, stages/__init__.py, bss/cpu_pins.py, bss/launcher.py, stages/cli.py, bss/cli.py, bss/errors.py, bss/not_run.py, bss/report/timings.py, bss/io.py, bss/config.py, bss/schema.py, bss/params_yaml.py, stages/training_cli.py, bss/train, bss/nets, bss/losses.py, bss/fused_losses.py, bss/csrc, bss/loss_equations.py, bss/geometry.py, bss/data/snippets, bss/data/classes.py, bss/report/figures.py, data/prepared/sun, models/imported/sun]
    params: [seed, device, precision, reproducible, models.dispnet, models.adapnet, supervise]
    outs: [models/supervise_sun]
    metrics: [reports/live/supervise_sun/metrics.json: {cache: false}]
    plots: [reports/live/supervise_sun/plots/metrics: {cache: false, x: step}, reports/figures/training/supervise_sun.png: {cache: false}]
  freeze_cs:
    cmd: python -m stages.freeze --dataset cs --checkpoint models/supervise_cs --out models/freeze_cs
    deps: [stages/freeze.py, stages/__init__.py, bss/cpu_pins.py, bss/launcher.py, stages/cli.py, bss/cli.py, bss/errors.py, bss/not_run.py, bss/report/timings.py, bss/io.py, bss/config.py, bss/schema.py, bss/params_yaml.py, bss/train, bss/nets, bss/losses.py, bss/fused_losses.py, bss/csrc, bss/loss_equations.py, bss/geometry.py, bss/data/snippets, bss/data/classes.py, bss/report/figures.py, models/supervise_cs]
    outs: [models/freeze_cs]
  freeze_sn:
    cmd: python -m stages.freeze --dataset sn --checkpoint models/supervise_sn --out models/freeze_sn
    deps: [stages/freeze.py, stages/__init__.py, bss/cpu_pins.py, bss/launcher.py, stages/cli.py, bss/cli.py, bss/errors.py, bss/not_run.py, bss/report/timings.py, bss/io.py, bss/config.py, bss/schema.py, bss/params_yaml.py, bss/train, bss/nets, bss/losses.py, bss/fused_losses.py, bss/csrc, bss/loss_equations.py, bss/geometry.py, bss/data/snippets, bss/data/classes.py, bss/report/figures.py, models/supervise_sn]
    outs: [models/freeze_sn]
  freeze_sun:
    cmd: python -m stages.freeze --dataset sun --checkpoint models/supervise_sun --out models/freeze_sun
    deps: [stages/freeze.py, stages/__init__.py, bss/cpu_pins.py, bss/launcher.py, stages/cli.py, bss/cli.py, bss/errors.py, bss/not_run.py, bss/report/timings.py, bss/io.py, bss/config.py, bss/schema.py, bss/params_yaml.py, bss/train, bss/nets, bss/losses.py, bss/fused_losses.py, bss/csrc, bss/loss_equations.py, bss/geometry.py, bss/data/snippets, bss/data/classes.py, bss/report/figures.py, models/supervise_sun]
    outs: [models/freeze_sun]
  bootstrap_sn2sn:
    cmd: ${launch} -m stages.bootstrap --exp sn2sn --data data/prepared/sn --init models/supervise_sn --teacher models/freeze_sn --out models/bootstrap_sn2sn --live reports/live/bootstrap_sn2sn --curves reports/figures/training/bootstrap_sn2sn.png
    deps: [stages/bootstrap.py, stages/__init__.py, bss/cpu_pins.py, bss/launcher.py, stages/cli.py, bss/cli.py, bss/errors.py, bss/not_run.py, bss/report/timings.py, bss/io.py, bss/config.py, bss/schema.py, bss/params_yaml.py, stages/training_cli.py, bss/train, bss/nets, bss/losses.py, bss/fused_losses.py, bss/csrc, bss/loss_equations.py, bss/geometry.py, bss/data/snippets, bss/data/classes.py, bss/report/figures.py, data/prepared/sn, models/supervise_sn, models/freeze_sn]
    params: [seed, device, precision, reproducible, models, bootstrap, experiments.sn2sn.weights, experiments.sn2sn.bootstrap, weights]
    outs: [models/bootstrap_sn2sn]
    metrics: [reports/live/bootstrap_sn2sn/metrics.json: {cache: false}]
    plots: [reports/live/bootstrap_sn2sn/plots/metrics: {cache: false, x: step}, reports/figures/training/bootstrap_sn2sn.png: {cache: false}]
  bootstrap_sun2sn:
    cmd: ${launch} -m stages.bootstrap --exp sun2sn --data data/prepared/sn --init models/supervise_sun --teacher models/freeze_sun --out models/bootstrap_sun2sn --live reports/live/bootstrap_sun2sn --curves reports/figures/training/bootstrap_sun2sn.png
    deps: [stages/bootstrap.py, stages/__init__.py, bss/cpu_pins.py, bss/launcher.py, stages/cli.py, bss/cli.py, bss/errors.py, bss/not_run.py, bss/report/timings.py, bss/io.py, bss/config.py, bss/schema.py, bss/params_yaml.py, stages/training_cli.py, bss/train, bss/nets, bss/losses.py, bss/fused_losses.py, bss/csrc, bss/loss_equations.py, bss/geometry.py, bss/data/snippets, bss/data/classes.py, bss/report/figures.py, data/prepared/sn, models/supervise_sun, models/freeze_sun]
    params: [seed, device, precision, reproducible, models, bootstrap.steps, bootstrap.batch_size, bootstrap.lr, bootstrap.pose_lr, bootstrap.pose_warmup_steps, bootstrap.scale_max, bootstrap.flip, bootstrap.lr_drop_at, bootstrap.checkpoint_every, bootstrap.log_every, bootstrap.workers, experiments.sun2sn.weights, experiments.sun2sn.bootstrap, weights.photometric, weights.ssim, weights.semantic_consistency, weights.semantic_prior]
    outs: [models/bootstrap_sun2sn]
    metrics: [reports/live/bootstrap_sun2sn/metrics.json: {cache: false}]
    plots: [reports/live/bootstrap_sun2sn/plots/metrics: {cache: false, x: step}, reports/figures/training/bootstrap_sun2sn.png: {cache: false}]
  bootstrap_cs2cs:
    cmd: ${launch} -m stages.bootstrap --exp cs2cs --data data/prepared/cs --init models/supervise_cs --teacher models/freeze_cs --out models/bootstrap_cs2cs --live reports/live/bootstrap_cs2cs --curves reports/figures/training/bootstrap_cs2cs.png
    deps: [stages/bootstrap.py, stages/__init__.py, bss/cpu_pins.py, bss/launcher.py, stages/cli.py, bss/cli.py, bss/errors.py, bss/not_run.py, bss/report/timings.py, bss/io.py, bss/config.py, bss/schema.py, bss/params_yaml.py, stages/training_cli.py, bss/train, bss/nets, bss/losses.py, bss/fused_losses.py, bss/csrc, bss/loss_equations.py, bss/geometry.py, bss/data/snippets, bss/data/classes.py, bss/report/figures.py, data/prepared/cs, models/supervise_cs, models/freeze_cs]
    params: [seed, device, precision, reproducible, models, bootstrap.steps, bootstrap.batch_size, bootstrap.lr, bootstrap.pose_lr, bootstrap.pose_warmup_steps, bootstrap.scale_max, bootstrap.flip, bootstrap.lr_drop_at, bootstrap.checkpoint_every, bootstrap.log_every, bootstrap.workers, experiments.cs2cs.weights, experiments.cs2cs.bootstrap, weights.photometric, weights.ssim, weights.semantic_consistency, weights.outlier, weights.depth_prior, weights.semantic_prior]
    outs: [models/bootstrap_cs2cs]
    metrics: [reports/live/bootstrap_cs2cs/metrics.json: {cache: false}]
    plots: [reports/live/bootstrap_cs2cs/plots/metrics: {cache: false, x: step}, reports/figures/training/bootstrap_cs2cs.png: {cache: false}]
  bootstrap_cs2k:
    cmd: ${launch} -m stages.bootstrap --exp cs2k --data data/prepared/k --init models/supervise_cs --teacher models/freeze_cs --out models/bootstrap_cs2k --live reports/live/bootstrap_cs2k --curves reports/figures/training/bootstrap_cs2k.png
    deps: [stages/bootstrap.py, stages/__init__.py, bss/cpu_pins.py, bss/launcher.py, stages/cli.py, bss/cli.py, bss/errors.py, bss/not_run.py, bss/report/timings.py, bss/io.py, bss/config.py, bss/schema.py, bss/params_yaml.py, stages/training_cli.py, bss/train, bss/nets, bss/losses.py, bss/fused_losses.py, bss/csrc, bss/loss_equations.py, bss/geometry.py, bss/data/snippets, bss/data/classes.py, bss/report/figures.py, data/prepared/k, models/supervise_cs, models/freeze_cs]
    params: [seed, device, precision, reproducible, models, bootstrap.steps, bootstrap.batch_size, bootstrap.lr, bootstrap.pose_lr, bootstrap.scale_max, bootstrap.flip, bootstrap.lr_drop_at, bootstrap.batchnorm, bootstrap.checkpoint_every, bootstrap.log_every, bootstrap.workers, experiments.cs2k.weights, experiments.cs2k.bootstrap, weights.photometric, weights.ssim, weights.semantic_consistency, weights.semantic_prior]
    outs: [models/bootstrap_cs2k]
    metrics: [reports/live/bootstrap_cs2k/metrics.json: {cache: false}]
    plots: [reports/live/bootstrap_cs2k/plots/metrics: {cache: false, x: step}, reports/figures/training/bootstrap_cs2k.png: {cache: false}]
  # Table III ablation: depth + ego-motion from scratch with the photometric, SSIM, smoothness and outlier losses only, on the data and with the schedule and weights of the bootstrapped run it is compared with
  selfsup_sn:
    cmd: ${launch} -m stages.selfsup --exp sn2sn --data data/prepared/sn --out models/selfsup_sn --live reports/live/selfsup_sn --curves reports/figures/training/selfsup_sn.png
    deps: [stages/selfsup.py, stages/__init__.py, bss/cpu_pins.py, bss/launcher.py, stages/cli.py, bss/cli.py, bss/errors.py, bss/not_run.py, bss/report/timings.py, bss/io.py, bss/config.py, bss/schema.py, bss/params_yaml.py, stages/training_cli.py, bss/train, bss/nets, bss/losses.py, bss/fused_losses.py, bss/csrc, bss/loss_equations.py, bss/geometry.py, bss/data/snippets, bss/data/classes.py, bss/report/figures.py, data/prepared/sn]
    params: [seed, device, precision, reproducible, models.dispnet, models.posenet, selfsup.batch_size, selfsup.lr, selfsup.pose_lr, selfsup.scale_max, selfsup.flip, selfsup.lr_drop_at, selfsup.checkpoint_every, selfsup.log_every, selfsup.workers, experiments.sn2sn.selfsup, weights.photometric, weights.ssim, weights.smoothness, weights.outlier]
    outs: [models/selfsup_sn]
    metrics: [reports/live/selfsup_sn/metrics.json: {cache: false}]
    plots: [reports/live/selfsup_sn/plots/metrics: {cache: false, x: step}, reports/figures/training/selfsup_sn.png: {cache: false}]
  selfsup_k:
    cmd: ${launch} -m stages.selfsup --exp cs2k --data data/prepared/k --out models/selfsup_k --live reports/live/selfsup_k --curves reports/figures/training/selfsup_k.png
    deps: [stages/selfsup.py, stages/__init__.py, bss/cpu_pins.py, bss/launcher.py, stages/cli.py, bss/cli.py, bss/errors.py, bss/not_run.py, bss/report/timings.py, bss/io.py, bss/config.py, bss/schema.py, bss/params_yaml.py, stages/training_cli.py, bss/train, bss/nets, bss/losses.py, bss/fused_losses.py, bss/csrc, bss/loss_equations.py, bss/geometry.py, bss/data/snippets, bss/data/classes.py, bss/report/figures.py, data/prepared/k]
    params: [seed, device, precision, reproducible, models.dispnet, models.posenet, selfsup, experiments.cs2k.selfsup, weights.photometric, weights.ssim, experiments.cs2k.weights.smoothness, experiments.cs2k.weights.outlier]
    outs: [models/selfsup_k]
    metrics: [reports/live/selfsup_k/metrics.json: {cache: false}]
    plots: [reports/live/selfsup_k/plots/metrics: {cache: false, x: step}, reports/figures/training/selfsup_k.png: {cache: false}]
  eval_sn2sn:
    cmd: python -m stages.evaluate --exp sn2sn --data data/prepared/sn --sup models/supervise_sn --boot models/bootstrap_sn2sn --self models/selfsup_sn --metrics reports/metrics/sn2sn.json --out reports/eval/sn2sn --figures reports/figures/sn2sn
    deps: [stages/evaluate.py, stages/__init__.py, bss/cpu_pins.py, bss/launcher.py, stages/cli.py, bss/cli.py, bss/errors.py, bss/not_run.py, bss/report/timings.py, bss/io.py, bss/config.py, bss/schema.py, bss/params_yaml.py, bss/evaluate, bss/report, bss/nets, bss/train, bss/geometry.py, bss/loss_equations.py, bss/data/snippets, bss/data/classes.py, data/prepared/sn, models/supervise_sn, models/bootstrap_sn2sn, models/selfsup_sn]
    params: [device, evaluate, experiments.sn2sn.supervised, experiments.sn2sn.test]
    metrics: [reports/metrics/sn2sn.json: {cache: false}]
    outs: [reports/eval/sn2sn: {cache: false}, reports/figures/sn2sn: {cache: false}]
  eval_sun2sn:
    cmd: python -m stages.evaluate --exp sun2sn --data data/prepared/sn --sup models/supervise_sun --boot models/bootstrap_sun2sn --metrics reports/metrics/sun2sn.json --out reports/eval/sun2sn --figures reports/figures/sun2sn
    deps: [stages/evaluate.py, stages/__init__.py, bss/cpu_pins.py, bss/launcher.py, stages/cli.py, bss/cli.py, bss/errors.py, bss/not_run.py, bss/report/timings.py, bss/io.py, bss/config.py, bss/schema.py, bss/params_yaml.py, bss/evaluate, bss/report, bss/nets, bss/train, bss/geometry.py, bss/loss_equations.py, bss/data/snippets, bss/data/classes.py, data/prepared/sn, models/supervise_sun, models/bootstrap_sun2sn]
    params: [device, evaluate, experiments.sun2sn.supervised, experiments.sun2sn.test]
    metrics: [reports/metrics/sun2sn.json: {cache: false}]
    outs: [reports/eval/sun2sn: {cache: false}, reports/figures/sun2sn: {cache: false}]
  eval_cs2cs:
    cmd: python -m stages.evaluate --exp cs2cs --data data/prepared/cs --sup models/supervise_cs --boot models/bootstrap_cs2cs --metrics reports/metrics/cs2cs.json --out reports/eval/cs2cs --figures reports/figures/cs2cs
    deps: [stages/evaluate.py, stages/__init__.py, bss/cpu_pins.py, bss/launcher.py, stages/cli.py, bss/cli.py, bss/errors.py, bss/not_run.py, bss/report/timings.py, bss/io.py, bss/config.py, bss/schema.py, bss/params_yaml.py, bss/evaluate, bss/report, bss/nets, bss/train, bss/geometry.py, bss/loss_equations.py, bss/data/snippets, bss/data/classes.py, data/prepared/cs, models/supervise_cs, models/bootstrap_cs2cs]
    params: [device, evaluate, experiments.cs2cs.supervised, experiments.cs2cs.test]
    metrics: [reports/metrics/cs2cs.json: {cache: false}]
    outs: [reports/eval/cs2cs: {cache: false}, reports/figures/cs2cs: {cache: false}]
  eval_cs2k:
    cmd: python -m stages.evaluate --exp cs2k --data data/prepared/k --sup models/supervise_cs --boot models/bootstrap_cs2k --self models/selfsup_k --metrics reports/metrics/cs2k.json --out reports/eval/cs2k --figures reports/figures/cs2k
    deps: [stages/evaluate.py, stages/__init__.py, bss/cpu_pins.py, bss/launcher.py, stages/cli.py, bss/cli.py, bss/errors.py, bss/not_run.py, bss/report/timings.py, bss/io.py, bss/config.py, bss/schema.py, bss/params_yaml.py, bss/evaluate, bss/report, bss/nets, bss/train, bss/geometry.py, bss/loss_equations.py, bss/data/snippets, bss/data/classes.py, data/prepared/k, models/supervise_cs, models/bootstrap_cs2k, models/selfsup_k]
    params: [device, evaluate, experiments.cs2k.supervised, experiments.cs2k.test]
    metrics: [reports/metrics/cs2k.json: {cache: false}]
    outs: [reports/eval/cs2k: {cache: false}, reports/figures/cs2k: {cache: false}]
  # Tables I-IV from the metrics files (and each evaluation's info.json: which data, resolution, widths); the experiments beyond the paper's four in reports/tables/experiments.md
  tabulate:
    cmd: python -m stages.tabulate --metrics reports/metrics --info reports/eval --out reports/tables --readme reports/README.md
    deps: [stages/tabulate.py, stages/__init__.py, bss/cpu_pins.py, bss/launcher.py, stages/cli.py, bss/cli.py, bss/errors.py, bss/not_run.py, bss/report/timings.py, bss/io.py, bss/config.py, bss/schema.py, bss/params_yaml.py, bss/report, bss/evaluate/__init__.py, bss/data/snippets, bss/data/classes.py, reports/metrics/sn2sn.json, reports/metrics/sun2sn.json, reports/metrics/cs2cs.json, reports/metrics/cs2k.json, reports/eval/sn2sn/info.json, reports/eval/sun2sn/info.json, reports/eval/cs2cs/info.json, reports/eval/cs2k/info.json]
    outs: [reports/tables: {cache: false}, reports/README.md: {cache: false}]
