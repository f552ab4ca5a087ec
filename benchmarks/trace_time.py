"""Where the compile of ``pushvs reproduce-paper``'s rollout goes: JAX tracing the Python, lowering, XLA.

    python benchmarks/trace_time.py [--backend ideal|mjx] [--compile-cache DIR]

Prints one line, ``trace S lower S compile S``, for the reproduction's program (the config's cases, recorded).
With ``--compile-cache DIR`` run it twice: the second run's compile is a load from the cache, and what is left
is the tracing and lowering that no cache skips (docs/performance.md).
"""

from __future__ import annotations

import argparse
import time

from pushvs_jax.compile_cache import configure_compile_cache
from pushvs_jax.loop import batched_rollout
from pushvs_jax.study.build import params_from_config, settings_from_config
from pushvs_jax.study.config import load_config


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", choices=["ideal", "mjx"], default="ideal")
    ap.add_argument("--compile-cache", default="off", metavar="DIR|off")
    args = ap.parse_args()
    configure_compile_cache(args.compile_cache)
    cfg = load_config(None, [f"run.backend={args.backend}"], backend_presets=True)
    settings, params = settings_from_config(cfg, record=True), params_from_config(cfg)
    fn = batched_rollout(settings)
    t0 = time.perf_counter()
    traced = fn.trace(params)
    t1 = time.perf_counter()
    lowered = traced.lower()
    t2 = time.perf_counter()
    lowered.compile()
    t3 = time.perf_counter()
    print(f"{args.backend}: trace {t1 - t0:.2f} s, lower {t2 - t1:.2f} s, compile {t3 - t2:.2f} s")


if __name__ == "__main__":
    main()
