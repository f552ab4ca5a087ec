"""Compile and run time on the CPU under XLA's fusion emitters and under its older LLVM IR emitters.

    python benchmarks/cpu_compile_flags.py [--batch 512] [--horizon-s 20] [--repeats 2]

Two programs, each compiled in a fresh process per setting (compile cache off), the settings alternated:
  loop         the ideal closed loop of `pushvs bench --backend ideal` (compile, then the run time it reports)
  jacobian     the camera Jacobian of `pushvs sensitivity` on tests/test_sensitivity.py's config (reverse mode
               through a 3 s float64 rollout; trace + lower, then compile)
Prints one line per program, setting and repeat.  pushvs_jax/xla_flags.py says which setting the command takes.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SETTINGS = {"fusion emitters (XLA's default)": "--xla_cpu_use_fusion_emitters=true",
            "LLVM IR emitters (pushvs)": "--xla_cpu_use_fusion_emitters=false"}

JACOBIAN = """
import sys, time
sys.path.insert(0, {tests!r})
import jax
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
from test_sensitivity import TINY
from pushvs_jax.study import optimize as O, sensitivity as S
from pushvs_jax.study.config import loads_config
cfg = loads_config(TINY)
pb = O.build_problem(cfg, check_distinct=False)
fj = S.jacobian_fn(pb)
t0 = time.perf_counter(); lo = fj.lower(jnp.asarray(S.nominal_placement(cfg)), pb.train); t1 = time.perf_counter()
lo.compile(); t2 = time.perf_counter()
print(f"trace + lower {{t1 - t0:.1f}} s, compile {{t2 - t1:.1f}} s")
"""


def _run(command: list[str], flag: str) -> str:
    env = dict(os.environ, XLA_FLAGS=flag, PUSHVS_COMPILE_CACHE="off", JAX_PLATFORMS="cpu")
    r = subprocess.run([sys.executable, *command], capture_output=True, text=True, env=env, cwd=ROOT, timeout=1200)
    if r.returncode != 0:
        return f"failed: {r.stderr.strip().splitlines()[-1] if r.stderr.strip() else r.returncode}"
    return r.stdout.strip().splitlines()[-1]


def _loop_line(row: str) -> str:
    """compile and run time from the table row of `pushvs bench` (| ideal | batch | horizon | compile | run | ...)."""
    cells = [c.strip() for c in row.strip("|").split("|")]
    if len(cells) < 5 or cells[0] != "ideal":
        return row
    return f"compile {cells[3]} s, run {cells[4]} s"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=512)
    ap.add_argument("--horizon-s", type=float, default=20.0)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    import jax

    print(f"jax {jax.__version__}, {os.cpu_count()} CPU threads; loop batch {args.batch}, horizon {args.horizon_s:g} s")
    bench = ["-m", "pushvs_jax.cli", "bench", "--backend", "ideal", "--sizes", str(args.batch), "--horizon-s",
             str(args.horizon_s), "--repeats", "1", "--no-c-engine"]
    programs = {"loop": bench, "jacobian": ["-c", JACOBIAN.format(tests=str(ROOT / "tests"))]}
    for name, command in programs.items():
        for rep in range(args.repeats):
            for label, flag in SETTINGS.items():
                line = _run(command, flag)
                print(f"{name:9s} {label:32s} #{rep + 1}: {_loop_line(line) if name == 'loop' else line}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
