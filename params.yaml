# bss parameters: the embedded default (synthetic stand-ins, small networks, 2 CPU cores; its time: reports/timings.md).
# Every stage declares in dvc.yaml exactly the keys below that it reads. profiles/paper.yaml holds the
# paper-scale profile for a GPU user with the real datasets; profiles/tiny.yaml the tests' profile.

seed: 0            # global seed: network initialisation, data order, augmentation
device: auto       # auto = CUDA when present, else CPU
precision: auto    # training steps: auto = bf16 autocast on a CUDA GPU with native bf16, else fp32; fp32 | bf16
reproducible: true # CPU: pin torch's kernels to AVX2 and the threads to the cores, so that a seed trains to the
                   # same bits on every AVX2 CPU however busy (docs/training.md, "What is the same on every CPU")
launch: python     # the training stages' launcher (dvc.yaml): python, one process; on a machine with N GPUs
                   # torchrun --standalone --nproc_per_node=gpu trains each stage on all of them (docs/gpu.md)

datasets:          # cs, k, sn, sun; experiments name them
  # source: synthetic (a rendered stand-in world of the same name) or a real adapter:
  #   kitti_raw | cityscapes | scannet | sunrgbd, reading `root` (null for synthetic; see README, "Real datasets").
  # height, width: the images the networks see, in pixels (multiples of 32: the networks downsample 32x).
  # seed: the synthetic world's seed (real sources do not use it).
  # splits: number of items per split (labeled frames, 3-frame snippets, test frames, odometry frames;
  #   probe: 3-frame snippets WITH depth and labels for the semantic-consistency diagnostic, never trained on).
  # source none: the dataset is not available; its stages, and those of every experiment that needs it, write
  #   "not run" placeholders, and tabulate marks those rows "not run".
  # options: source-specific settings, checked by the source (profiles/paper.yaml shows the real adapters').
  #   synthetic: snippet_skip (cs, k: video frames between snippet frames, default 1; k is 10 Hz, cs 17 Hz),
  #   frame_skip (sn, sun: 30 fps frames between snippet frames, default 10); both apply to snippets and probe;
  #   camera (default false: a perfect camera): true sends every frame through the world's camera (auto-exposure,
  #   white balance, noise, motion blur, vignetting, flare, bloom: bss.data.synthetic.camera, docs/worlds.md);
  #   with a probe split, prepare also writes probe_clean, its snippets through a perfect camera.
  # storage: how the prepared shards hold images, labels and depth: raw (gzip arrays: on these 64x128 frames
  #   faster to read than a decode), png (PNG images and labels, byte-shuffled float32 depth: lossless), jpeg
  #   (JPEG q95 images, PNG labels, float16 depth: a sixth of raw's bytes; the paper profile's choice,
  #   reports/scale.md). bss.data.snippets has the measurements.
  cs:              # Cityscapes stand-in: city streets along KITTI's urban drives at 17 Hz, 11 classes, busy
    source: synthetic
    root: null
    height: 64
    width: 128
    seed: 11
    splits: {train: 320, snippets: 320, test: 64, probe: 32}
    options: {snippet_skip: 2, camera: true}  # every other 17 Hz frame, as vid2depth's Cityscapes snippets (~0.9 m apart)
    storage: raw
  k:               # KITTI stand-in: rural roads along KITTI's drives 00-10 at 10 Hz, same 11 classes, another look
    source: synthetic
    root: null
    height: 64
    width: 192
    seed: 12
    # odom_09, odom_10: every frame of KITTI's sequences 09 and 10, as Table IV (the paper) evaluates them
    # snippets: 1600 distinct ones: against 320 at the same steps, the bootstrapped pose verdicts hold with 1/5 of
    # the spread over seeds (docs/training.md, "What the pose net learns")
    splits: {snippets: 1600, test: 64, odom_09: 1591, odom_10: 1201, probe: 32}
    options: {camera: true}
    storage: raw
  sn:              # ScanNet stand-in: indoor rooms, 20 classes, hand-held camera
    source: synthetic
    root: null
    height: 64
    width: 128
    seed: 13
    splits: {train: 320, snippets: 320, test: 64, probe: 32}
    options: {camera: true}
    storage: raw
  sun:             # SUN RGB-D stand-in: indoor rooms in another style, 37 classes (19 shared with sn)
    source: synthetic
    root: null
    height: 64
    width: 128
    seed: 14
    splits: {train: 320, test: 64}
    options: {camera: true}
    storage: raw

