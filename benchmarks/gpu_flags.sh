#!/usr/bin/env bash
# The ideal loop under XLA:GPU settings that change how a frame's kernels are launched, one `pushvs bench` each:
#   default      XLA's own settings
#   graphs       the whole frame loop in CUDA graphs: command buffers for while loops and conditionals too
#                (--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL), and graphs of any size
# Usage: benchmarks/gpu_flags.sh OUTDIR [SIZE] [HORIZON_S]     (the package importable from this checkout)
# Prints and writes OUTDIR/flags.txt: per variant, the bench's table (compile, run, control steps/s).
set -u
out=${1:?usage: benchmarks/gpu_flags.sh OUTDIR [SIZE] [HORIZON_S]}
size=${2:-65536}
horizon=${3:-10}
mkdir -p "$out"
export PYTHONUNBUFFERED=1 PUSHVS_COMPILE_CACHE=off
declare -A FLAGS=(
  [default]=""
  [graphs]="--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL --xla_gpu_graph_min_graph_size=1"
)
for name in default graphs; do
  echo "== $name: XLA_FLAGS='${FLAGS[$name]}'"
  XLA_FLAGS="${FLAGS[$name]}" python3 -m pushvs_jax.cli bench --backend ideal --sizes "$size" \
    --horizon-s "$horizon" --repeats 3 --no-c-engine 2>&1 | grep -vE "^(I|W)[0-9]{4}"
done | tee "$out/flags.txt"
