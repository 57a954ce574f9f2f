#!/usr/bin/env bash
# One batched GPU session (device time is scarce): CUDA verification, CUDA tests, engine benchmarks.
# Usage on the GPU machine, from the repo root:  source .warp/setup.sh; bash bench/gpu_session.sh "$OUT"
set -u
out=${1:-out/gpu}
mkdir -p "$out"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv | tee "$out/gpu.txt"
python -c "import warp as wp; wp.init(); print(wp.__version__, wp.get_device('cuda').name)" 2>&1 | tail -1
echo "== verify --device cuda"
timeout 150 python -m warpdem verify --device cuda --json > "$out/verify_cuda.jsonl" 2> "$out/verify_cuda.err"
echo "verify exit $?"; grep -c '"passed": true' "$out/verify_cuda.jsonl"; grep '"passed": false' "$out/verify_cuda.jsonl"
tail -3 "$out/verify_cuda.err"
echo "== pytest on cuda"
# pytest and tqdm are not on the GPU machine: install the carried wheels (.gpu_wheels, see docs/performance.md).
if [ -d .gpu_wheels ]; then python -m pip install -q --no-index --find-links .gpu_wheels --target /tmp/site/_wheels pytest tqdm >/dev/null 2>&1 && export PYTHONPATH=$PYTHONPATH:/tmp/site/_wheels; fi
if python -c "import pytest" 2>/dev/null; then
  WARPDEM_TEST_DEVICE=cuda timeout 120 python -m pytest -q tests/test_engine.py -p no:cacheprovider 2>&1 | tail -8
else
  echo "pytest not on the GPU machine"
fi
echo "== bench"
timeout 150 python bench/bench_engine.py --device cuda --bodies 40000 1000000 --profile | tee "$out/bench_engine_cuda.jsonl"
timeout 60 python bench/bench_engine.py --device cuda --bodies 40000 --deterministic | tee -a "$out/bench_engine_cuda.jsonl"
timeout 100 python bench/bench_bonded.py --device cuda --particles 40000 1000000 | tee "$out/bench_bonded_cuda.jsonl"
