#!/usr/bin/env bash
# The GPU benchmark of BENCHMARKS.md, in one call on a machine with one GPU.
# Usage: benchmarks/gpu_bench.sh OUTDIR [ideal] [mjx] [million] [baseline] [check] [endtoend] [roofline] [smallbatch]
#                                 [mjx100k] [styles] [search]
#   ideal, mjx: `pushvs bench` of each plant (and its profile); million: the 10^6-rollout summary-mode sweep;
#   baseline: the ideal-plant bench of an older copy of the package in _baseline/ (before/after);
#   check: the 8192-row GPU consistency sweep;
#   endtoend: the 10^6 map from the command to its figures, cold (an empty compile cache) then warm; the same
#   command over a finished run (benchmarks/finished_run_time.py); the loop's trace / lower / compile split;
#   roofline: one frame against the card (benchmarks/frame_roofline.py, batch 65,536);
#   smallbatch: the compile of 8 rows of the 10^6 map, traced and kept, in the default fused style and in
#   "fused-barrier" (benchmarks/kept_program.py; each a time limit of SMALL_LIMIT_S, 300 s unless set);
#   mjx100k: the 10^5-rollout MJX map, from the command to the figures (sweeps/mjx_100k.toml --full);
#   styles: the vision's kernel styles STYLES ("fused-dlt fused" unless set) side by side: `pushvs bench` at
#   batch 65,536 and a 10 s horizon, and the compile of 8 rows (benchmarks/kept_program.py, SMALL_LIMIT_S each);
#   search: eq. (22)'s direction search, run.direction_search "loop" and "unrolled": the start (`pushvs bench`,
#   262,144 rollouts of one frame) and the 10^6 map with the lanes frame, cold and warm.
# Writes OUTDIR/{gpu.txt, ideal.txt, mjx.txt, million.txt, base.txt, check.txt, e2e_cold.txt, e2e_warm.txt,
#   finished_run.txt, trace.txt, results.tgz (JSON, profiles, HLO)}.
set -u
out=${1:?usage: benchmarks/gpu_bench.sh OUTDIR [ideal] [mjx] [million] [baseline] [check]}; shift
root=$PWD
w=$root/_bench_work
mkdir -p "$out" "$w"
parts=${*:-ideal mjx million}
export PYTHONUNBUFFERED=1
P="python3 -m pushvs_jax.cli"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > "$out/gpu.txt" 2>&1
python3 -c "import jax, jaxlib, mujoco; print('jax', jax.__version__, 'jaxlib', jaxlib.__version__, 'mujoco', mujoco.__version__, jax.devices())" >> "$out/gpu.txt" 2>&1
nproc >> "$out/gpu.txt"
pack() { (cd "$w" && find . \( -name '*.xplane.pb' -o -name '*.trace.json.gz' -o -size +12M \) -delete; tar czf "$out/results.tgz" --exclude='./million' --exclude='./mjx100k' --exclude='./e2e' --exclude='./xla_cache' --exclude='./cache_*' .); }
for part in $parts; do
  case $part in
    ideal)
      $P bench --backend ideal --sizes ${IDEAL_SIZES:-16384 65536 262144} --horizon-s 90 \
        --horizons 10 --horizon-batch ${IDEAL_HBATCH:-65536} --repeats 3 --out "$w/ideal.json" \
        $([ "${PROFILE:-1}" = 1 ] && echo --profile "$w/prof_ideal" --profile-horizon-s 10 --profile-linalg 262144) \
        > "$out/ideal.txt" 2>&1 ;;
    mjx)
      $P bench --backend mjx --sizes ${MJX_SIZES:-4096 65536} --horizon-s 2 --repeats 3 --c-engine-batch 2048 \
        --set control.preset=sticking --out "$w/mjx.json" > "$out/mjx.txt" 2>&1 ;;
    million)
      $P run sweeps/million.toml --full --out "$w/million" --no-plots --no-progress > "$out/million.txt" 2>&1 ;;
    baseline)
      (cd "$root/_baseline" && $P bench --backend ideal --sizes ${BASE_SIZES:-16384 65536} --horizon-s 90 \
        --repeats 1 --out "$w/base_ideal.json" > "$out/base.txt" 2>&1) ;;
    endtoend)
      cache=$w/xla_cache; rm -rf "$cache"
      for pass in cold warm; do
        TIMEFORMAT="$pass: %R s from the command to the figures"
        { time $P run sweeps/million.toml --full --out "$w/e2e" --no-progress --restart --compile-cache "$cache"; } \
          > "$out/e2e_$pass.txt" 2>&1
      done
      rm -rf "$w/e2e/figures"
      python3 benchmarks/finished_run_time.py --out "$w/frt" --repeats 3 > "$out/finished_run.txt" 2>&1
      rm -rf "$w/frt"
      python3 benchmarks/trace_time.py --config sweeps/million.toml --repeats 2 --calls > "$out/trace.txt" 2>&1 ;;
    roofline)
      python3 benchmarks/frame_roofline.py --batch ${ROOF_BATCH:-65536} --horizons 2 12 > "$out/roofline.txt" 2>&1 ;;
    smallbatch)
      for style in fused fused-barrier; do
        timeout ${SMALL_LIMIT_S:-300} python3 benchmarks/kept_program.py --config sweeps/million.toml \
          --set run.vision_kernels=$style > "$out/smallbatch_$style.txt" 2>&1
        echo "exit $?" >> "$out/smallbatch_$style.txt"
      done ;;
    styles)
      for style in ${STYLES:-fused-dlt fused}; do
        $P bench --backend ideal --sizes 65536 --horizon-s 10 --no-c-engine --repeats 3 --compile-cache off \
          --set run.vision_kernels=$style --out "$w/bench_$style.json" > "$out/bench_$style.txt" 2>&1
        timeout ${SMALL_LIMIT_S:-300} python3 benchmarks/kept_program.py --config sweeps/million.toml \
          --set run.vision_kernels=$style > "$out/smallbatch_$style.txt" 2>&1
        echo "exit $?" >> "$out/smallbatch_$style.txt"
      done ;;
    search)
      # eq. (22)'s direction search as a loop (the reference) and unrolled: the start alone (262,144 rollouts of
      # one frame), then the 10^6 map with the lanes frame, cold and warm, for each
      for ds in loop unrolled; do
        $P bench --backend ideal --sizes 262144 --horizon-s 0.1 --no-c-engine --repeats 5 --config sweeps/million.toml \
          --set run.vision_kernels=fused --set run.direction_search=$ds --compile-cache off \
          --out "$w/start_$ds.json" > "$out/start_$ds.txt" 2>&1
        for pass in cold warm; do
          [ $pass = cold ] && rm -rf "$w/cache_search_$ds"
          TIMEFORMAT="$pass, direction_search=$ds: %R s from the command to the figures"
          { time $P run sweeps/million.toml --full --out "$w/e2e" --no-progress --restart \
              --compile-cache "$w/cache_search_$ds" --set run.frame_kernel=lanes --set run.direction_search=$ds; } \
            > "$out/e2e_${pass}_search_$ds.txt" 2>&1
        done
      done ;;
    mjx100k)
      TIMEFORMAT="%R s from the command to the figures"
      { time $P run sweeps/mjx_100k.toml --full --out "$w/mjx100k" --no-progress; } > "$out/mjx100k.txt" 2>&1
      rm -rf "$w/mjx100k/figures" ;;
    check)
      $P run benchmarks/gpucheck.toml --out "$w/gpucheck" --no-plots --no-progress > "$out/check.txt" 2>&1
      python3 - "$w/gpucheck" >> "$out/check.txt" 2>&1 <<'PY'
import sys
import numpy as np, pushvs_jax
r = pushvs_jax.load_results(sys.argv[1])
for k in ("converged", "failure", "delta", "final_pos_err"):
    v = np.asarray(r[k]).astype(float)
    print(k, "rows", v.shape, "distinct values", len(np.unique(np.round(v, 5))), "first", v[0], "last", v[-1])
PY
      ;;
  esac
  pack
done
ls -la "$out"
