# bss parameters, paper profile: the real datasets at the paper's resolutions (768x384 ScanNet/Cityscapes,
# 416x128 KITTI), full network widths, and vid2depth's schedule (lr 2e-4, batch 4, 200k steps), for a GPU user.
# Use it with:  cp profiles/paper.yaml params.yaml && dvc repro   (see README, "Real datasets").
# Each key's source (paper, public code or our choice): docs/real_datasets.md, "The paper profile, key by key".
# The paper states no iteration counts: stage 2 and the ablation take vid2depth's train_steps, stage 1's is ours.

seed: 0           # ours (vid2depth and SfMLearner fix 8964 for TF's generators, which torch's do not share)
device: auto
precision: auto    # bf16 autocast on a GPU with native bf16 (Ampere and later), else fp32
reproducible: false  # the CPU pins of bss.cpu_pins: no use on a GPU
launch: torchrun --standalone --nproc_per_node=gpu  # the training stages' launcher: one DDP process per GPU (python: one process)

datasets:
  cs:
    source: cityscapes
    root: data/raw/cityscapes
    height: 384
    width: 768
    seed: 11
    splits: {train: 2975, snippets: 80000, test: 500}   # snippets: a cap above vid2depth's ~77k, so all of them
    storage: jpeg        # images JPEG q95, labels PNG, depth float16: ours, to fit a disk (reports/scale.md)
    options:
      keep_top: 0.75     # rows kept from the top: the bottom quarter shows the car hood (as vid2depth)
      snippet_targets: every_frame   # vid2depth's snippets: every frame of each 30-frame clip is a target
      snippet_skip: 2    # frames 2 apart (vid2depth: Cityscapes' 17 Hz brought near KITTI's 10 Hz)
  cs416:               # Cityscapes again at KITTI's 416x128: cs2k's stage 1, at Table III's resolution
    source: cityscapes
    root: data/raw/cityscapes
    height: 128
    width: 416
    seed: 15
    splits: {train: 2975}   # the labelled frames only: cs2k's video and test are KITTI's
    storage: jpeg
    options:
      keep_top: 0.75
  k:
    source: kitti_raw
    root: data/raw/kitti_raw
    height: 128
    width: 416
    seed: 12
    splits: {snippets: 50000, test: 200, test_depth: 697, odom_09: 1591, odom_10: 1201}  # ~44.5k snippets: all
    storage: jpeg
    options:             # split lists: see README, "Real datasets", for where each is published
      eigen_test_files: splits/kitti/eigen_test_files.txt
      test_scenes: splits/kitti/test_scenes_eigen.txt
      static_frames: splits/kitti/static_frames.txt
      odometry_root: data/raw/kitti_odometry
      semantics_root: data/raw/kitti_semantics
      use_image_03: true     # both cameras, as SfMLearner and vid2depth
      snippet_skip: 1
      snippet_stride: 1
  sn:
    source: scannet
    root: data/raw/scannet/scannet_frames_25k   # the 25k frames' folder (docs/real_datasets.md, ScanNet v2)
    height: 384
    width: 768
    seed: 13
    splits: {train: 19466, snippets: 20000, test: 6000}   # test: a cap above the 25k val frames, so all of them
    storage: jpeg
    options:
      train_scenes: splits/scannet/scannetv2_train.txt
      val_scenes: splits/scannet/scannetv2_val.txt
      sequences_root: data/raw/scannet/scans
      snippet_every: 100     # one snippet every 100 frames (paper)
      snippet_skip: 10       # 10 frames between snippet frames (paper)
      color_size: [1296, 968]
  sun:
    source: sunrgbd
    root: data/raw/sunrgbd
    height: 384
    width: 768
    seed: 14
    splits: {train: 5285, test: 5050}
    storage: jpeg
    options: {}          # seg_mat, meta_mat, split_mat: the toolbox files, if moved from under root

