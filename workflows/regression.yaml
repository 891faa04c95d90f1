# Limits the nightly workflow checks with `calibpipe --config configs/tiny.yaml check-regression workflows/regression.yaml`.
# Each check reads a JSON file of a cached stage; see pipeline/workflow/regression.py for the format.
# The chain's error per axis on the tiny test frames, relative to no correction of the same perturbations. Limits from
# three training seeds (docs/results.md, 2026-12-18, "the demo"): the largest of the three ratios plus twice their
# spread (at least 0.05). Height y and the three angles are learned (y 0.41-0.50, roll 0.33-0.39, yaw 0.42-0.46), so
# their limits catch a real regression; x, z and pitch are not learned by the demo's budget (0.91-1.03) and their
# limits only catch a blow-up.
checks:
  - {stage: evaluate, file: metrics.json, metric: chain.after_20cm_2deg.translation_cm.x.mean,
     relative_to: chain.baseline.translation_cm.x.mean, max: 1.12}
  - {stage: evaluate, file: metrics.json, metric: chain.after_20cm_2deg.translation_cm.y.mean,
     relative_to: chain.baseline.translation_cm.y.mean, max: 0.68}
  - {stage: evaluate, file: metrics.json, metric: chain.after_20cm_2deg.translation_cm.z.mean,
     relative_to: chain.baseline.translation_cm.z.mean, max: 1.08}
  - {stage: evaluate, file: metrics.json, metric: chain.after_20cm_2deg.rotation_deg.roll.mean,
     relative_to: chain.baseline.rotation_deg.roll.mean, max: 0.50}
  - {stage: evaluate, file: metrics.json, metric: chain.after_20cm_2deg.rotation_deg.pitch.mean,
     relative_to: chain.baseline.rotation_deg.pitch.mean, max: 1.12}
  - {stage: evaluate, file: metrics.json, metric: chain.after_20cm_2deg.rotation_deg.yaw.mean,
     relative_to: chain.baseline.rotation_deg.yaw.mean, max: 0.55}
  - {stage: evaluate, file: metrics.json, metric: chain.baseline.mean_translation_cm, min: 10.0}
  - {stage: calibrate, file: metrics.json, metric: final_mean_translation_cm, max: 60.0}
  - {stage: calibrate, file: metrics.json, metric: final_mean_rotation_deg, max: 5.0}