models:            # width: channel multiplier, 1.0 is the published architecture (README lists parameter counts)
  # init: a torchvision-format ResNet-50 to start from (DispNet: its first conv): a local .pth, `torchvision`
  # (its ImageNet weights, downloaded once into torch.hub's cache), or null (the default: from scratch, no download).
  dispnet: {width: 0.25, init: null}
  # output_scale: factor on the pose net's raw outputs. SfMLearner's 0.01 (profiles/paper.yaml) suits its long
  # schedule; this short one must reach metric motion (~1 m per frame outdoors) early in the pose warm-up.
  posenet: {width: 0.25, output_scale: 5.0}
  # dropout: drop probability on AdapNet++'s res5c residual branch in stage 1 (stage 2 turns it off, paper §III-C);
  # init: as dispnet's, for AdapNet++'s whole ResNet-50 backbone (needs width 1.0). variant: torchvision (the
  # topology a torchvision ResNet-50 maps onto) or public (DeepSceneSeg/AdapNet-pp's own, onto which its TensorFlow
  # checkpoints map; width 1.0 only).
  adapnet: {width: 0.125, dropout: 0.5, init: null, variant: torchvision}

supervise:         # stage 1: depth (L1 on inverse depth) + segmentation (cross-entropy), labeled frames
  steps: 600            # optimiser steps
  batch_size: 8         # items per step, over all processes
  lr: 0.001             # Adam's learning rate
  scale_max: 1.15       # random scale-and-crop augmentation: zoom in [1, scale_max], crop back
  checkpoint_every: 200 # steps between resumable checkpoints
  log_every: 10         # steps between logged losses
  # DataLoader processes. 0 on 2 cores: loading takes ~2.5 ms per item, while a worker would take a core
  # from the training step (measured: 1 thread 0.54 s, 2 threads 0.32 s per bootstrapped step).
  workers: 0
  # segmentation: per dataset, train (stage 1 trains AdapNet++) or an AdapNet++ checkpoint inside
  # models/imported/<ds>/ (e.g. a public one, bss.nets.import_adapnet) that stage 1 takes as given, training depth alone.
  segmentation: {cs: train, sn: train, sun: train}

bootstrap:         # stage 2: the student fine-tunes the supervised nets beside a fresh ego-motion net
  steps: 300
  batch_size: 4
  lr: 0.00005      # depth and segmentation: vid2depth's 2e-4 (from scratch) drifted the student's depth more
  # The fresh pose net: its own Adam rate, and first alone against the frozen teacher's depth (mask at 1), so
  # that it reaches metric motion before the student's depth depends on it (docs/training.md, "Stage 2").
  # pose_lr: at 1e-3 half of the last conv's units died within 300 steps even from He initialisation, at 2e-4
  # the pose net read turns more slowly (cs2k, one seed; docs/training.md, "What the pose net learns").
  pose_lr: 0.0005        # the pose net's own Adam rate
  # pose_warmup_steps: the pose net alone learns its snippets' motion, cheaply (docs/training.md, "Schedules"):
  # 600 here; cs2k, whose Table IV verdicts need it, sets 1500 below.
  pose_warmup_steps: 600 # steps of pose net alone before all three train
  scale_max: 1.15
  flip: 0.5        # probability of mirroring a snippet left-right (docs/training.md, "What the pose net learns")
  # lr_drop_at: from this fraction of each phase's steps (warm-up, joint) every rate is x0.1, monodepth2's step
  # schedule; 1 = never. At 0.75 (cs2k, seeds 0-2) only the bootstrapped direction gain held, and the bootstrapped
  # ATE 09 lost its lead on straight ahead (docs/training.md, "What the pose net learns").
  lr_drop_at: 1.0
  # batchnorm: the student's AdapNet++ BatchNorm. frozen: the supervised running statistics (the student starts
  # equal to its teacher); batch: the paper's (AdapNet++'s training graph: the batch's statistics, running
  # averages at momentum 0.01 = TF's decay 0.99 for evaluation); reestimate: teacher and student take the video's
  # statistics (AdaBN over 200 snippets) before the joint phase, then frozen. Per experiment below (docs/training.md).
  batchnorm: frozen
  checkpoint_every: 200
  log_every: 10
  workers: 0

