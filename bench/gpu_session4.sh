#!/usr/bin/env bash
# GPU session 4 (issue 4 closure, issue 5 resume check). Two parts, each one device command:
#   part A: CUDA loading tests, the CA and CB specimens timed after the mass-property speed fix
#   part B: a ~1M-particle specimen (250 mm cube of the CA mix)
#   part C: bond-radius calibration at full scale: CA compression (and tension) for several radius multipliers
#   part D: C, then B with what is left of one 10-minute command (LTIME seconds)
#   part E / F: the CA compression / tension test at the paper's rate with the calibrated specimen
#     (stopped gracefully at RTIME seconds; summary, figures and the series come back)
# Usage on the GPU machine:  source .warp/setup.sh; bash bench/gpu_session4.sh A|B|C|D "$OUT"
set -u
part=${1:-A}
out=${2:-out/gpu4}
work=/tmp/gpu4
mkdir -p "$out" "$work"
export WARP_CACHE_PATH=/tmp/warpcache
if [ -d .gpu_wheels ]; then
  python -m pip install -q --no-index --find-links .gpu_wheels --target /tmp/site/_wheels pytest tqdm >/dev/null 2>&1
  export PYTHONPATH=$PYTHONPATH:/tmp/site/_wheels
fi
nvidia-smi --query-gpu=name --format=csv,noheader | tee "$out/gpu_$part.txt"
if [ "$part" = D ]; then
  bash "$0" C "$out"
  start=$SECONDS
  LTIME=${LTIME:-330} bash "$0" B "$out"
  echo "part B took $((SECONDS - start)) s"
  exit 0
fi
if [ "$part" = A ]; then
  echo "== pytest on cuda (loading)"
  WARPDEM_TEST_DEVICE=cuda timeout 200 python -m pytest -q tests/test_loading.py -p no:cacheprovider > "$work/pytest.txt" 2>&1
  tail -15 "$work/pytest.txt"
  for p in CA CB; do
    echo "== specimen $p"
    timeout 150 python -m warpdem specimen --preset $p --device cuda --out "$work/$p.h5" > "$work/$p.txt" 2>&1
    tail -4 "$work/$p.txt"; cp "$work/$p.json" "$out/specimen_${p}.json"
  done
elif [ "$part" = E ] || [ "$part" = F ]; then
  test=compression; [ "$part" = F ] && test=tension
  [ -f "$work/CA.h5" ] || timeout 150 python -m warpdem specimen --preset CA --device cuda --out "$work/CA.h5" > /dev/null 2>&1
  timeout -s INT -k 30 ${RTIME:-540} python -m warpdem run $test --specimen "$work/CA.h5" --device cuda \
    --out "$work/ca_$test" --checkpoint-minutes 2 2>/dev/null | tail -14
  cp "$work/ca_$test/summary.json" "$out/ca_${test}_summary.json"
  cp "$work/ca_$test/stress_strain.png" "$out/ca_${test}_stress_strain.png"
  cp "$work/ca_$test/cracks_vs_strain.png" "$out/ca_${test}_cracks.png"
  cp "$work/ca_$test/crack_maps.png" "$out/ca_${test}_crack_maps.png"
  python -c "import h5py,sys,numpy as np; f=h5py.File(sys.argv[1]); g=f['series']; np.savez_compressed(sys.argv[2], **{k: g[k][...] for k in g})" \
    "$work/ca_$test/results.h5" "$out/ca_${test}_series.npz"
elif [ "$part" = C ]; then
  for p in ${SPECIMENS:-CA}; do
    [ -f "$work/$p.h5" ] || timeout 150 python -m warpdem specimen --preset $p --device cuda --out "$work/$p.h5" > "$work/$p.txt" 2>&1
    tail -4 "$work/$p.txt"; cp "$work/$p.json" "$out/specimen_${p}.json"
  done
  echo "== loading benchmark with kernel profile (CA, tension and compression)"
  (cd bench && timeout 120 python bench_loading.py --device cuda --specimen "$work/CA.h5" --test tension \
    --test compression --steps 10000 --profile 2>/dev/null | tee "$out/bench_loading_cuda.jsonl")
  echo "== radius sweep, compression x ${CRATE:-10}"
  overrides=(); for lam in ${LAMBDAS:-1.5 1.65}; do overrides+=(--override "{\"radius_multiplier\": $lam}"); done
  timeout ${STIME:-420} python bench/bond_sensitivity.py --specimen "$work/CA.h5" --device cuda --rate-factor ${CRATE:-10} \
    --test compression "${overrides[@]}" \
    2> "$work/sweep_err.txt" | tee "$out/radius_sweep.jsonl"
  tail -3 "$work/sweep_err.txt"
else
  echo "== specimen cube ${SIDE:-250} mm"
  timeout ${LTIME:-560} python bench/specimen_large.py --side-mm ${SIDE:-250} --device cuda \
    > "$out/specimen_large.jsonl" 2> "$work/large_err.txt"
  echo "rc=$?"; tail -c 3000 "$work/large_err.txt" | tr '\r' '\n' | tail -12
  cat "$out/specimen_large.jsonl"
fi
