# Limits the nightly workflow checks with `calibpipe --config configs/tiny.yaml check-regression workflows/regression.yaml`.
# Each check reads a JSON file of a cached stage; see pipeline/workflow/regression.py for the format.
# These are blow-up guards for the tiny config (its no-correction baseline is about 23 cm / 2.5 deg), not accuracy
# targets: the tiny training does not yet beat the baseline (see docs/results.md). Tighten them when it does.
checks:
  - {stage: evaluate, file: metrics.json, metric: chain.after_20cm_2deg.mean_translation_cm, max: 60.0}
  - {stage: evaluate, file: metrics.json, metric: chain.after_20cm_2deg.mean_rotation_deg, max: 5.0}
  - {stage: evaluate, file: metrics.json, metric: chain.baseline.mean_translation_cm, min: 10.0}
  - {stage: calibrate, file: metrics.json, metric: final_mean_translation_cm, max: 60.0}
  - {stage: calibrate, file: metrics.json, metric: final_mean_rotation_deg, max: 5.0}
