#!/usr/bin/env bash
# The full-size maps of sweeps/README.md, on a machine with one GPU (the package importable from this checkout).
# Usage: benchmarks/gpu_sweeps.sh OUTDIR studies   # the six studies of sweeps/ at their [sweep.full] size
#        benchmarks/gpu_sweeps.sh OUTDIR million   # the 10^6-rollout pose map, the chunk-memory check, and the
#                                                  # paper's pushes on MJX (preset sticking, then paper)
#        benchmarks/gpu_sweeps.sh OUTDIR robust CONFIG...  # the given configs (sweeps/robust*.toml) at full size
# Writes OUTDIR/gpu.txt (card, driver, versions), OUTDIR/<part>.txt (what pushvs printed, with wall times),
# and for "studies" OUTDIR/figures.tgz (each study's figures, summary.md/json, manifest) and
# OUTDIR/chunks.tgz (its results, for pushvs_jax.load_results); for "million" OUTDIR/million.tgz (the same
# without the chunks, which hold 10^6 rows).
set -u
out=${1:?usage: benchmarks/gpu_sweeps.sh OUTDIR studies|million|robust}; part=${2:?studies|million|robust}
shift 2
w=${WORK:-/tmp/pushvs_sweeps}
mkdir -p "$out" "$w"
export PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > "$out/gpu.txt" 2>&1
python3 -c "import jax, jaxlib, mujoco, numpy; print('jax', jax.__version__, 'jaxlib', jaxlib.__version__, 'mujoco', mujoco.__version__, 'numpy', numpy.__version__, jax.devices())" >> "$out/gpu.txt" 2>&1
date -u +%Y-%m-%dT%H:%M:%SZ >> "$out/gpu.txt"
case $part in
  studies)
    { time python3 sweeps/run_all.py --full --out "$w" --no-progress ; } > "$out/studies.txt" 2>&1
    (cd "$w" && tar czf "$out/figures.tgz" --exclude='chunks' --exclude='*.claim' --exclude='*.lock' .)
    (cd "$w" && find . -path '*chunks/*.npz' -o -name 'design.npz' -o -name 'manifest.json' | tar czf "$out/chunks.tgz" -T -) ;;
  million)
    { time python3 -m pushvs_jax.cli run sweeps/million.toml --full --out "$w/million" --no-progress ; } \
      > "$out/million.txt" 2>&1
    # A chunk of 4 x 10^6 rollouts does not fit the card: refused before any work, with the estimate (exit 2).
    python3 -m pushvs_jax.cli run sweeps/million.toml --full --set sweep.chunk=4000000 --out "$w/million_big" \
      --no-progress > "$out/memcheck.txt" 2>&1
    echo "exit status: $?" >> "$out/memcheck.txt"
    (cd "$w" && tar czf "$out/million.tgz" --exclude='chunks' million)
    # The paper's three pushes on the MJX plant, the whole horizon: the default preset, then the paper's law.
    for preset in sticking paper; do
      python3 -m pushvs_jax.cli reproduce-paper --backend mjx --set control.preset=$preset --out "$w/mjx_$preset" \
        --no-plots >> "$out/million.txt" 2>&1
      cp "$w/mjx_$preset/summary.json" "$out/mjx_$preset.summary.json"
    done ;;
  robust)
    # Each config at full size, then its figures, summaries and results (small: at most 10^4 rows a variant).
    for cfg in "$@"; do
      name=$(basename "$cfg" .toml)
      { time python3 -m pushvs_jax.cli run "$cfg" --full --out "$w/$name" --no-progress ; } > "$out/$name.txt" 2>&1
      (cd "$w" && tar czf "$out/$name.tgz" --exclude='*.claim' --exclude='*.lock' "$name")
    done ;;
esac
