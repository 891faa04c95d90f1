# The paper's setup (configs/default.yaml: RELLIS-3D, LCCNet's 256x512 input and full-width network, five ranges,
# max-pooling, SCL with b = 4) with the issue-17 changes that helped on the CPU budgets (docs/results.md), for a
# GPU: `calibpipe --config gpu --set dataset.root=/data/Rellis-3D train --all-stages`.
# Not run on a GPU by this project yet (no GPU was lent); the figures behind each line are CPU ones: the head and the
# schedule were measured one at a time on tiny; the SCL groups are tiny's, not measured alone. Options not measured
# yet (scl.projection_dim, train.loss: range, precompute.depth_encoding: near) are left at the paper's values.
# Keys not given here are the default's; every deviation from the paper: docs/paper-deviations.md.

model:
  head: identity  # outputs scaled to the range, starting at no correction

train:
  scl_groups: 4  # 16 distinct pairs, rotations and translations per step (4 b^3 groups of 64 samples)
  optimizer: adamw
  schedule: cosine  # per step, per range
  warmup_steps: 500
  device: cuda
  mixed_precision: true