selfsup:           # the Table III ablation: depth and ego-motion from scratch, on the bootstrapped run's snippets
  steps: 600       # twice the bootstrapped joint phase; set by the graph's time budget (docs/training.md, "Schedules")
  batch_size: 4
  lr: 0.0002       # depth from scratch: far above the student's 5e-5 (docs/training.md: 1e-3 was worse)
  pose_lr: 0.0005  # the pose net's own Adam rate, as the bootstrapped run's
  scale_max: 1.15
  flip: 0.5        # probability of mirroring a snippet left-right, as the bootstrapped run's
  lr_drop_at: 1.0  # fraction of the steps from which every rate is x0.1 (1 = never), as the bootstrapped run's
  checkpoint_every: 200
  log_every: 10
  workers: 0

# Loss weights (paper §III-D), named after the losses. These are the defaults every experiment inherits;
# experiments.<exp>.weights holds only what that experiment changes. All losses are means over pixels.
weights:
  photometric: 1.0            # L_pho (eq. 2): outlier-weighted L1 between target and warped source
  ssim: 0.15                  # L_SSIM (eq. 3): outlier-weighted 1 - SSIM between target and warped source
  semantic_consistency: 0.8   # L_sc (eq. 4): L1 between target and warped source segmentation
  smoothness: 0.025           # L_sm (eq. 5): edge-aware smoothness of the mean-normalised inverse depth,
                              # at the paper's width; training scales it by W / W_paper (docs/training.md, Scales)
  outlier: 0.08               # L_om (eq. 6): -log of the outlier mask, pulling it towards all-inliers
  depth_prior: 0.08           # L_D (eq. 7): L1 from the frozen stage-1 inverse depth (the teacher)
  semantic_prior: 1.5         # L_S (eq. 8): L1 from the frozen stage-1 segmentation (the teacher)

experiments:       # supervised data -> self-supervised data (cs2k: Cityscapes -> KITTI), tested on `test`
  # supervised: the labeled dataset of stage 1 (and of the teacher); video: the dataset of the unlabeled
  # snippets of stage 2; test: the dataset whose test split is evaluated; weights, bootstrap, selfsup: only the
  # keys this experiment changes (the rest come from `weights`, `bootstrap` and `selfsup` above).
  sn2sn:
    supervised: sn
    video: sn
    test: sn
    weights: {}
    bootstrap: {}
    selfsup: {steps: 300}  # sn's ablation is reported, not a target: the graph's time budget (docs/training.md)
    ablation: true  # Table III: selfsup_sn beside it
  sun2sn:
    supervised: sun
    video: sn
    test: sn
    weights: {smoothness: 0.01, outlier: 0.07, depth_prior: 0.03}
    bootstrap: {batchnorm: batch}  # the target world's statistics: +2.6 mIoU on seed 0 (docs/training.md)
    selfsup: {}
    ablation: false
  cs2cs:
    supervised: cs
    video: cs
    test: cs
    weights: {smoothness: 0.07}
    bootstrap: {batchnorm: reestimate}  # the cs snippets' statistics: +1.04 mIoU on seed 0 (docs/training.md)
    selfsup: {}
    ablation: false
  cs2k:
    supervised: cs
    video: k
    test: k
    weights: {smoothness: 0.01, outlier: 0.07, depth_prior: 0.03}
    bootstrap: {pose_warmup_steps: 1500}  # Table IV's pose verdicts need the long warm-up (docs/training.md)
    selfsup: {}
    ablation: true  # Table III: selfsup_k beside it

evaluate:          # the evaluation stages' settings
  outdoor_depth: {min: 0.001, max: 80.0}   # min..max in metres outdoors: the Eigen protocol's caps (KITTI, Cityscapes)
  indoor_depth: {min: 0.001, max: 10.0}    # min..max in metres indoors: ScanNet's sensor range is up to 10 m
  ate_snippet: 5                           # SfMLearner's 5-frame snippets for ATE
  figure_samples: 4                        # rows of the qualitative figures
