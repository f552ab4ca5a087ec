"""The ideal loop's frame kernels side by side (``run.frame_kernel``): compile and run time of the batched rollout
for each, and how far their summaries are from the first one's.

    python benchmarks/frame_kernels.py [--config sweeps/million.toml] [--batch 65536] [--horizon-s 10]
        [--kernels xla lanes pallas] [--repeats 3] [--set KEY=VALUE ...]

For each kernel: the compile (``lower().compile()``, no compile cache), the median run of ``--repeats`` (the
summary back on the host), control steps per second (rollout-frames per second, as ``pushvs bench`` counts
them); then, against the first kernel, every summary field: the largest difference of a float field (equal infinities,
and NaN where both are NaN, count as equal) and the number of rollouts that differ in an integer or boolean field (outcome,
failure, phase).  ``--batch`` rows of the config's design, cycled.  ``--trace-only`` only traces and lowers each
kernel's rollout: whether a setting goes through the lane evaluator (an unknown primitive is an error naming it).
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import jax
import numpy as np
from pushvs_jax.loop import batched_rollout
from pushvs_jax.study.build import settings_from_config
from pushvs_jax.study.config import load_config
from pushvs_jax.study.sweep import design_batch
from pushvs_jax.tools.bench import timed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default="sweeps/million.toml")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--batch", type=int, default=65536)
    ap.add_argument("--horizon-s", type=float, default=10.0)
    ap.add_argument("--kernels", nargs="+", default=["xla", "lanes", "pallas"])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument(
        "--trace-only", action="store_true", help="only trace and lower each kernel's rollout (a check that it traces)"
    )
    args = ap.parse_args()

    cfg = load_config(args.config, [*args.set, f"run.horizon_s={args.horizon_s}"])
    p = jax.device_put(design_batch(cfg, args.batch))
    base = settings_from_config(cfg, record=False)
    dev = jax.devices()[0]
    print(f"device: {dev.device_kind} ({dev.platform}); jax {jax.__version__}; config {args.config} {' '.join(args.set)}")
    print(
        f"batch {args.batch}, horizon {args.horizon_s:g} s = {base.n_frames} frames, vision kernels {base.vision_kernels.value!r}"
    )
    summaries = {}
    for kernel in args.kernels:
        settings = dataclasses.replace(base, frame_kernel=kernel)
        if args.trace_only:
            t0 = time.perf_counter()
            batched_rollout(settings).lower(p)
            print(f"{kernel:8s} traced and lowered in {time.perf_counter() - t0:.1f} s", flush=True)
            continue
        t0 = time.perf_counter()
        compiled = batched_rollout(settings).lower(p).compile()
        t_compile = time.perf_counter() - t0
        t_run, out = timed(lambda compiled=compiled: jax.device_get(compiled(p).summary), repeats=args.repeats)
        steps = args.batch * base.n_frames / t_run
        print(
            f"{kernel:8s} compile {t_compile:7.1f} s   run {t_run:8.4f} s (median of {args.repeats})   {steps:.3g} control steps/s",
            flush=True,
        )
        summaries[kernel] = out
    if args.trace_only:
        return
    ref_name = args.kernels[0]
    ref = summaries[ref_name]
    for kernel in args.kernels[1:]:
        print(f"\n{kernel} against {ref_name}:")
        for field in ref._fields:
            a, b = np.asarray(getattr(ref, field)), np.asarray(getattr(summaries[kernel], field))
            if a.dtype.kind == "f":
                same = (a == b) | (np.isnan(a) & np.isnan(b))  # equal infinities and NaN where both are NaN
                diff = np.where(same, 0.0, np.abs(a.astype(np.float64) - b))
                print(f"  {field:24s} largest difference {np.max(diff) if diff.size else 0.0:.3g}"
                      f"{'' if np.array_equal(np.isnan(a), np.isnan(b)) else '  (NaN in different rollouts)'}")  # fmt: skip
            else:
                print(f"  {field:24s} {int(np.sum(a != b))} of {a.size} differ")


if __name__ == "__main__":
    main()
