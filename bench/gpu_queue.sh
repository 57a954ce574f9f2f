#!/usr/bin/env bash
# The GPU queue: the GPU measurements the open issues need, as steps that several 10-minute device
# commands work through while the machine stays warm (they share /tmp/gpu6).
# Each call runs the next unfinished steps until DEADLINE seconds (default 560) have passed; a loading
# test that is still running then is stopped with Ctrl-C (it checkpoints) and the next call resumes it,
# and the accuracy sweep resumes where it stopped. Everything that comes back is packed into one
# tarball, $OUT/gpu6_<n>.tar.gz (the upload returns at most 8 files), after each long step too.
#   steps (STEPS, in order; default): CA specimen (timed; the default trim, random) -> CA compression
#          alone with the defaults (72.7 s on a --trim top specimen, 2026-12-22 evening; issue 19's <= 60 s)
#          -> profile (us/step and per-kernel times at the defaults) -> integrate_variants (integrate_bodies
#          with the clumps' rotor and the partial-sum fold switched off in turn) -> ens_CB_compression_trim,
#          ens_CB_tension_trim (CB --trim random, the seeds CB_TRIM_SEEDS, default 4: seeds 0-3 ran on
#          2026-12-22) -> 1M-particle cube (warm-up on a
#          30 mm cube first; target <= 300 s) ->
#          accuracy sweep (stops at 1.3 x the peak strain) -> CA specimen built --deterministic (its cost)
#          -> bonded blocks of 0.3M and 4M, then 10M particles -> CA specimen with --press-margin 0.15
#          (its axial profile).
#          Also (run on the H100 on the evening of 2026-12-22: docs/results/h100_2026-12-22_eve): compression
#          and fast_bodies (the escape rule), ens_CA_compression_trim, ens_CA_tension_trim, and CB --trim random seeds 0-3 (the
#          two tests' ensembles at once).
#          Also (run on the H100 in a second session on 2026-12-22: docs/results/h100_2026-12-22_pm):
#          resume_identity (bit-identical with the fix), compression and tension alone (82.7 s, 45.5 s),
#          profile (us/step at the defaults), ens_CB_compression, ens_CB_tension (five seeds each).
#          Also (run on the H100 on 2026-12-22: docs/results/h100_2026-12-22): pytest (the CUDA tests),
#          pairs_compression, pairs_tension (the old and the new default step and glue on the same CA
#          specimens, seeds 0-3 (PAIR_SEEDS), every run at once, to 1.5 x the peak strain (PAIR_STOP)).
#          Also (run on the H200 on 2026-12-22: docs/results/h200_2026-12-22): calibrate_full (the full-size
#          mortar fits MA and MB at x 1), ens_CA_compression_freq (the frequency step on CA seeds 1-4),
#          pred_MA_MB (CA with the MA preset, CB with the MB preset, both tests; PRED_SEEDS, default 0).
#          Also: freq_pair_s1..3 (one seed per call, to the end of the test), calibrate_MA, calibrate_MB (seeds 0-2 from concrete-CA, the default step), warpdet, omega, freq_compression, freq_tension, rigid_tension, concurrent, profile,
#          specimen_CB, compression, tension (measured on the H200 on 2026-12-21: docs/results/h200_2026-12-21).
#   for short calls: LARGE_MIN_LEFT, SPEC_MIN_LEFT, PROFILE_MIN_LEFT (seconds a step needs to start)
# Usage on the GPU machine:  source .warp/setup.sh; bash bench/gpu_queue.sh "$OUT"
set -u
out=${1:-out/gpu6}
deadline=${DEADLINE:-560}
work=/tmp/gpu6
ret=$work/ret
mkdir -p "$out" "$work" "$ret"
export WARP_CACHE_PATH=/tmp/warpcache PYTHONUNBUFFERED=1
if [ -d .gpu_wheels ] && [ ! -d /tmp/site/_wheels/pytest ]; then
  python -m pip install -q --no-index --find-links .gpu_wheels --target /tmp/site/_wheels pytest tqdm >/dev/null 2>&1
