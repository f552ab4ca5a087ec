"""Step time of the MJX plant alone: ``python -m pushvs_jax.tools.mjx_step [--batch 1 64] [--cone elliptic] [--x64]``.

A symmetric push (both robots driving straight at 0.2 m/s), ``n_substeps``
physics steps per call of the plant's ``step``, batched by ``vmap`` over
randomised models; compile time apart, then the wall time per physics step
over ``calls`` calls.  ``pushvs bench`` measures the same physics inside and
outside the closed loop (its ``floor`` rows).  The timings go to stdout, the
progress lines to stderr through ``logging`` (``-q``: none, ``-v``: more).
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..sim.mjx_plant import init_state, load_model, put_model, randomize, step

__all__ = ["StepTiming", "main", "step_times"]

CONES = ("elliptic", "pyramidal")

# by name, not __name__: run as `python -m pushvs_jax.tools.mjx_step` this module is "__main__"
_log = logging.getLogger("pushvs_jax.tools.mjx_step")


class StepTiming(NamedTuple):
    """One batch size's timing."""

    batch: int
    compile_s: float
    ms_per_batched_step: float
    us_per_rollout_step: float
    rollout_steps_per_s: float


def step_times(batches=(1, 64), n_substeps: int = 10, calls: int = 20, **load_kw) -> list[StepTiming]:
    """Wall time per physics step of a symmetric push (after compilation), per batch size.

    Args:
        batches: batch sizes.
        n_substeps: physics steps per call of ``step``.
        calls: timed calls per batch size.
        **load_kw: ``load_model`` options (cone, iterations, ls_iterations, timestep).

    Returns:
        One :class:`StepTiming` per batch size.
    """
    mx = put_model(load_model(**load_kw))
    r = jnp.array([[-0.25, -0.4], [0.25, -0.4]], mx.geom_size.dtype)
    rows = []
    for b in batches:
        mb, ax = randomize(
            mx,
            jnp.full(b, 0.5),
            jnp.full(b, 0.6),
            jnp.array([1.0, 0.8, 0.5]),
            jnp.full(b, 10.0),
            jnp.full(b, 0.5),
            jnp.full(b, 1.5),
        )
        init = jax.jit(jax.vmap(lambda m: init_state(m, jnp.zeros(3), 0.0, r), in_axes=(ax,)))
        f = jax.jit(jax.vmap(lambda m, d, v: step(m, d, v, jnp.zeros(2), n_substeps), in_axes=(ax, 0, None)))
        d = init(mb)
        _log.info(f"mjx_step: batch {b}, compiling ...")
        t0 = time.perf_counter()
        d, _ = f(mb, d, jnp.full(2, 0.2))
        jax.block_until_ready(d)
        compile_s = time.perf_counter() - t0
        _log.debug(f"mjx_step: batch {b} compiled in {compile_s:.1f} s; timing {calls} calls of {n_substeps} steps")
        t0 = time.perf_counter()
        for _ in range(calls):
            d, _ = f(mb, d, jnp.full(2, 0.2))
        jax.block_until_ready(d)
        dt = (time.perf_counter() - t0) / (calls * n_substeps)
        rows.append(StepTiming(b, compile_s, dt * 1e3, dt * 1e6 / b, b / dt))
    return rows


def _log_to_stderr(level: int) -> None:
    """This tool's progress lines to stderr as plain messages at ``level`` (a second ``main`` replaces the handler)."""
    for h in list(_log.handlers):
        _log.removeHandler(h)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s"))
    _log.addHandler(handler)
    _log.setLevel(level)
    _log.propagate = False


def main(argv=None) -> None:
    """The command line: one line per batch size."""
    ap = argparse.ArgumentParser(prog="python -m pushvs_jax.tools.mjx_step", description="CPU/GPU step time of the MJX plant")
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 64])
    ap.add_argument("--cone", choices=CONES, default=None)
    ap.add_argument("--iterations", type=int, default=None)
    ap.add_argument("--ls-iterations", type=int, default=None)
    ap.add_argument("--timestep", type=float, default=None)
    ap.add_argument("--x64", action="store_true", help="float64 (the test suite's setting)")
    verbosity = ap.add_mutually_exclusive_group()
    verbosity.add_argument("-v", "--verbose", action="store_true", help="also print debugging diagnostics (to stderr)")
    verbosity.add_argument("-q", "--quiet", action="store_true", help="print only the timings, warnings and errors")
    a = ap.parse_args(argv)
    _log_to_stderr(logging.DEBUG if a.verbose else logging.WARNING if a.quiet else logging.INFO)
    if a.x64:
        jax.config.update("jax_enable_x64", True)
    kw = {"cone": a.cone, "iterations": a.iterations, "ls_iterations": a.ls_iterations, "timestep": a.timestep}
    print(f"device {jax.devices()[0].device_kind}, x64 {a.x64}, {kw}")
    for b, c, ms, us, sps in step_times(tuple(a.batch), **kw):
        print(
            f"batch {b:6d}: compile {c:5.1f} s, {ms:8.3f} ms per batched step, {us:8.2f} us per rollout-step, "
            f"{sps:10.0f} rollout-steps/s"
        )


if __name__ == "__main__":
    main()
