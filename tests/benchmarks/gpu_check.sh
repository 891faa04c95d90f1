#!/usr/bin/env bash
# Check a GPU machine before a long training (docs/gpu.md): what torch sees, the training benchmark at the paper's
# size, then one range of configs/gpu.yaml trained for a few minutes, with its samples/s and validation error per
# epoch. Prints figures only; changes nothing outside WORKDIR.
#
#   tests/benchmarks/gpu_check.sh [RELLIS3D_ROOT] [MINUTES] [WORKDIR]
#
# RELLIS3D_ROOT: a RELLIS-3D tree (docs/stages.md); without one (or with "synthetic") a small synthetic world is
# rendered first (40 sequences of 5 frames at 960x600: a few minutes on 16 cores). MINUTES (default 4) bounds the
# training; WORKDIR (default /tmp/calibpipe-gpu-check) holds the cache, so a second run reuses the data stages.
# DEVICE=cpu SEQUENCES=2 runs the same steps on a CPU (a check of the script itself: slow at this size).
set -euo pipefail
device=${DEVICE:-cuda}
sequences=${SEQUENCES:-40}

root=${1:-synthetic}
minutes=${2:-4}
workdir=${3:-/tmp/calibpipe-gpu-check}
python=${PYTHON:-.venv/bin/python}
calibpipe=(${python} -m pipeline -q --config gpu --workdir "${workdir}" --set "train.device=${device}")
if [[ "${root}" == synthetic ]]; then
  calibpipe+=(--set "synth.sequences=${sequences}" --set synth.frames=5 --set synth.drives=0 --set synth.width=960
              --set synth.height=600 --set synth.compact_sequences=true --set synth.split=sequences)
else
  calibpipe+=(--set "dataset.root=${root}")
fi
# the paper's widest range, its epochs many more than fit: the timeout ends it (the checkpoint keeps what was done)
calibpipe+=(--set "stages=[{name: 150cm_20deg, max_translation_m: 1.5, max_rotation_deg: 20.0, epochs: 1000}]")

echo "== device"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || echo "nvidia-smi: not found"
${python} -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda, 'available',
torch.cuda.is_available(), torch.cuda.get_device_name(0) if torch.cuda.is_available() else '')"

echo "== training benchmark at the paper's size (256x512, full width, b = 4: 64 inputs a step)"
steps=$([[ "${device}" == cuda ]] && echo 30 || echo 2)
${python} tests/benchmarks/bench_training.py --device "${device}" --sizes default --steps "${steps}"
[[ "${device}" == cuda ]] && ${python} tests/benchmarks/bench_training.py --device cuda --sizes default --steps 30 \
  --mixed-precision

echo "== data stages (${root})"
start=$(date +%s)
"${calibpipe[@]}" precompute
echo "data stages: $(( $(date +%s) - start )) s"

echo "== one range (150cm_20deg) of configs/gpu.yaml for ${minutes} minutes"
start=$(date +%s)
timeout --signal=INT "${minutes}m" "${calibpipe[@]}" train --all-stages || true
echo "training: $(( $(date +%s) - start )) s"
${python} - "${workdir}" <<'EOF'
import json, sys
from pathlib import Path

found = sorted(Path(sys.argv[1], "train").glob("*/metrics.jsonl"), key=lambda p: p.stat().st_mtime)
if not found:
    sys.exit("no epoch finished: give it more minutes")
for line in found[-1].read_text().splitlines():
    r = json.loads(line)
    print(f"epoch {r['epoch']:3d}: {r['seconds']:7.1f} s, {r.get('samples', 0):7d} inputs, "
          f"{r.get('samples_per_s', 0):7.1f} samples/s, val x/y/z {r['val_x_cm']:.1f}/{r['val_y_cm']:.1f}/"
          f"{r['val_z_cm']:.1f} cm, roll/pitch/yaw {r['val_roll_deg']:.2f}/{r['val_pitch_deg']:.2f}/"
          f"{r['val_yaw_deg']:.2f} deg")
EOF
