# Learning on a CPU budget (issue 17, target T1): one range at 50 cm / 5 deg, trained from scratch in at most 10
# minutes and 40,000 samples on 2 cores, scored on the test frames of 90 sequences never trained on.
# `calibpipe --config cpu-learn train --all-stages && calibpipe --config cpu-learn evaluate`.
# The world: 600 short sequences of 5 frames, each its own scene, with bushes, trees, rocks and poles at the road's
# edge (synth.near_objects), split by sequence; RELLIS-3D's camera at 320x200 (max-pooled to the 160x256 input).
# Keys not given here are tiny's (its network size). Measured figures: docs/results.md.
base: tiny

synth:
  sequences: 600  # 3000 frames: 2100 train, 450 val, 450 test
  frames: 5
  drives: 0
  lidar: both  # a Velodyne-only world is paired by index at ingest (a known bug): render both, ingest vel
  width: 320
  height: 200
  near_objects: 80
  compact_sequences: true
  split: sequences

dataset:
  lidar: vel  # the paper's 32-beam Ultra Puck

precompute:
  input_height: 160  # 96x160 learned no forward offset z at all; 160x256 brought it to half (results.md)
  input_width: 256
  depth_encoding: near

stages:
  - {name: 50cm_5deg, max_translation_m: 0.5, max_rotation_deg: 5.0, epochs: 12}  # 25,200 samples, 8-10 min here

model:
  feature_stride: 16  # stride 8 was no better (results.md)
  decoder_context: lidar

scl:
  enabled: false

train:
  batch_size: 16
  lr: 1.0e-3
  warmup_steps: 100
  loss: range
  threads: 2  # on an idle machine 2 threads beat 1 with the rendering overlapped (results.md)
  overlap_rendering: false
