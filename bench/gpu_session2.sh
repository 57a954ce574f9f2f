#!/usr/bin/env bash
# GPU session for specimens and loading tests (issues 4, 5): CUDA tests of the new code, the CA and CB
# specimens at full scale with timings, a CA compression and a CA tension test, then the CB specimen.
# Usage on the GPU machine, from the repo root:  source .warp/setup.sh; bash bench/gpu_session2.sh "$OUT"
set -u
out=${1:-out/gpu2}
work=/tmp/gpu2   # heavy files (specimens, results.h5) stay on the GPU machine
mkdir -p "$out" "$work"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv | tee "$out/gpu.txt"
if [ -d .gpu_wheels ]; then
  python -m pip install -q --no-index --find-links .gpu_wheels --target /tmp/site/_wheels pytest tqdm >/dev/null 2>&1
  export PYTHONPATH=$PYTHONPATH:/tmp/site/_wheels
fi
export WARP_CACHE_PATH=/tmp/warpcache
echo "== pytest on cuda (loading, bonds)"
WARPDEM_TEST_DEVICE=cuda timeout 150 python -m pytest -q -x tests/test_loading.py tests/test_bonds.py -p no:cacheprovider 2>&1 | tail -4
echo "== specimen CA"
timeout 200 python -m warpdem specimen --preset CA --device cuda --out "$work/ca.h5" 2>/dev/null | tail -3
echo "== compression CA (rate x ${CRATE:-10})"
timeout -s INT -k 30 ${CTIME:-200} python -m warpdem run compression --specimen "$work/ca.h5" --device cuda --rate-factor ${CRATE:-10} --out "$work/ca_compression" --checkpoint-minutes 1 2>/dev/null | tail -14
echo "== tension CA (rate x ${TRATE:-10})"
timeout -s INT -k 30 ${TTIME:-150} python -m warpdem run tension --specimen "$work/ca.h5" --device cuda --rate-factor ${TRATE:-10} --out "$work/ca_tension" --checkpoint-minutes 1 2>/dev/null | tail -14
cp "$work"/*.json "$out"/ 2>/dev/null
for d in ca_compression ca_tension; do
  mkdir -p "$out/$d"; cp "$work/$d"/*.json "$work/$d"/*.png "$out/$d"/ 2>/dev/null
  python -c "import h5py,sys,numpy as np; f=h5py.File(sys.argv[1]); g=f['series']; np.savez_compressed(sys.argv[2], **{k: g[k][...] for k in g})" "$work/$d/results.h5" "$out/$d/series.npz" 2>/dev/null
done
ls -la "$out" "$out"/*/ | head -40
