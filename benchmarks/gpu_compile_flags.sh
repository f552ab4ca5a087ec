#!/usr/bin/env bash
# The 10^6-rollout map's cold compile under XLA:GPU compile settings, one `pushvs run` each, from the command
# to its figures, every run with an empty compile cache of its own:
#   default    XLA's own settings
#   parallel   LLVM's code generation of the program's kernels split over the host's cores
#              (--xla_gpu_enable_llvm_module_compilation_parallelism=true), where this XLA knows the flag
# Usage: benchmarks/gpu_compile_flags.sh OUTDIR [KERNEL...]   (frame kernels, default: xla lanes; the package
# importable from this checkout; LIMIT: seconds a run may take, default 300).  Writes OUTDIR/map_SETTING_KERNEL.txt (the command's output and
# /usr/bin/time -v) and prints each run's compile, time in the chunks and wall time.
set -u
out=${1:?usage: benchmarks/gpu_compile_flags.sh OUTDIR [KERNEL...]}
shift
kernels=${*:-xla lanes}
mkdir -p "$out"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
export PYTHONUNBUFFERED=1
declare -A FLAGS=([default]="" [parallel]="--xla_gpu_enable_llvm_module_compilation_parallelism=true")
# XLA ends the process on a flag it does not know: check it first.
if ! XLA_FLAGS="${FLAGS[parallel]}" python3 -c "import jax.numpy as jnp; float(jnp.ones(3).sum())" > "$out/flag_check.txt" 2>&1; then
  echo "this XLA does not take ${FLAGS[parallel]} ($out/flag_check.txt): default only"
  unset 'FLAGS[parallel]'
fi
for k in $kernels; do
  for name in default parallel; do
    [ -n "${FLAGS[$name]+set}" ] || continue
    f="$out/map_${name}_$k.txt"
    start=$(date +%s.%N)
    XLA_FLAGS="${FLAGS[$name]}" timeout "${LIMIT:-300}" /usr/bin/time -v python3 -m pushvs_jax.cli run sweeps/million.toml --full \
      --out "$work/$name-$k" --no-progress --restart --compile-cache "$work/cache-$name-$k" \
      --set run.frame_kernel="$k" > "$f" 2>&1
    status=$?
    end=$(date +%s.%N)
    wall=$(python3 -c "print(f'{$end - $start:.1f}')")
    echo "$name, frame_kernel=$k: exit $status, $wall s from the command to the figures" | tee -a "$f"
    grep -E "first chunk|s in the chunks" "$f" | sed 's/^/  /'
  done
done
