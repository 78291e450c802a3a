# bss parameters, tiny profile: the end-to-end test's DVC run (seconds per stage). Same keys as params.yaml.
# Every stage declares in dvc.yaml exactly the keys below that it reads. profiles/paper.yaml holds the
# paper-scale profile for a GPU user with the real datasets; profiles/tiny.yaml the tests' profile.

seed: 0            # global seed: network initialisation, data order, augmentation
device: auto       # auto = CUDA when present, else CPU
precision: auto    # training steps: auto = bf16 autocast on a CUDA GPU with native bf16, else fp32; fp32 | bf16
reproducible: true # CPU: pin torch's kernels to AVX2 and the threads to the cores, so that a seed trains to the
                   # same bits on every AVX2 CPU however busy (docs/training.md, "What is the same on every CPU")
launch: python     # the training stages' launcher (dvc.yaml): python, one process; on a machine with N GPUs
                   # torchrun --standalone --nproc_per_node=gpu trains each stage on all of them (docs/gpu.md)

datasets:
  # source: synthetic (a rendered stand-in world of the same name) or a real adapter:
  #   kitti_raw | cityscapes | scannet | sunrgbd, reading `root` (see README, "Real datasets").
  # storage: how prepared shards hold their fields (raw | png | jpeg: params.yaml)
  # splits: number of items per split (labeled frames, 3-frame snippets, test frames, odometry frames;
  #   probe: 3-frame snippets WITH depth and labels for the semantic-consistency diagnostic, never trained on).
  cs:              # Cityscapes stand-in: city streets, 11 classes, busy with cars and pedestrians
    source: synthetic
    root: null
    height: 32
    width: 64
    seed: 11
    splits: {train: 8, snippets: 8, test: 4, probe: 2}
    options: {camera: true}
    storage: raw
  k:               # KITTI stand-in: rural roads, same 11 classes, another look (Cityscapes -> KITTI gap)
    source: synthetic
    root: null
    height: 32
    width: 96
    seed: 12
    splits: {snippets: 8, test: 4, odom_09: 10, odom_10: 10, probe: 2}
    options: {camera: true}
    storage: raw
  sn:              # ScanNet stand-in: indoor rooms, 20 classes, hand-held camera
    source: synthetic
    root: null
    height: 32
    width: 64
    seed: 13
    splits: {train: 8, snippets: 8, test: 4, probe: 2}
    options: {camera: true}
    storage: raw
  sun:             # SUN RGB-D stand-in: indoor rooms in another style, 37 classes (19 shared with sn)
    source: synthetic
    root: null
    height: 32
    width: 64
    seed: 14
    splits: {train: 8, test: 4}
    options: {camera: true}
    storage: raw

models:            # width multipliers: 1.0 is the published architecture (README lists parameter counts)
  # init: a torchvision-format ResNet-50 to start the encoder from: a local .pth, `torchvision` (its ImageNet
  # weights, downloaded once), or null (the default trains from scratch; nothing is downloaded).
  dispnet: {width: 0.125, init: null}
  posenet: {width: 0.125, output_scale: 0.1}
  adapnet: {width: 0.0625, dropout: 0.5, init: null, variant: torchvision}

supervise:         # stage 1: depth (L1 on inverse depth) + segmentation (cross-entropy), labeled frames
  steps: 4
  batch_size: 2
  lr: 0.001
  scale_max: 1.15  # random scale-and-crop augmentation: zoom in [1, scale_max], crop back
  checkpoint_every: 2
  log_every: 1
  workers: 0
  segmentation: {cs: train, sn: train, sun: train}  # per dataset: train, or a checkpoint (params.yaml)

bootstrap:         # stage 2
  steps: 4
  batch_size: 2
  lr: 0.0002
  pose_lr: 0.001
  pose_warmup_steps: 2
  scale_max: 1.15
  flip: 0.5
  lr_drop_at: 1.0
  batchnorm: frozen
  checkpoint_every: 2
  log_every: 1
  workers: 0

selfsup:           # the Table III ablation
  steps: 4
  batch_size: 2
  lr: 0.001
  pose_lr: 0.001
  scale_max: 1.15
  flip: 0.5
  lr_drop_at: 1.0
  checkpoint_every: 2
  log_every: 1
  workers: 0

# Loss weights (paper §III-D), named after the losses. These are the defaults every experiment inherits;
# experiments.<exp>.weights holds only what that experiment changes. All losses are means over pixels.
weights:
  photometric: 1.0
  ssim: 0.15
  semantic_consistency: 0.8
  smoothness: 0.025
  outlier: 0.08
  depth_prior: 0.08
  semantic_prior: 1.5

experiments:       # supervised data -> self-supervised data, tested on `test`
  sn2sn:
    supervised: sn
    video: sn
    test: sn
    weights: {}
    bootstrap: {}
    selfsup: {steps: 3}
    ablation: true
  sun2sn:
    supervised: sun
    video: sn
    test: sn
    weights: {smoothness: 0.01, outlier: 0.07, depth_prior: 0.03}
    bootstrap: {batchnorm: batch}
    selfsup: {}
    ablation: false
  cs2cs:
    supervised: cs
    video: cs
    test: cs
    weights: {smoothness: 0.07}
    bootstrap: {batchnorm: reestimate}
    selfsup: {}
    ablation: false
  cs2k:
    supervised: cs
    video: k
    test: k
    weights: {smoothness: 0.01, outlier: 0.07, depth_prior: 0.03}
    bootstrap: {pose_warmup_steps: 3}
    selfsup: {}
    ablation: true

evaluate:
  outdoor_depth: {min: 0.001, max: 80.0}   # Eigen protocol caps (KITTI, Cityscapes)
  indoor_depth: {min: 0.001, max: 10.0}    # ScanNet: sensor range up to 10 m
  ate_snippet: 5                           # SfMLearner's 5-frame snippets for ATE
  figure_samples: 2                        # rows of the qualitative figures
