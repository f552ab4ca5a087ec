#!/usr/bin/env bash
# The GPU benchmark of BENCHMARKS.md, in one call on a machine with one GPU.
# Usage: benchmarks/gpu_bench.sh OUTDIR [ideal] [mjx] [check]
# Writes OUTDIR/{gpu.txt, ideal.txt, ideal.json, mjx.txt, mjx.json, check.txt, profile_ideal.tgz, profile_mjx.tgz}.
set -u
out=${1:?usage: benchmarks/gpu_bench.sh OUTDIR [ideal] [mjx] [check]}; shift
w=_bench_work
mkdir -p "$out" $w
parts=${*:-ideal mjx check}
export PYTHONUNBUFFERED=1
P="python3 -m pushvs_jax.cli"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > "$out/gpu.txt" 2>&1
python3 -c "import jax, jaxlib, mujoco; print('jax', jax.__version__, 'jaxlib', jaxlib.__version__, 'mujoco', mujoco.__version__, jax.devices())" >> "$out/gpu.txt" 2>&1
nproc >> "$out/gpu.txt"
for part in $parts; do
  case $part in
    ideal)
      $P bench --backend ideal --sizes ${IDEAL_SIZES:-1024 4096 16384 65536 262144} --horizon-s 10 \
        --horizons 2 30 --horizon-batch ${IDEAL_HBATCH:-65536} --repeats 3 --out "$out/ideal.json" \
        --profile $w/prof_ideal --profile-linalg 262144 > "$out/ideal.txt" 2>&1
      find $w/prof_ideal \( -name '*.xplane.pb' -o -name '*.trace.json.gz' \) -delete
      tar czf "$out/profile_ideal.tgz" $w/prof_ideal ;;
    mjx)
      $P bench --backend mjx --sizes ${MJX_SIZES:-4096 16384} --horizon-s 2 --repeats 3 --c-engine-batch 2048 \
        --set control.preset=sticking --out "$out/mjx.json" --profile $w/prof_mjx --profile-linalg 0 \
        > "$out/mjx.txt" 2>&1
      find $w/prof_mjx \( -name '*.xplane.pb' -o -name '*.trace.json.gz' -o -size +12M \) -delete
      tar czf "$out/profile_mjx.tgz" $w/prof_mjx ;;
    check)
      $P run .gpucheck/gpucheck.toml --out $w/gpucheck --no-plots --no-progress > "$out/check.txt" 2>&1
      python3 - >> "$out/check.txt" 2>&1 <<'PY'
import numpy as np, pushvs_jax
r = pushvs_jax.load_results("_bench_work/gpucheck")
for k in ("converged", "failure", "delta", "final_pos_err"):
    v = np.asarray(r[k]).astype(float)
    print(k, "rows", v.shape, "distinct values", len(np.unique(np.round(v, 5))), "first", v[0], "last", v[-1])
PY
      ;;
  esac
done
ls -la "$out"
