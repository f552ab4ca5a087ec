#!/usr/bin/env bash
# Run the XLA:CPU hang reproducer N times in a row and count the hangs.
# Usage: benchmarks/xla_cpu_hang_loop.sh N [--load] [-- ARGS of xla_cpu_hang.py]
#   --load: a CPU-heavy process (a busy loop) runs beside the whole series.
# Prints one line per run and a summary: "N runs, H hangs, F other failures".
set -u
n=${1:?usage: benchmarks/xla_cpu_hang_loop.sh N [--load] [-- ARGS]}; shift
load=0
if [ "${1:-}" = "--load" ]; then load=1; shift; fi
[ "${1:-}" = "--" ] && shift
py=${PYTHON:-python3}
here=$(cd "$(dirname "$0")" && pwd)
burner=""
if [ $load = 1 ]; then
  "$py" -c 'while True: pass' & burner=$!
  trap 'kill $burner 2>/dev/null' EXIT
fi
hangs=0; other=0
for i in $(seq 1 "$n"); do
  out=$("$py" "$here/xla_cpu_hang.py" "$@" 2>&1); rc=$?
  case $rc in
    0) echo "run $i: ok ($(echo "$out" | tail -1))" ;;
    3) hangs=$((hangs + 1)); echo "run $i: HANG ($(echo "$out" | grep HANG | head -1))" ;;
    *) other=$((other + 1)); echo "run $i: failed with status $rc"; echo "$out" | tail -5 ;;
  esac
done
echo "$n runs, $hangs hangs, $other other failures$([ $load = 1 ] && echo ', beside a busy loop')"
[ $hangs = 0 ] && [ $other = 0 ]
