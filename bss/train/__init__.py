"""Training (paper §III-B to §III-D): one shared loop and the three kinds of training stage.

- `bss.train.loop`: device, torchrun/DDP, seeded data order, atomic checkpoints and exact resume, NaN guard,
  progress bar, dvclive logging (`train`, `init_runtime`, `NonFiniteLossError`).
- `bss.train.supervised`: stage 1, depth L1 on inverse depth + AdapNet++ cross-entropy (`run`).
- `bss.train.bootstrap`: the frozen teacher (`freeze_checkpoint`), stage 2 (`run_bootstrap`) and the
  self-supervised-only ablation (`run_selfsup`), both on `BootstrapLoss`.
"""
