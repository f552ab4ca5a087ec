#!/usr/bin/env bash
# Cold and warm compile of every pushvs command that compiles: each runs twice against a fresh compile cache
# (the first fills it, the second reads it), at small sizes so that compiling dominates.  Prints and writes
# OUTDIR/compile_cache.txt: per command, the wall time of both runs and the compile times the command reports.
# Usage: benchmarks/compile_cache.sh OUTDIR     (the package importable from this checkout)
#        BASELINE=DIR benchmarks/compile_cache.sh OUTDIR   (each command at DIR's package first, then at this
#        one's, in turns, each against its own fresh cache: two codes compared in one sitting; DIR's runs use
#        `python3 -P`, without which `-m` would import the package of the working directory instead)
#        COMMANDS="run bench" benchmarks/compile_cache.sh OUTDIR   (only these commands)
set -u
out=${1:?usage: benchmarks/compile_cache.sh OUTDIR}
w=${WORK:-/tmp/pushvs_compile_cache}
rm -rf "$w"; mkdir -p "$out" "$w"
export PYTHONUNBUFFERED=1
python3 -c "import jax, jaxlib, mujoco; print('jax', jax.__version__, 'jaxlib', jaxlib.__version__, 'mujoco', mujoco.__version__, jax.devices())"
declare -A CMDS=(
  [demo]="demo"
  [reproduce-paper]="reproduce-paper --no-plots --out $w/paper"
  [reproduce-paper-mjx]="reproduce-paper --backend mjx --no-plots --set run.horizon_s=2 --out $w/paper_mjx"
  [run]="run sweeps/smoke.toml --no-plots --no-progress --restart --out $w/smoke"
  [bench]="bench --backend ideal --sizes 1024 --horizon-s 2 --repeats 1 --no-c-engine"
  [optimize]="optimize experiments/optimize_gains.toml --set optimize.steps=2 --no-search --no-plots --restart --out $w/opt"
  [sensitivity]="sensitivity experiments/optimize_gains.toml --set optimize.batch=2 --no-plots --out $w/sens"
)
codes=${BASELINE:+base}" this"
for name in ${COMMANDS:-demo reproduce-paper reproduce-paper-mjx run bench optimize sensitivity}; do
  for code in $codes; do
    for pass in cold warm; do
      [ "$name" = optimize ] || [ "$name" = sensitivity ] && rm -rf "$w/opt" "$w/sens"
      t0=$(date +%s%N)
      if [ "$code" = base ]; then
        PYTHONPATH="$BASELINE${PYTHONPATH:+:$PYTHONPATH}" PUSHVS_COMPILE_CACHE="$w/cache_base" \
          python3 -P -m pushvs_jax.cli ${CMDS[$name]} > "$w/$name.$code.$pass.log" 2>&1
      else
        PUSHVS_COMPILE_CACHE="$w/cache" python3 -m pushvs_jax.cli ${CMDS[$name]} > "$w/$name.$code.$pass.log" 2>&1
      fi
      rc=$?
      t1=$(date +%s%N)
      compiles=$(grep -oiE "compil[a-z ]*[^0-9]*[0-9]+\.[0-9]+ s|compile \(s\)[^\n]*|compile[^,;)]*[0-9.]+ s" "$w/$name.$code.$pass.log" | head -4 | tr '\n' ';')
      ms=$(( (t1 - t0) / 1000000 ))
      tag=$([ -n "${BASELINE:-}" ] && echo "$code " || true)
      printf '%-20s %s%-5s rc=%d wall %4d.%01d s  %s\n' "$name" "$tag" "$pass" "$rc" $((ms / 1000)) $((ms % 1000 / 100)) "$compiles"
    done
  done
done | tee "$out/compile_cache.txt"
du -sh "$w"/cache* | tee -a "$out/compile_cache.txt"
tar czf "$out/compile_cache_logs.tgz" -C "$w" $(cd "$w" && ls *.log)