models:
  dispnet: {width: 1.0, init: null}
  posenet: {width: 1.0, output_scale: 0.01}   # SfMLearner's output scale
  # adapnet: dropout 0.7 = the public AdapNet_pp.py's keep_prob 0.3 on res5c. Stage 1 takes the public checkpoints
  # (paper §IV); to train it from ImageNet instead, as the public code does: variant and init `torchvision`
  adapnet: {width: 1.0, dropout: 0.7, init: null, variant: public}  # public: the topology of the public checkpoints

supervise:              # depth (the paper's own addition to vid2depth, its schedule unstated): ours unless noted
  steps: 150000
  batch_size: 8         # AdapNet-pp's config/cityscapes_train.config
  lr: 0.0001
  scale_max: 1.15       # vid2depth's reader.py range
  checkpoint_every: 5000
  log_every: 50
  workers: 8
  # segmentation: the public AdapNet++ checkpoints (paper §IV), imported with python -m bss.nets.import_adapnet
  # (cs416: the Cityscapes release again, imported into models/imported/cs416)
  segmentation: {cs: models/imported/cs/seg.pt, cs416: models/imported/cs416/seg.pt, sn: models/imported/sn/seg.pt,
                 sun: models/imported/sun/seg.pt}

bootstrap:
  steps: 200000         # vid2depth's train_steps (SfMLearner's max_steps)
  batch_size: 4         # vid2depth's batch_size
  lr: 0.0002            # vid2depth's learning_rate, though it drifts the stand-ins' depth (params.yaml: 5e-5)
  pose_lr: 0.0002       # vid2depth: one Adam rate for all networks
  pose_warmup_steps: 0  # vid2depth and the paper train all three networks from the first step
  scale_max: 1.15       # vid2depth's reader.py: random scale in [1, 1.15], crop back
  flip: 0.0             # the paper's augmentation is scaling and cropping only (vid2depth: no flip)
  lr_drop_at: 1.0       # vid2depth: a constant rate
  batchnorm: batch      # the public AdapNet++ training graph: the batch's statistics
  checkpoint_every: 5000  # SfMLearner's save_latest_freq
  log_every: 100        # vid2depth's summary_freq
  workers: 8

selfsup:               # "hyperparameters were set same as in the bootstrapped" training (paper §IV-E)
  steps: 200000
  batch_size: 4
  lr: 0.0002
  pose_lr: 0.0002
  scale_max: 1.15
  flip: 0.0
  lr_drop_at: 1.0
  checkpoint_every: 5000
  log_every: 100
  workers: 8

weights:                # paper §III-D, sn2sn's set; experiments.<exp>.weights: the other three
  photometric: 1.0
  ssim: 0.15
  semantic_consistency: 0.8
  smoothness: 0.025
  outlier: 0.08
  depth_prior: 0.08
  semantic_prior: 1.5

experiments:
  sn2sn: {supervised: sn, video: sn, test: sn, weights: {}, bootstrap: {}, selfsup: {steps: 200000},
          ablation: true}
  sun2sn: {supervised: sun, video: sn, test: sn, weights: {smoothness: 0.01, outlier: 0.07, depth_prior: 0.03},
           bootstrap: {batchnorm: batch}, selfsup: {}, ablation: false}
  cs2cs: {supervised: cs, video: cs, test: cs, weights: {smoothness: 0.07}, bootstrap: {}, selfsup: {}, ablation: false}
  cs2k: {supervised: cs416, video: k, test: k, weights: {smoothness: 0.01, outlier: 0.07, depth_prior: 0.03},
         bootstrap: {pose_warmup_steps: 0}, selfsup: {}, ablation: true}

evaluate:
  outdoor_depth: {min: 0.001, max: 80.0}   # SfMLearner's kitti_eval/eval_depth.py
  indoor_depth: {min: 0.001, max: 10.0}    # ours: ScanNet's depth sensor reads up to 10 m
  ate_snippet: 5                           # SfMLearner's pose evaluation: 5-frame snippets
  figure_samples: 4                        # rows of the paper's Fig. 3 (ScanNet)
