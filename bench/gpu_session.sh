#!/usr/bin/env bash
# One batched GPU session (device time is scarce), most important first: CUDA verification, the engine
# benchmark, the deterministic-mode tests on CUDA, the bonded-block benchmark.
# Usage on the GPU machine, from the repo root:  source .warp/setup.sh; bash bench/gpu_session.sh "$OUT"
# pytest is not on the GPU machine: carry a folder of wheels, made here with
#   pip download --no-deps -d .gpu_wheels pytest pluggy iniconfig packaging pygments tqdm
set -u
out=${1:-out/gpu}
mkdir -p "$out"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv | tee "$out/gpu.txt"
echo "== verify --device cuda"
timeout 150 python -m warpdem verify --device cuda --json > "$out/verify_cuda.jsonl" 2> "$out/verify_cuda.err"
echo "verify exit $?"; grep -c '"passed": true' "$out/verify_cuda.jsonl"; grep '"passed": false' "$out/verify_cuda.jsonl"
grep -v "^Module" "$out/verify_cuda.err" | tail -3
echo "== bench engine"
timeout 120 python bench/bench_engine.py --device cuda --bodies 40000 1000000 --profile | tee "$out/bench_engine_cuda.jsonl"
echo "== pytest (deterministic mode) on cuda"
if [ -d .gpu_wheels ]; then
  python -m pip install -q --no-index --find-links .gpu_wheels --target /tmp/site/_wheels pytest tqdm >/dev/null 2>&1
  export PYTHONPATH=$PYTHONPATH:/tmp/site/_wheels
fi
WARPDEM_TEST_DEVICE=cuda timeout 60 python -m pytest -q tests/test_engine.py -k "deterministic or grows or kinematic" -p no:cacheprovider 2>&1 | tail -4
echo "== bench bonded + deterministic engine"
timeout 60 python bench/bench_bonds.py --device cuda --particles 40000 1000000 | tee "$out/bench_bonds_cuda.jsonl"
timeout 40 python bench/bench_engine.py --device cuda --bodies 40000 --deterministic | tee -a "$out/bench_engine_cuda.jsonl"
