#!/usr/bin/env bash
# The GPU check, one script for a borrowed GPU (under 8 minutes on one H100-class card):
#   benchmarks/gpu_check.sh            # on the GPU; figures under gpu-check/
#   benchmarks/gpu_check.sh --tiny     # toy sizes on the CPU: proves the script runs (a unit test does this)
# Prints: doctor's device and render lines, `bench gpu` (device facts, the DrQ-v2 update at batch 256
# in fp32 / bf16 / compiled forms, replay sampling + shift on the device), and a 20k-frame drqv2
# cartpole_balance run at 84x84 with its wall time and frames per second.
set -euo pipefail
cd "$(dirname "$0")/.."
tiny=""; device=${DEVICE:-cuda}; out=${OUT:-gpu-check}; budget=20k
if [ "${1:-}" = --tiny ]; then tiny=--tiny; device=${DEVICE:-cpu}; budget=2k; fi
mkdir -p "$out"
t0=$(date +%s)
echo "== device"
python - "$device" <<'PY'
import sys, torch
d = sys.argv[1]
print(f"torch {torch.__version__}, cuda available: {torch.cuda.is_available()}, device {d}")
if d.startswith("cuda"):
    print(torch.cuda.get_device_name(d), f"{torch.cuda.get_device_properties(d).total_memory / 2**30:.0f} GiB")
PY
echo "== bench gpu"
variants=""; [ -n "$tiny" ] && variants="--variants fp32 bf16_autocast"  # compiling on a CPU takes minutes
python -m benchmarks.gpu --device "$device" $tiny $variants | tee "$out/bench_gpu.json"
echo "== drqv2 cartpole_balance, $budget frames at 84x84 (paper tier settings, seed 0)"
run=(python -m replicate drqv2 --tier paper --tasks cartpole_balance --seeds 0 --budget "$budget" --device "$device"
     --out "$out/runs" --quiet)
if [ -n "$tiny" ]; then
  "${run[@]}" --dry-run  # the plan only: a real run at 84x84 takes too long on a CPU
else
  start=$(date +%s)
  timeout 330 "${run[@]}" || echo "drqv2 run: exit $? (124: stopped at 330 s)"
  secs=$(( $(date +%s) - start ))
  echo "drqv2 run: ${secs} s wall, about $(( 20000 / (secs > 0 ? secs : 1) )) frames/s including start-up and evaluations"
  python -m replicate report "$out/runs" | head -5 || true
fi
echo "gpu_check: $(( $(date +%s) - t0 )) s in all"
