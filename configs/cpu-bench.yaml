# A learning benchmark for a CPU: `calibpipe --config cpu-bench train --all-stages` took 49 minutes on 2 cores
# (train.threads 1; other trainings shared the cores for part of it), the paper's chain of ranges 100 cm / 10 deg ->
# 50 cm / 5 deg -> 20 cm / 2 deg on a synthetic world five times the tiny one, at the tiny network size.
# `calibpipe --config cpu-bench experiment scl` adds the SCL-off variants (about 15 minutes each: without the b^3
# composition an epoch holds 4x fewer samples).
# Keys not given here are tiny's (its images, network input and network size). Measured figures: docs/results.md.
base: tiny

synth:  # tiny's world before issue 17 (the figures in results.md are of this one; cpu-learn has the new world)
  sequences: 10  # 600 frames: 420 train, 90 val, 90 test
  frames: 60
  width: 384
  height: 240
  near_objects: 0
  compact_sequences: false
  split: frames

precompute:
  depth_encoding: linear  # tiny's near encoding is not measured on this benchmark yet

stages:
  - {name: 100cm_10deg, max_translation_m: 1.0, max_rotation_deg: 10.0, epochs: 30}
  - {name: 50cm_5deg, max_translation_m: 0.5, max_rotation_deg: 5.0, epochs: 30}
  - {name: 20cm_2deg, max_translation_m: 0.2, max_rotation_deg: 2.0, epochs: 30}

model:
  head: lccnet  # tiny's identity head is not measured on this benchmark yet; its figures are LCCNet's head
  feature_stride: 16  # as are tiny's stride 8 and LiDAR decoder context
  decoder_context: none

train:
  optimizer: adam  # tiny's AdamW, cosine and warm-up are not measured on this benchmark yet: LCCNet's schedule
  schedule: milestones
  warmup_steps: 0
  scl_groups: 1  # and tiny's groups, range loss and overlapped rendering
  loss: lccnet
  overlap_rendering: false
  lr: 1.0e-3
  lr_milestones: [20]
  lr_gamma: 0.3