fi
export PYTHONPATH=${PYTHONPATH:-}:/tmp/site/_wheels
call=$(( $(cat "$work/calls" 2>/dev/null || echo 0) + 1 )); echo $call > "$work/calls"
nvidia-smi --query-gpu=name --format=csv,noheader
left() { echo $((deadline - SECONDS)); }
done_step() { [ -f "$work/done_$1" ]; }
mark() { touch "$work/done_$1"; echo "== step $1 done at ${SECONDS} s"; }

pack() {
  tar -czf "$out/gpu6_$call.tar.gz" -C "$ret" . 2>/dev/null
  echo "== packed $(ls "$ret" | wc -l) files into gpu6_$call.tar.gz; steps done: $(ls "$work" | grep ^done_ | tr '\n' ' ')"
}

specimen() {  # $1 = preset, $2 = file stem (default the preset), then extra options
  local preset=$1 stem=${2:-$1}
  shift; shift
  timeout 200 python -m warpdem specimen --preset "$preset" --device cuda --out "$work/$stem.h5" "$@" > "$work/$stem.txt" 2>&1
  tail -3 "$work/$stem.txt"; cp "$work/$stem.json" "$ret/specimen_${stem}_cuda.json" && mark "specimen_$stem"
}

loading() {  # $1 = step name, $2 = test, then extra run options; stops gracefully before the deadline and
             # resumes on the next call
  local name=$1 test=$2 dir=$work/ca_$1 budget rc
  shift 2
  budget=$(( $(left) - 40 ))
  [ "$budget" -lt 60 ] && return 1
  echo "== $name ($test $*), up to $budget s"
  if [ -f "$dir/results.h5" ]; then
    timeout --preserve-status -s INT -k 30 $budget python -m warpdem run $test --out "$dir" --resume --device cuda \
      --checkpoint-minutes 2 2>>"$work/$name.err" | tail -16
  else
    timeout --preserve-status -s INT -k 30 $budget python -m warpdem run $test --specimen "$work/CA.h5" --device cuda \
      --out "$dir" --checkpoint-minutes 2 "$@" 2>>"$work/$name.err" | tail -16
  fi
  rc=${PIPESTATUS[0]}
  echo "rc=$rc"; [ "$rc" = 0 ] || [ "$rc" = 130 ] || tail -c 1500 "$work/$name.err"
  for f in summary.json stress_strain.png cracks_vs_strain.png crack_maps.png displacement_slices.png; do
    [ -f "$dir/$f" ] && cp "$dir/$f" "$ret/ca_${name}_$f"
  done
  # The series and the crack events (position, normal, mode, class, step) for figures made here later.
  python -c "import h5py,sys,numpy as np; f=h5py.File(sys.argv[1]); d={k: f['series'][k][...] for k in f['series']}; \
d.update({'crack_'+k: f['cracks'][k][...] for k in ('position','normal','mode','contact_class','step')}); \
np.savez_compressed(sys.argv[2], **d)" "$dir/results.h5" "$ret/ca_${name}_series.npz" 2>/dev/null
  [ "$rc" = 0 ] && mark "$name"
  # Anything but a finished run (0) or a graceful stop at the deadline (130, resumed next call) is a
  # failure: skip this step from now on instead of stalling the queue on it.
  [ "$rc" = 0 ] || [ "$rc" = 130 ] || { mark "$name"; echo "== $name FAILED (rc=$rc): skipped from now on"; }
  [ "$rc" = 130 ] && return 1
  return 0
}

bench_step() {  # $1 = step name, $2 = output file in ret/, then a bench/ script and its options; once
  local name=$1 file=$2
  shift 2
  [ "$(left)" -gt 150 ] || return 0
  (cd bench && timeout $(( $(left) - 20 )) python "$@" > "$ret/$file" 2>"$work/$name.err")
  mark "$name"
  cut -c1-400 "$ret/$file"; tail -c 600 "$work/$name.err"
  pack
}

