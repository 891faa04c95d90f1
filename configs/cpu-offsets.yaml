# The offsets learned on a CPU: `calibpipe --config cpu-offsets train --all-stages` on the cpu-bench world
# (36 minutes on 2 cores, shared with another run for part of it); every range beats its no-correction error on all
# six axes.
# Two departures from cpu-bench, both from what was measured (docs/results.md): the first network is pretrained on
# offsets alone (no rotation), because with rotations in the perturbations the network explains every sideways image
# shift by the rotation about the vertical axis; that pretraining starts without the height y, because y, learned
# first from the ground plane, keeps the forward offset z from learning at all. And the decoder sees the LiDAR
# features beside the correlation (model.decoder_context: lidar), which is what let the first range keep the offsets
# once rotations came in.
# SCL is off to fit the budget (without b^3 an epoch is 420 samples instead of 1680).
# Keys not given here are cpu-bench's (its world of 600 frames and tiny's network). Measured figures:
# docs/results.md.
base: cpu-bench

stages:
  - {name: 100cm_10deg, max_translation_m: 1.0, max_rotation_deg: 10.0, epochs: 60}
  # The two narrower ranges fine-tune with a decaying LR; at a constant 1e-3 their validation errors swing by
  # several cm between epochs (docs/results.md).
  - {name: 50cm_5deg, max_translation_m: 0.5, max_rotation_deg: 5.0, epochs: 40, lr_milestones: [20, 30], lr_gamma: 0.3}
  - {name: 20cm_2deg, max_translation_m: 0.2, max_rotation_deg: 2.0, epochs: 40, lr_milestones: [20, 30], lr_gamma: 0.3}

model:
  decoder_context: lidar

scl:
  enabled: false

train:
  scl_batch_size: 4  # the default, not cpu-bench's 2: what `experiment scl` gives its SCL variants here
  lr_milestones: []  # a constant lr for the first range; the narrower ranges set their own
  lr_gamma: 0.5  # the default, not cpu-bench's 0.3 (no milestones here use it; kept so the cache keys stay)
  pretrain:  # offsets alone, up to 1.5 m per axis, no rotation; the first range starts from the second phase
    - {name: pretrain_xz, max_translation_m: 1.5, epochs: 60, translation_axes: [x, z]}
    # ^ without the height y, which learns first from the ground plane and keeps z from learning at all
    - {name: pretrain_xyz, max_translation_m: 1.5, epochs: 40}
