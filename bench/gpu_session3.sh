#!/usr/bin/env bash
# GPU session: the CB specimen, the CA specimen, and a CA compression test at the paper's platen speed.
# Usage on the GPU machine:  source .warp/setup.sh; bash bench/gpu_session3.sh "$OUT"   (at most 8 files come back)
set -u
out=${1:-out/gpu3}
work=/tmp/gpu3
mkdir -p "$out" "$work"
export WARP_CACHE_PATH=/tmp/warpcache
nvidia-smi --query-gpu=name --format=csv,noheader | tee "$out/gpu.txt"
timeout 150 python -m warpdem specimen --preset CB --device cuda --out "$work/cb.h5" 2>/dev/null | head -1
cp "$work/cb.json" "$out/"
timeout 150 python -m warpdem specimen --preset CA --device cuda --out "$work/ca.h5" 2>/dev/null | head -1
cp "$work/ca.json" "$out/"
timeout -s INT -k 30 ${CTIME:-300} python -m warpdem run compression --specimen "$work/ca.h5" --device cuda --out "$work/c1" --checkpoint-minutes 1 2>/dev/null | tail -12
cp "$work/c1/summary.json" "$out/c1_summary.json"; cp "$work/c1/stress_strain.png" "$out/c1_stress_strain.png"
cp "$work/c1/cracks_vs_strain.png" "$out/c1_cracks.png"