ensemble_step() {  # $1 = step name, then `warpdem ensemble` arguments (test, --preset, --seeds, ...); members
                  # run four at a time and resume on the next call (the members checkpoint every minute)
  local name=$1 dir=$work/ens_$1 budget rc
  shift
  budget=$(( $(left) - 60 ))
  [ "$budget" -lt 120 ] && return 1
  echo "== ensemble $name ($*), up to $budget s"
  timeout -s INT -k 50 $budget python -m warpdem ensemble "$@" --device cuda --no-usd --checkpoint-minutes 1 \
    --out "$dir" > "$work/$name.log" 2>&1
  rc=$?
  tail -12 "$work/$name.log"; echo "rc=$rc"
  for f in ensemble.json ensemble.csv ensemble_curves.png; do [ -f "$dir/$f" ] && cp "$dir/$f" "$ret/ens_${name}_$f"; done
  for m in "$dir"/seed_*; do [ -f "$m/summary.json" ] && cp "$m/summary.json" "$ret/ens_${name}_$(basename "$m")_summary.json"; done
  pack
  [ "$rc" = 0 ] && mark "$name"
  return 0
}

pair_step() {  # $1 = seed: one CA specimen, compression with the conservative and the frequency step at
               # once on it (a paired comparison: GPU builds of one seed differ from build to build)
  local s=$1 d=$work/pair_s$1
  [ "$(left)" -gt 470 ] || return 1
  mkdir -p "$d"
  [ -f "$d/CA.h5" ] || timeout 120 python -m warpdem specimen --preset CA --seed "$s" --device cuda \
    --out "$d/CA.h5" > "$d/specimen.txt" 2>&1
  if [ ! -f "$d/CA.h5" ]; then  # a failed build: say why and skip this seed from now on
    tail -c 800 "$d/specimen.txt"; mark "freq_pair_s$s"; return 0
  fi
  echo "== paired compression, seed $s: conservative and frequency 0.5 at once"
  for rule in conservative frequency; do
    timeout -s INT -k 20 $(( $(left) - 30 )) python -m warpdem run compression --specimen "$d/CA.h5" --device cuda \
      --timestep $rule --timestep-safety 0.5 --out "$d/$rule" > "$d/$rule.log" 2>&1 &
  done
  wait
  for rule in conservative frequency; do
    tail -12 "$d/$rule.log" | head -8
    cp "$d/$rule/summary.json" "$ret/pair_s${s}_compression_${rule}_summary.json" 2>/dev/null
  done
  cp "$d/CA.json" "$ret/pair_s${s}_specimen.json" 2>/dev/null
  mark "freq_pair_s$s"; pack
}

pairs_step() {  # $1 = step name, $2 = test, then the seeds: on one CA specimen per seed, the old default
               # step (conservative; spring glue in tension; files *_default_*) and the new one
               # (frequency 0.5; rigid glue in tension; *_proposed_*), every run at once, each ending at PAIR_STOP (default 1.5) x its peak strain
               # (the peak, its strain and the crack propagation point all come before it). Runs resume on
               # the next call; a run that ends other than finished (0) or stopped (130) is not retried.
  local name=$1 test=$2 d s v rc budget pids=() runs=() extra
  shift 2
  budget=$(( $(left) - 45 ))
  [ "$budget" -lt 150 ] && return 1
  for s in "$@"; do  # one build per seed, each in its own folder (a build locks its folder), at once
    d=$work/pairs/s$s; mkdir -p "$d"
    [ -f "$d/CA.h5" ] || timeout 150 python -m warpdem specimen --preset CA --seed "$s" --device cuda \
      --out "$d/CA.h5" > "$d/specimen.txt" 2>&1 &
  done
  wait
  budget=$(( $(left) - 45 ))
  echo "== $name: $test, seeds $*, default and proposed step at once, to ${PAIR_STOP:-1.5} x peak strain, up to $budget s"
  for s in "$@"; do
    d=$work/pairs/s$s
    if [ ! -f "$d/CA.h5" ]; then echo "seed $s: no specimen"; tail -c 600 "$d/specimen.txt"; continue; fi
    cp "$d/CA.json" "$ret/pairs_s${s}_specimen.json" 2>/dev/null
    for v in default proposed; do
      [ -f "$d/${test}_$v.ended" ] && continue
      extra="--timestep conservative"
      [ $v = proposed ] && extra="--timestep frequency --timestep-safety 0.5"
      [ $v = proposed ] && [ $test = tension ] && extra="$extra --platen-glue rigid"
      if [ -f "$d/${test}_$v/results.h5" ]; then
        args="--resume"
      else
        args="--specimen $d/CA.h5 $extra --stop-strain-factor ${PAIR_STOP:-1.5}"
      fi
      timeout --preserve-status -s INT -k 40 $budget python -m warpdem run $test --out "$d/${test}_$v" --device cuda \
        --checkpoint-minutes 1 $args >> "$d/${test}_$v.log" 2>&1 &
      pids+=($!); runs+=("$s:$v")
    done
  done
  for k in "${!pids[@]}"; do
    wait "${pids[$k]}"; rc=$?; s=${runs[$k]%:*}; v=${runs[$k]#*:}; d=$work/pairs/s$s
    echo "-- seed $s $v: rc=$rc"; tail -12 "$d/${test}_$v.log" | grep -E "peak|steps|status|stopped|crack prop" | head -6
    case $rc in 130|124|137) ;; *) touch "$d/${test}_$v.ended" ;; esac  # else stopped: resumed next call
    cp "$d/${test}_$v/summary.json" "$ret/pairs_${test}_s${s}_${v}_summary.json" 2>/dev/null
    python -c "import h5py,sys,numpy as np; f=h5py.File(sys.argv[1]); \
np.savez_compressed(sys.argv[2], **{k: f['series'][k][...] for k in f['series']})" \
      "$d/${test}_$v/results.h5" "$ret/pairs_${test}_s${s}_${v}_series.npz" 2>/dev/null
  done
  pack
  for s in "$@"; do for v in default proposed; do
    [ -f "$work/pairs/s$s/${test}_$v.ended" ] || [ ! -f "$work/pairs/s$s/CA.h5" ] || return 1
  done; done
  mark "$name"
}

