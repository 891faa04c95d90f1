# CPU-sized variant of the paper's setup: a small synthetic world, small images, a thin network and
# few iterations, so `make demo` runs the whole pipeline in a few minutes on 2 cores.
# Keys not given here keep the defaults of configs/default.yaml.

synth:
  sequences: 3
  frames: 40
  drives: 2
  drive_frames: 12
  lidar: both
  width: 384
  height: 240

precompute:
  input_height: 96
  input_width: 160

stages:
  - {name: 50cm_5deg, max_translation_m: 0.5, max_rotation_deg: 5.0, epochs: 3}
  - {name: 20cm_2deg, max_translation_m: 0.2, max_rotation_deg: 2.0, epochs: 3}

model:
  width_multiplier: 0.25
  feature_stride: 16
  head: identity  # outputs scaled to the range from no correction (docs/results.md, 2026-12-18: chain 2.60 -> 2.15 deg)

train:
  batch_size: 16
  scl_batch_size: 2
  lr_milestones: []
  optimizer: adamw  # with the cosine schedule and warm-up: chain 23.00 cm / 1.98 deg against 23.97 / 2.15 (results.md)
  schedule: cosine
  warmup_steps: 10
  threads: 1  # torch's OpenMP threads slow down many-fold when the 2 cores are shared
  device: cpu
