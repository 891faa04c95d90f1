# The MPSCL paper's result tables, transcribed once from its LaTeX source (paper/mpscl-paper.tex) and printed beside
# ours by `calibpipe experiment NAME`. The paper's figures are on RELLIS-3D's official split (7800 training, 3343
# test samples), 32-channel Velodyne unless a row says otherwise, at the paper's network input (LCCNet's 256x512).
#
# One entry per experiment with a paper table (the key is its name; the table's number is the experiment's `table`
# in pipeline/workflow/experiments.py): `title`, `setup` and `rows`; each row gives what the paper prints, in the
# paper's units:
#   row:            the paper's label for the method or setting
#   range:          [translation cm, rotation deg] of a single-stage row (Tables 3 and 4); absent for a chain
#   rate:           the subsampling rate (Table 6)
#   x, y, z:        mean absolute translation error per axis (cm); roll, pitch, yaw (deg)
#   mean_cm:        (x + y + z) / 3; mean_deg: (roll + pitch + yaw) / 3
# A figure the paper does not print is left out (Tables 3, 4 and 6 print only the two averages).

channels:
  title: "Quantified performance degradation on low-resolution (32-channel) LiDAR"
  setup: "multi-stage LCCNet (five ranges from 150 cm / 20 deg), trained and tested on each LiDAR"
  rows:
    - {row: "64", x: 0.66, y: 0.71, z: 0.25, roll: 0.12, pitch: 0.14, yaw: 0.09}
    - {row: "32", x: 2.6, y: 2.6, z: 2.78, roll: 0.22, pitch: 0.16, yaw: 0.27}

interpolation:
  title: "Comparison against various image interpolation methods"
  setup: "single-stage LCCNet at 150 cm / 20 deg, SCL off"
  rows:
    - {row: original, range: [150, 20], mean_cm: 54.13, mean_deg: 1.02}
    - {row: linear, range: [150, 20], mean_cm: 71.78, mean_deg: 3.95}
    - {row: average pooling, range: [150, 20], mean_cm: 43.00, mean_deg: 4.00}
    - {row: max pooling, range: [150, 20], mean_cm: 40.84, mean_deg: 3.34}
    - {row: nearest neighbour, range: [150, 20], mean_cm: 57.99, mean_deg: 4.23}

scl:
  title: "Calibration performance comparison at different miscalibration ranges"
  setup: "single-stage models, each on its own range"
  rows:
    - {row: original, range: [150, 20], mean_cm: 54.12, mean_deg: 1.02}
    - {row: MP, range: [150, 20], mean_cm: 40.84, mean_deg: 3.34}
    - {row: MPSCL, range: [150, 20], mean_cm: 26.86, mean_deg: 2.61}
    - {row: original, range: [100, 10], mean_cm: 17.13, mean_deg: 0.64}
    - {row: MP, range: [100, 10], mean_cm: 11.82, mean_deg: 0.91}
    - {row: MPSCL, range: [100, 10], mean_cm: 9.52, mean_deg: 0.61}
    - {row: original, range: [50, 5], mean_cm: 8.78, mean_deg: 0.50}
    - {row: MP, range: [50, 5], mean_cm: 5.08, mean_deg: 0.36}
    - {row: MPSCL, range: [50, 5], mean_cm: 3.17, mean_deg: 0.25}
    - {row: original, range: [20, 2], mean_cm: 4.05, mean_deg: 0.41}
    - {row: MP, range: [20, 2], mean_cm: 3.17, mean_deg: 0.23}
    - {row: MPSCL, range: [20, 2], mean_cm: 1.75, mean_deg: 0.18}
    - {row: original, range: [10, 1], mean_cm: 2.11, mean_deg: 0.21}
    - {row: MP, range: [10, 1], mean_cm: 0.98, mean_deg: 0.17}
    - {row: MPSCL, range: [10, 1], mean_cm: 0.84, mean_deg: 0.12}

chain:
  title: "The performance evaluation of MPSCL against reference methods"
  setup: "five-range chain tested at 150 cm / 20 deg (CalibDNN at 20 cm / 10 deg, as in its own paper)"
  rows:
    - {row: RegNet, x: 58.70, y: 32.30, z: 50.73, mean_cm: 47.24, roll: 4.00, pitch: 8.23, yaw: 5.42, mean_deg: 5.88}
    - {row: CalibDNN, x: 10.43, y: 14.59, z: 10.77, mean_cm: 11.93, roll: 1.11, pitch: 4.15, yaw: 2.05, mean_deg: 2.44}
    - {row: LCCNet, x: 2.60, y: 2.60, z: 2.78, mean_cm: 2.66, roll: 0.22, pitch: 0.16, yaw: 0.27, mean_deg: 0.21}
    - {row: MPSCL, x: 0.23, y: 0.45, z: 0.30, mean_cm: 0.33, roll: 0.14, pitch: 0.13, yaw: 0.17, mean_deg: 0.15}

subsample:
  title: "Performance evaluation on subsampled point clouds"
  setup: "the chain tested at 150 cm / 20 deg on uniformly subsampled point clouds"
  rows:
    - {row: RegNet, rate: 2, mean_cm: 49.71, mean_deg: 5.96}
    - {row: RegNet, rate: 4, mean_cm: 54.19, mean_deg: 6.21}
    - {row: RegNet, rate: 8, mean_cm: 57.80, mean_deg: 6.76}
    - {row: CalibDNN, rate: 2, mean_cm: 11.45, mean_deg: 1.55}
    - {row: CalibDNN, rate: 4, mean_cm: 10.31, mean_deg: 1.73}
    - {row: CalibDNN, rate: 8, mean_cm: 8.40, mean_deg: 2.65}
    - {row: LCCNet, rate: 2, mean_cm: 4.23, mean_deg: 0.57}
    - {row: LCCNet, rate: 4, mean_cm: 22.73, mean_deg: 0.51}
    - {row: LCCNet, rate: 8, mean_cm: 39.45, mean_deg: 2.20}
    - {row: MPSCL, rate: 2, mean_cm: 1.21, mean_deg: 0.04}
    - {row: MPSCL, rate: 4, mean_cm: 2.65, mean_deg: 1.91}
    - {row: MPSCL, rate: 8, mean_cm: 4.28, mean_deg: 1.24}
