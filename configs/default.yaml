# The paper's setup: RELLIS-3D, 32-beam LiDAR, five stages, max-pooling, SCL on.
# These values are also the built-in defaults (tests/config/test_schema.py keeps the two equal);
# every field is documented in pipeline/config/schema.py (`calibpipe config show --doc` prints it).

# The synthetic RELLIS-3D world written by `calibpipe synth` (used when dataset.root is null).
synth:
  seed: 0
  sequences: 3
  frames: 200
  drives: 2
  drive_frames: 40
  lidar: both
  width: 1920
  height: 1200
  drive_lidar_layout: velodyne
  drive_image: jpeg
  drive_miscalibration_deg: 3.0
  drive_miscalibration_m: 0.15
  time_offset_ms: 12.0
  time_jitter_ms: 3.0
  recorder_delay_ms: 25.0

# The source dataset. The paper: RELLIS-3D, the 32-beam Velodyne Ultra Puck, official splits.
dataset:
  kind: rellis3d
  root: null
  lidar: vel
  sequences: []
  distortion: [-0.134313, -0.025905, 0.002181, 0.00084, 0.0]
  pair_tolerance_ms: 50.0

# Writing the chunked Zarr store.
ingest:
  jobs: 2
  on_error: fail
  split_seed: 0

# Network inputs: LCCNet's 256x512, max-pooling depth interpolation (the paper's MP).
precompute:
  input_height: 256
  input_width: 512
  interpolation: maxpool
  subsample_rate: 1
  subsample_mode: point
  max_depth_m: 80.0
  cull_margin_deg: 5.0
  eval_seed: 1

# One network per miscalibration range, widest first, chained at inference (paper, LCCNet).
# Epochs as LCCNet: 120 for the first stage, 50 for the others. A stage may also give translation_axes
# (default [x, y, z]: the camera axes whose offsets are sampled; the others stay 0) and its own lr_milestones
# and lr_gamma (default null: train's).
stages:
- name: 150cm_20deg
  max_translation_m: 1.5
  max_rotation_deg: 20.0
  epochs: 120
- name: 100cm_10deg
  max_translation_m: 1.0
  max_rotation_deg: 10.0
  epochs: 50
- name: 50cm_5deg
  max_translation_m: 0.5
  max_rotation_deg: 5.0
  epochs: 50
- name: 20cm_2deg
  max_translation_m: 0.2
  max_rotation_deg: 2.0
  epochs: 50
- name: 10cm_1deg
  max_translation_m: 0.1
  max_rotation_deg: 1.0
  epochs: 50

# LCCNet backbone at full width, correlation radius 4 (81 channels).
model:
  width_multiplier: 1.0
  max_displacement: 4
  feature_stride: 32
  rgb_weights: null
  dropout: 0.0

# Supervised contrastive learning with the b^3 batch composition (the paper's SCL).
scl:
  enabled: true
  temperature: 0.07
  weight_rotation: 0.1
  weight_translation: 0.1
  feature_layer: branch

# Optimisation as LCCNet where the paper is silent: Adam 3e-4, wd 5e-6, batch 120, ColorJitter 0.1,
# loss (1-0.5)*(2*L_t + 1*L_r) + 0.5*L_pc. (LCCNet builds a MultiStepLR but never steps it; calibpipe steps it.)
train:
  batch_size: 120
  scl_batch_size: 4
  lr: 0.0003
  weight_decay: 5.0e-06
  lr_milestones: [20, 50, 70]
  lr_gamma: 0.5
  weight_translation: 2.0
  weight_rotation: 1.0
  weight_point_cloud: 0.5
  color_jitter: 0.1
  init_from_previous: true
  init_weights: null
  # Offsets-only networks trained before the first range, e.g.
  # [{name: pretrain_xz, max_translation_m: 1.5, epochs: 60, translation_axes: [x, z]}]; none in the paper.
  pretrain: []
  seed: 0
  threads: 0
  device: auto
  mixed_precision: false

# Metrics on the fixed test perturbations.
evaluate:
  batch_size: 16
  min_points: 10

# Batch calibration of logged MCAP drives (calibpipe calibrate).
calibrate:
  pair_tolerance_ms: 25.0
  max_frames: 100
  min_frames: 5
  min_points_in_view: 200
  batch_size: 16
  outlier_sigmas: 3.0
  min_score_gain: 0.0
  min_score_t: 3.0
  min_axis_gain: 0.1
  start_stage: null  # e.g. 20cm_2deg when the initial guess is known to be within that range
  jobs: 1
  backend: loky
  threads: 0
  device: auto
