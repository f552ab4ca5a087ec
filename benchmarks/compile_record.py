"""Compile time of the ideal loop against how it records: summary only, or a trajectory every R frames.

    python benchmarks/compile_record.py [--record-every 0 1 5] [--batch 3] [--horizon-s 120] [--set KEY=VALUE ...]

For each R, the paper's ideal loop (as `pushvs reproduce-paper` builds it, ``record_every = R``) is traced,
lowered and compiled once with the compile cache off; prints one line per R: trace + lower, compile, and the
size of the optimised program (HLO instructions).  It asks why reproduce-paper compiles longer than the
summary loop of a sweep (BENCHMARKS.md, "Compile cache").
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import jax

from pushvs_jax.loop import batched_rollout
from pushvs_jax.study.build import settings_from_config
from pushvs_jax.study.config import load_config
from pushvs_jax.tools.bench import loop_params


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--record-every", type=int, nargs="+", default=[0, 1, 5])
    ap.add_argument("--batch", type=int, default=3)
    ap.add_argument("--horizon-s", type=float, default=120.0)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a config override (repeatable)")
    args = ap.parse_args()
    jax.config.update("jax_enable_compilation_cache", False)
    cfg = load_config(None, [f"run.horizon_s={args.horizon_s}", *args.set], backend_presets=True)
    p = loop_params(cfg, args.batch)
    base = settings_from_config(cfg, record=False)
    print(f"jax {jax.__version__}, {jax.devices()[0].device_kind}, batch {args.batch}, horizon {args.horizon_s} s, {args.set}")
    for r in args.record_every:
        s = dataclasses.replace(base, record_every=r)
        t0 = time.perf_counter()
        lowered = batched_rollout(s).lower(p)
        t1 = time.perf_counter()
        compiled = lowered.compile()
        t2 = time.perf_counter()
        n_instr = compiled.as_text().count("\n")
        print(f"record_every={r}: trace+lower {t1 - t0:.1f} s, compile {t2 - t1:.1f} s, optimised HLO {n_instr} lines", flush=True)


if __name__ == "__main__":
    main()
