"""Where the compile of a rollout program goes: JAX tracing the Python, lowering, XLA.

    python benchmarks/trace_time.py [--backend ideal|mjx] [--compile-cache DIR]
    python benchmarks/trace_time.py --config sweeps/million.toml --repeats 3 [--set run.vision_kernels=fused] [--no-compile]
    python benchmarks/trace_time.py --optimize experiments/optimize_gains.toml --no-compile --calls

Without ``--config``: ``pushvs reproduce-paper``'s program (the default config's cases, recorded).  With it:
the program ``pushvs run CONFIG`` compiles (summaries only, no trajectories) for a batch of ``--batch`` of its
rows; tracing and lowering do not depend on the batch size.  With ``--optimize CONFIG``: ``pushvs optimize``'s
objective and its gradient (the config's route) on its training batch.  Prints one line per repeat, ``trace S, lower S,
compile S`` (JAX's caches cleared before each; the times are the process's CPU time, steadier than the
wall clock beside other work), and with ``--calls`` the Python calls made while tracing and lowering, a count
that does not depend on the machine's load.  With ``--compile-cache DIR`` run it twice: the second run's
compile is a load from the cache, and what is left is the tracing and lowering that no cache skips
(docs/performance.md).  ``run.vision_kernels=fused`` traces the GPU's program on any machine.
"""

from __future__ import annotations

import argparse
import sys
import time

import jax
import numpy as np
from pushvs_jax.compile_cache import configure_compile_cache
from pushvs_jax.loop import batched_rollout
from pushvs_jax.study.build import params_for_rows, params_from_config, settings_from_config
from pushvs_jax.study.config import load_config
from pushvs_jax.study.sweep import design


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--backend", choices=["ideal", "mjx"], default="ideal")
    ap.add_argument("--config", default=None, help="a sweep config: its `pushvs run` program (default: reproduce-paper's)")
    ap.add_argument("--optimize", default=None, metavar="CONFIG", help="`pushvs optimize`'s gradient program of CONFIG")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key")
    ap.add_argument("--batch", type=int, default=8, help="rows of the sweep in the traced batch (with --config)")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--no-compile", action="store_true", help="trace and lower only")
    ap.add_argument("--calls", action="store_true", help="also count the Python calls of tracing and of lowering")
    ap.add_argument("--compile-cache", default="off", metavar="DIR|off")
    args = ap.parse_args()
    configure_compile_cache(args.compile_cache)
    if args.optimize is not None:
        fn, params, what, style = _optimize_program(args.optimize, args.set)
    else:
        fn, params, what, style = _rollout_program(args)
    for _ in range(args.repeats):
        jax.clear_caches()
        t0 = time.process_time()
        traced = fn.trace(*params)
        t1 = time.process_time()
        lowered = traced.lower()
        t2 = time.process_time()
        compiled = "" if args.no_compile else f", compile {_timed(lowered.compile):.2f} s"
        print(f"{what}, {style} kernels: trace {t1 - t0:.2f} s, lower {t2 - t1:.2f} s{compiled}", flush=True)
    if args.calls:
        jax.clear_caches()
        n_trace, traced = _counted(lambda: fn.trace(*params))
        n_lower, _ = _counted(traced.lower)
        print(f"{what}: {n_trace} Python calls tracing, {n_lower} lowering")


def _optimize_program(path: str, sets: list[str]):
    """``pushvs optimize``'s compiled function (objective and gradient) and its arguments."""
    import jax.numpy as jnp
    from pushvs_jax.study import optimize
    from pushvs_jax.study.build import gains_from_config

    cfg = load_config(path, sets)
    problem = optimize.build_problem(cfg)
    route = optimize.resolve_route(cfg)
    u0 = jnp.asarray(optimize.u_from_gains(gains_from_config(cfg, dtype=None), cfg), problem.train.start.dtype)
    fn = optimize.value_and_grad_fn(problem, route)
    return fn, (u0, problem.train), f"{path} ({route} gradient)", problem.settings.vision_kernels


def _rollout_program(args):
    """The rollout program of reproduce-paper or of a sweep config, and its arguments."""
    if args.config is None:
        cfg = load_config(None, [f"run.backend={args.backend}", *args.set], backend_presets=True)
        settings, params = settings_from_config(cfg, record=True), params_from_config(cfg)
    else:
        cfg = load_config(args.config, args.set)
        settings, base = settings_from_config(cfg, record=False), params_from_config(cfg)
        keys, values, case = design(cfg)
        params = params_for_rows(cfg, base, keys, values, case, np.arange(args.batch) % len(case))
    what = args.config or f"reproduce-paper ({args.backend})"
    return batched_rollout(settings), (params,), what, settings.vision_kernels


def _timed(f) -> float:
    t0 = time.process_time()
    f()
    return time.process_time() - t0


def _counted(f):
    """(Python and builtin calls made by ``f()``, its value)."""
    n = [0]

    def count(frame, event, arg):
        if event in ("call", "c_call"):
            n[0] += 1

    sys.setprofile(count)
    try:
        value = f()
    finally:
        sys.setprofile(None)
    return n[0], value


if __name__ == "__main__":
    main()
