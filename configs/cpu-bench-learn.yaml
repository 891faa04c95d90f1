# The cpu-bench world (600 synthetic frames, the chain 100 cm / 10 deg -> 50 cm / 5 deg -> 20 cm / 2 deg) trained with
# issue 17's recipe, the one `tiny` and `cpu-learn` take: the identity head, AdamW with a cosine schedule and warm-up,
# the range loss, 8 b^3 groups a step, the near depth encoding and the LiDAR decoder context. cpu-bench keeps LCCNet's
# recipe, so `calibpipe --config cpu-bench experiment chain` and `--config cpu-bench-learn experiment chain` compare
# the two recipes on the same world. Measured figures: docs/results.md.
base: cpu-bench

precompute:
  depth_encoding: near  # max-pooling keeps the nearest point of a window

stages:  # about 11 minutes of training for the chain on one core of the 2-core machine (docs/results.md)
  - {name: 100cm_10deg, max_translation_m: 1.0, max_rotation_deg: 10.0, epochs: 12}
  - {name: 50cm_5deg, max_translation_m: 0.5, max_rotation_deg: 5.0, epochs: 12}
  - {name: 20cm_2deg, max_translation_m: 0.2, max_rotation_deg: 2.0, epochs: 8}

model:
  head: identity  # outputs scaled to the range from no correction
  decoder_context: lidar

train:
  optimizer: adamw
  schedule: cosine
  warmup_steps: 20
  scl_groups: 8  # 16 distinct pairs, rotations and translations per step
  loss: range
  lr_milestones: []
  threads: 1  # two experiments share the 2 cores