# STEPS: the queue in order (default: what is left after the H100 calls of 2026-12-22).
for step in ${STEPS:-specimen_CA compression profile integrate_variants ens_CB_compression_trim ens_CB_tension_trim large sweep specimen_CAdet scaling scaling10m specimen_CAm15}; do
  done_step $step && continue
  case $step in
    specimen_CA|specimen_CB) [ "$(left)" -gt ${SPEC_MIN_LEFT:-210} ] && specimen ${step#specimen_} ;;
    specimen_CAdet) [ "$(left)" -gt ${SPEC_MIN_LEFT:-210} ] && specimen CA CAdet --deterministic ;;  # its cost
    # even ends (docs/specimen.md, "Axial profile"): its axial profile and counts at full scale
    specimen_CAm15) [ "$(left)" -gt ${SPEC_MIN_LEFT:-210} ] && specimen CA CAm15 --press-margin 0.15 ;;
    profile)
      [ "$(left)" -gt ${PROFILE_MIN_LEFT:-330} ] || continue
      [ -f "$work/CA.h5" ] || { echo "== profile: no $work/CA.h5 (step specimen_CA first)"; continue; }
      echo "== loading benchmark with kernel profile (direct launches for the profile)"
      (cd bench && timeout 150 python bench_loading.py --device cuda --specimen "$work/CA.h5" --test compression \
        --test tension --steps 5000 --measure-every 1000 --profile 2>"$work/profile.err" \
        > "$ret/bench_loading_profile_cuda.jsonl") && mark profile
      tail -c 1000 "$work/profile.err" | grep -v "^Module"
      grep '^{' "$ret/bench_loading_profile_cuda.jsonl" | head -c 3000; echo
      pack
      [ "$(left)" -gt 100 ] || continue
      echo "== the cost of deterministic mode (CA compression)"
      (cd bench && timeout 90 python bench_loading.py --device cuda --specimen "$work/CA.h5" --test compression \
        --steps 5000 --measure-every 1000 --deterministic --profile 2>>"$work/profile.err" | grep '^{' | tee -a "$ret/bench_loading_profile_cuda.jsonl" | head -c 400)
      pack
      [ "$(left)" -gt 100 ] || continue
      echo "== blocks of 500 steps (host work per block amortised 5x)"
      (cd bench && timeout 90 python bench_loading.py --device cuda --specimen "$work/CA.h5" --test compression \
        --test tension --steps 5000 --measure-every 1000 --steps-per-block 500 2>>"$work/profile.err" | grep '^{' \
        | tee -a "$ret/bench_loading_profile_cuda.jsonl" | head -c 600)
      pack
      [ "$(left)" -gt 70 ] || continue
      (cd bench && timeout 60 python bench_engine.py --device cuda --bodies 40000 --steps 1000 --profile \
        2>"$work/engine.err" > "$ret/bench_engine_profile_cuda.jsonl") || tail -c 1500 "$work/engine.err"
      ;;
    integrate_variants)
      # where integrate_bodies' 18.7 us/step goes (issue 19 §5; docs/performance.md): the clumps' rotor and
      # the crowded bodies' partial sums switched off in turn, on the CA specimen in compression
      [ "$(left)" -gt 120 ] || continue
      [ -f "$work/CA.h5" ] || { echo "== integrate_variants: no $work/CA.h5"; continue; }
      echo "== integrate_bodies with its parts switched off (CA compression)"
      (cd bench && timeout 100 python integrate_variants.py --device cuda --specimen "$work/CA.h5" \
        --test compression --steps 1000 2>"$work/iv.err" | grep '^{' > "$ret/integrate_variants_cuda.jsonl") \
        && mark integrate_variants
      tail -c 600 "$work/iv.err" | grep -v "^Module"; cut -c1-300 "$ret/integrate_variants_cuda.jsonl"; pack
      ;;
    resume_identity)
      # Does a resumed run continue exactly (accuracy-vs-cost.md, "The default step": one H100 resume
      # broke 8,617 bonds in 500 steps)? The CA specimen at x 20, stopped after its peak and resumed in a
      # new process, against a run straight through: deterministic (must be bit-identical) and atomic.
      [ "$(left)" -gt 200 ] || continue
      [ -f "$work/CA.h5" ] || { echo "== resume_identity: no $work/CA.h5"; continue; }
      echo "== resume identity (CA, x 20, stop at 60,000 of 70,000 steps)"
      for mode in "" --nondeterministic; do
        (cd bench && timeout 150 python resume_identity.py --specimen "$work/CA.h5" --device cuda \
          --out "$work/ri$mode" --rate-factor 20 --stop 60000 --steps 70000 $mode 2>>"$work/ri.err" \
          | grep '^{' | tee -a "$ret/resume_identity_cuda.jsonl" | cut -c1-600)
      done
      mark resume_identity; tail -c 800 "$work/ri.err" | grep -v "^Module"; pack
      ;;
    omega)
      # omega_max of the CA specimen in both loading set-ups against the automatic step, and which bodies
      # set it (issue 19 §1); the estimate runs on the host after 500 loading steps on the GPU.
      [ "$(left)" -gt 120 ] || continue
      echo "== omega_max of the CA specimen (tension, compression)"
      (cd bench && timeout $(( $(left) - 20 )) python omega_max.py --device cuda --specimen "$work/CA.h5" \
        --test tension --test compression --steps 500 2>"$work/omega.err" | grep '^{' \
        > "$ret/omega_max_cuda.jsonl") && mark omega
      tail -c 800 "$work/omega.err" | grep -v "^Module"; cut -c1-600 "$ret/omega_max_cuda.jsonl"
      pack
      ;;
    compression|tension) loading $step $step || { pack; exit 0; } ;;
    fast_bodies)
      # the bodies fast enough to force rebuilds at the end of the compression run (docs/performance.md)
      [ -f "$work/ca_compression/results.h5" ] || { echo "== fast_bodies: no compression run"; continue; }
      python bench/fast_bodies.py "$work/ca_compression/results.h5" > "$ret/fast_bodies_cuda.jsonl" \
        2>"$work/fast_bodies.err" && mark fast_bodies
      cut -c1-800 "$ret/fast_bodies_cuda.jsonl"; tail -c 400 "$work/fast_bodies.err"; pack
      ;;
    fast_compression) loading $step compression --fast || { pack; exit 0; } ;;
    # the frequency timestep at full scale and the paper's rate (docs/accuracy-vs-cost.md): against the
    # conservative runs of docs/results (ca_compression_l16_h100_summary.json, ca_tension_l16_h100_summary.json)
    freq_compression) loading $step compression --timestep frequency --timestep-safety 0.5 || { pack; exit 0; } ;;
    freq_tension) loading $step tension --timestep frequency --timestep-safety 0.5 || { pack; exit 0; } ;;
    # the frequency step against the conservative one on the same full-scale specimen (issue 19 §4;
    # docs/accuracy-vs-cost.md): one seed per call
    freq_pair_s1|freq_pair_s2|freq_pair_s3) pair_step ${step#freq_pair_s} || continue ;;
    # the proposed default step against today's on the same specimens, seeds 0-3 (issue 19 §3, §4 and
    # targets; docs/accuracy-vs-cost.md): compression, then tension (with rigid glue)
    pairs_compression|pairs_tension) pairs_step $step ${step#pairs_} ${PAIR_SEEDS:-0 1 2 3} || { pack; exit 0; } ;;
    # the validation table at full scale with the defaults (issue 18 §3; docs/validation.md): CB, five seeds
    # per test, four members at a time (CA tension with the defaults, rigid glue and the frequency step, has
    # five H200 seeds of 2026-12-21; ens_CA_tension repeats seeds 1-4)
    ens_CA_tension) ensemble_step $step tension --preset CA --seeds 1-4 || { pack; exit 0; } ;;
    ens_CB_compression) ensemble_step $step compression --preset CB --seeds 0-4 || { pack; exit 0; } ;;
    ens_CB_tension) ensemble_step $step tension --preset CB --seeds 0-4 || { pack; exit 0; } ;;
    # even ends at today's density (docs/specimen.md, "--trim random"): its strengths at full scale, five
    # seeds, against the defaults' (validation.md); if they hold, it can become the default (issue 18 §1)
    ens_CA_compression_trim) ensemble_step $step compression --preset CA --seeds 0-4 --trim random || { pack; exit 0; } ;;
    ens_CA_tension_trim) ensemble_step $step tension --preset CA --seeds 0-4 --trim random || { pack; exit 0; } ;;
    # CB with --trim random (even ends, issue 18 §1; now the default): the seeds CB_TRIM_SEEDS (default 4;
    # seeds 0-3 ran on 2026-12-22)
    ens_CB_compression_trim) ensemble_step $step compression --preset CB --seeds ${CB_TRIM_SEEDS:-4} --trim random \
      || { pack; exit 0; } ;;
    ens_CB_tension_trim) ensemble_step $step tension --preset CB --seeds ${CB_TRIM_SEEDS:-4} --trim random \
      || { pack; exit 0; } ;;
    ens_CA_compression_freq)
      # the frequency step (safety 0.5) at full scale on four more CA seeds: with seed 0 (h200_2026-12-21)
      # five seeds against the five conservative ones of validation.md (issue 19 §4: the default step)
      ensemble_step $step compression --preset CA --seeds 1-4 --timestep frequency --timestep-safety 0.5 \
        || { pack; exit 0; } ;;
    calibrate_full)
      # the full-size mortar fits at the paper's rate, MA and MB at once (issue 17 §2; docs/calibration.md):
      # seeds 0 and 1, from the reduced-size presets, the frequency step; each evaluation's six runs at once.
      # A call cut short resumes: finished runs are kept, unfinished ones continue from their results.h5.
      budget=$(( $(left) - 60 )); [ "$budget" -gt 60 ] && [ "$(left)" -gt ${CAL_MIN_LEFT:-120} ] || continue
      pids=()
      for m in MA MB; do
        # MA starts from the full-size fit at x 20 (CPU, docs/results), MB from its reduced-size preset
        start=$m; [ $m = MA ] && [ -f docs/results/calibration_ma_cpu_full_x20.json ] && start=docs/results/calibration_ma_cpu_full_x20.json
        echo "== warpdem calibrate --mortar $m at full size, x 1, seeds 0 1, from $start, up to $budget s"
        timeout -s INT -k 50 $budget python -m warpdem calibrate --mortar $m --start $start --scale 1 \
          --rate-factor 1 --seeds 0 1 --iterations ${CAL_ITERATIONS:-1} --workers 6 --device cuda \
          --timestep frequency --timestep-safety 0.5 --out "$work/cal_$m" > "$work/cal_$m.log" 2>&1 &
        pids+=($!)
      done
      rcs=(); for pid in "${pids[@]}"; do wait "$pid"; rcs+=($?); done
      echo "calibrate exit codes (MA MB): ${rcs[*]}"
      for m in MA MB; do
        tail -8 "$work/cal_$m.log"
        for f in calibration.json history.jsonl convergence.png; do
          [ -f "$work/cal_$m/$f" ] && cp "$work/cal_$m/$f" "$ret/calibration_${m}_full_$f"
        done
        for r in "$work"/cal_$m/runs/eval_*/*/seed_*/summary.json; do  # eval_<k>/<test>/seed_<n>/summary.json
          [ -f "$r" ] || continue
          d=$(dirname "$r"); t=$(dirname "$d"); e=$(dirname "$t")
          stem="$ret/cal_${m}_$(basename "$e")_$(basename "$t")_$(basename "$d")"
          cp "$r" "$stem.json"; cp "$d/member.json" "${stem}_member.json" 2>/dev/null  # config, attempts, device
        done
      done
      if [ "${rcs[0]}" = 0 ] && [ "${rcs[1]}" = 0 ]; then mark $step
      else  # 130 (or 124/137 from timeout): cut short, resumed next call; a failure in two calls: skipped
        bad=0
        for rc in "${rcs[@]}"; do case $rc in 0|130|124|137) ;; *) bad=1 ;; esac; done
        if [ "$bad" = 1 ]; then
          if [ -f "$work/failed_$step" ]; then mark $step; echo "== $step FAILED twice: skipped from now on"
          else touch "$work/failed_$step"; fi
        fi
      fi
      pack
      ;;
    pred_MA_MB)
      # the concrete with the full-size mortar fits, nothing tuned on it (issue 17 §3): CA with MA and CB
      # with MB, compression and tension, frequency step; the four ensembles at once. The fits of
      # calibrate_full if this machine ran it, else the presets (the fits of 2026-12-22)
      budget=$(( $(left) - 60 )); [ "$budget" -gt 200 ] || continue
      echo "== CA with MA, CB with MB (compression, tension), up to $budget s"
      pids=(); names=()
      for g in CA:MA CB:MB; do
        cal=$work/cal_${g#*:}/calibration.json; [ -f "$cal" ] || cal=${g#*:}
        for t in compression tension; do
          timeout -s INT -k 50 $budget python -m warpdem ensemble $t --preset ${g%:*} --seeds ${PRED_SEEDS:-0} \
            --calibration "$cal" --timestep frequency --timestep-safety 0.5 \
            --device cuda --no-usd --checkpoint-minutes 1 --workers 1 --out "$work/pred_${g%:*}_${t}" \
            > "$work/pred_${g%:*}_$t.log" 2>&1 &
          pids+=($!); names+=("${g%:*}_$t")
        done
      done
      rcs=0
      for k in "${!pids[@]}"; do
        wait "${pids[$k]}"; rc=$?; n=${names[$k]}; d=$work/pred_$n
        tail -4 "$work/pred_$n.log"; echo "pred_$n rc=$rc"; [ "$rc" = 0 ] || rcs=1
        [ -f "$d/ensemble.json" ] && cp "$d/ensemble.json" "$ret/pred_${n}_ensemble.json"
        for m in "$d"/seed_*; do [ -f "$m/summary.json" ] && cp "$m/summary.json" "$ret/pred_${n}_$(basename "$m")_summary.json"; done
      done
      [ "$rcs" = 0 ] && mark $step
      pack
      ;;
    calibrate_MA|calibrate_MB)
      # the full-size mortar fit at the paper's rate (issue 17 §2; docs/calibration.md): three seeds, four
      # Broyden steps; an interrupted call resumes, since each evaluation's members keep their runs
      [ "$(left)" -gt 240 ] || continue
      echo "== warpdem calibrate --mortar ${step#calibrate_} at full size, x 1, seeds 0-2, up to $(( $(left) - 60 )) s"
      timeout -s INT -k 50 $(( $(left) - 60 )) python -m warpdem calibrate --mortar ${step#calibrate_} --scale 1 \
        --rate-factor 1 --seeds 0 1 2 --iterations 4 --workers 4 --device cuda --out "$work/$step" \
        > "$work/$step.log" 2>&1
      rc=$?
      tail -8 "$work/$step.log"; echo "rc=$rc"
      for f in calibration.json history.jsonl convergence.png; do
        [ -f "$work/$step/$f" ] && cp "$work/$step/$f" "$ret/${step}_$f"
      done
      [ "$rc" = 0 ] && mark $step
      pack
      ;;
    # rigid platen glue (docs/loading.md): the glue bonds no longer set the step (issue 19 §3 and targets)
    rigid_tension) loading $step tension --timestep frequency --timestep-safety 0.5 --platen-glue rigid || { pack; exit 0; } ;;
    fast_tension) loading $step tension --fast || { pack; exit 0; } ;;
    warpdet)
      # Warp's own deterministic mode against the hand-written gathers and the atomic default (issue 16
      # §2): run-to-run identity and cost per step, each mode in its own process.
      echo "== Warp deterministic mode vs gathers vs atomic (CA compression, 2 x 5000 steps each)"
      bench_step warpdet warp_deterministic_cuda.jsonl warp_deterministic.py --device cuda \
        --specimen "$work/CA.h5" --test compression --steps 5000 --warmup 500
      ;;
    concurrent)
      # several ensemble members at once on one GPU against one after another (issue 18 §2)
      echo "== 4 tension runs at once vs one after another (CA, 100,000 steps each)"
      bench_step concurrent concurrent_runs_cuda.jsonl concurrent_runs.py --device cuda --specimen "$work/CA.h5" \
        --runs 4 --steps 100000 --warmup 1000
      ;;
    pytest)
      [ "$(left)" -gt 110 ] || continue
      echo "== pytest on cuda (loading, checkpoints, engine, deterministic)"
      WARPDEM_TEST_DEVICE=cuda timeout $(( $(left) - 15 )) python -m pytest -q tests/test_loading.py tests/test_checkpoint.py tests/test_engine.py tests/test_deterministic.py \
        tests/test_specimen_build.py::test_small_specimen_deterministic_build_is_reproducible -p no:cacheprovider > "$ret/pytest_cuda.txt" 2>&1
      mark pytest  # once, pass or fail: the result comes back in pytest_cuda.txt
      tail -5 "$ret/pytest_cuda.txt"
      pack
      ;;
    sweep)
      # Error against run time on the H100 (issue 6 §2), resumable: each call runs the variants that still
      # fit its time; the lines collect in ret/sweep_h100.jsonl. Runs stop at 1.3 x the peak strain (every
      # swept measure is at or before the peak). Compression first: its reference is the shorter one.
      [ "$(left)" -gt 150 ] || continue
      echo "== accuracy sweep (compression, tension), $(left) s left"
      timeout $(( $(left) - 20 )) python bench/accuracy_sweep.py --specimen "$work/CA.h5" --device cuda \
        --test compression --test tension --stop-strain-factor 1.3 --time-left $(( $(left) - 40 )) \
        --reference-estimate 150 --jsonl "$ret/sweep_h100.jsonl" 2>"$work/sweep.err" | cut -c1-400 \
        | tee "$work/sweep_last.txt"
      grep -q left_for_next_call "$work/sweep_last.txt" || { grep -q recommended "$work/sweep_last.txt" && mark sweep; }
      tail -c 600 "$work/sweep.err"
      ;;
    scaling|scaling10m)
      # The 10M block has its own step: building it takes minutes on the host (2M: 49 s and 7 GB on the
      # 2-core CPU), so it gets a call of its own.
      [ "$(left)" -gt 300 ] || continue
      sizes="300000 4000000"; [ $step = scaling10m ] && sizes=10000000
      echo "== bonded blocks of $sizes particles (the 1M and 42k ones are in docs/results)"
      (cd bench && timeout $(( $(left) - 30 )) python bench_bonds.py --device cuda --particles $sizes \
        --steps 200 --warmup 50 2>"$work/$step.err" | grep '^{' | tee -a "$ret/bench_bonds_scaling_cuda.jsonl" | cut -c1-300)
      mark $step
      tail -c 800 "$work/$step.err"
      ;;
    large)
      [ "$(left)" -gt ${LARGE_MIN_LEFT:-330} ] || continue
      echo "== specimen cube ${SIDE:-252} mm"
      timeout $(( $(left) - 20 )) python bench/specimen_large.py --side-mm ${SIDE:-252} --device cuda --warm-up-mm 30 \
        > "$ret/specimen_large_cuda.jsonl" 2> "$work/large_err.txt"
      mark large  # once: a build that overruns the time left has missed the 5-minute target anyway
      tail -c 2000 "$work/large_err.txt" | tr '\r' '\n' | tail -6
      cat "$ret/specimen_large_cuda.jsonl"
      pack  # at once: a call cut short by the device budget still returns the build's line
      ;;
  esac
done
pack
