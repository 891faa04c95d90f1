# CPU-sized variant of the paper's setup: a small synthetic world, small images, a thin network and a few thousand
# samples per range, so `make demo` runs the whole pipeline in a few minutes on 2 cores.
# The world and the recipe are cpu-learn's (configs/cpu-learn.yaml, measured in docs/results.md), cut to the demo's
# budget, with SCL on: 100 short sequences of 5 frames, each its own scene, with bushes, trees, rocks and poles at the
# road's edge, split by sequence (the 75 test frames come from 15 sequences never trained on).
# Keys not given here keep the defaults of configs/default.yaml.

synth:
  sequences: 100  # 500 frames: 350 train, 75 val, 75 test
  frames: 5
  drives: 2
  drive_frames: 12
  drive_frame_spacing_m: 6  # distinct views, as the README asks of a drive (12 consecutive scans are one view)
  lidar: both  # a Velodyne-only world is paired by index at ingest (a known bug): render both, ingest vel
  width: 320
  height: 200
  near_objects: 80  # objects at the road's edge, seen at 3-15 m by the narrow camera
  compact_sequences: true  # a 5-frame sequence renders a 5-frame scene
  split: sequences

precompute:
  input_height: 96
  input_width: 160
  depth_encoding: near  # max-pooling keeps the nearest point of a window

stages:
  - {name: 50cm_5deg, max_translation_m: 0.5, max_rotation_deg: 5.0, epochs: 16}
  - {name: 20cm_2deg, max_translation_m: 0.2, max_rotation_deg: 2.0, epochs: 5}

model:
  width_multiplier: 0.25
  feature_stride: 16  # stride 8 was no better at 40,000 samples and slower (docs/results.md, cpu-learn)
  decoder_context: lidar
  head: identity  # outputs scaled to the range from no correction (docs/results.md, 2026-12-18: chain 2.60 -> 2.15 deg)

scl:
  enabled: true

train:
  batch_size: 16
  scl_batch_size: 2
  scl_groups: 8  # 16 distinct pairs, rotations and translations per step
  lr: 1.0e-3
  lr_milestones: []
  optimizer: adamw  # with the cosine schedule and warm-up: chain 23.00 cm / 1.98 deg against 23.97 / 2.15 (results.md)
  schedule: cosine
  warmup_steps: 20
  loss: range
  threads: 0  # torch's default, one per core: 8.7 s an epoch here against 13 s at 1 thread (docs/results.md)
  overlap_rendering: false  # with every core training, a render thread competes with torch's own
  device: cpu
