#!/usr/bin/env bash
# Run the chunk-128 smoke sweep N times in a row, each from scratch, and count the runs that do not finish.
# Usage: benchmarks/smoke_sweep_loop.sh N [LIMIT_S]   (a run past LIMIT_S, default 300 s, counts as a hang)
set -u
n=${1:?usage: benchmarks/smoke_sweep_loop.sh N [LIMIT_S]}; limit=${2:-300}
py=${PYTHON:-python3}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
bad=0
for i in $(seq 1 "$n"); do
  rm -rf "$work/run"
  t0=$(date +%s)
  timeout -s KILL "$limit" "$py" -m pushvs_jax.cli run sweeps/smoke.toml --set sweep.samples=256 --set sweep.chunk=128 \
    --out "$work/run" --no-plots --no-progress > "$work/log" 2>&1
  rc=$?
  dt=$(( $(date +%s) - t0 ))
  if [ $rc = 0 ]; then echo "run $i: finished in $dt s ($(grep -m1 'rollouts/s' "$work/log" | sed 's/.*(\(.*rollouts\/s\).*/\1/'))"
  else bad=$((bad + 1)); echo "run $i: status $rc after $dt s"; tail -3 "$work/log"; fi
done
echo "$n smoke sweeps (1536 rollouts in chunks of 128): $((n - bad)) finished, $bad did not"
[ $bad = 0 ]
