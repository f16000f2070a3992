#!/usr/bin/env bash
# Full-size training speed on one CUDA GPU, as one command (docs/agent.md, "Full size and GPUs"):
#
#   bash benchmarks/gpu_full_size.sh [SCALE_DIR] [ITERS]        # default /tmp/scale, 30 iterations
#
# 1. builds the full-size data root once under SCALE_DIR/root (benchmarks/scale_root.py: 90 generated
#    houses, 10,890 viewpoints, AskNav tasks, a fabricated 4.28 GB ResNet TSV in the real format);
# 2. runs benchmarks/train_speed.py with verbal_hard (hidden 512, word embedding 256, 2048-d
#    features) at batch 100 on CUDA: fp32, bf16, bf16 + torch.compile, and fp32 on the float16 store.
#    The first run converts the TSV (and the float16 run its float16 store) and also times the
#    reference path (pass 1 recording its graph) beside the current one.
# Each run prints iterations/s, the share outside the model, peak host RSS, peak GPU memory and the
# projected time of 100,000 iterations.
set -euo pipefail
scale=${1:-/tmp/scale}
iters=${2:-30}
repo=$(cd "$(dirname "$0")/.." && pwd)
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
python "$repo/benchmarks/scale_root.py" --out "$scale/root"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true
for opts in "--precision fp32" "--precision bf16 --no-reference" "--precision bf16 --compile --no-reference" \
            "--precision fp32 --features-dtype float16 --no-reference"; do
    echo "== train_speed $opts"
    python "$repo/benchmarks/train_speed.py" --data "$scale/root" --device cuda --config verbal_hard --batch 100 \
        --iters "$iters" $opts
done
