"""What the frame kernels give XLA to compile, and what a rollout's start costs against its frames.

    python benchmarks/lanes_program.py [--config sweeps/million.toml] [--batch 64] [--horizon-s 1] [--top 6]

1. For ``run.frame_kernel`` "xla" and "lanes" (the fused kernel style): the batched rollout's trace and lowering,
   XLA's compile, and the size of the optimized program (lines of HLO, fusions).
2. Operations per rollout (``frame_roofline.count_jaxpr``: loops by their lengths) of the rollout's start
   (``loop_start``'s carry) and of one frame, and the start's costliest parts by the path of jitted
   functions and loops they sit in (``scanN``: a loop of N trips).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections import Counter

import jax
import numpy as np
from frame_roofline import count_jaxpr, start_and_frame
from pushvs_jax.loop import batched_rollout
from pushvs_jax.study.build import settings_from_config
from pushvs_jax.study.config import load_config
from pushvs_jax.study.sweep import design_batch


def _by_path(jaxpr, path=(), times=1.0, out=None) -> Counter:
    """Elements computed per rollout, summed by the path of jitted functions and loops (dot_general: 2 M N K)."""
    out = Counter() if out is None else out
    for e in (jaxpr.jaxpr if hasattr(jaxpr, "consts") else jaxpr).eqns:
        name, p = e.primitive.name, e.params
        if name in ("pjit", "jit"):
            _by_path(p["jaxpr"], (*path, p.get("name", "?")), times, out)
        elif name == "scan":
            _by_path(p["jaxpr"], (*path, f"scan{p['length']}"), times * p["length"], out)
        elif name == "while":
            _by_path(p["body_jaxpr"], (*path, "while"), times, out)
        elif name == "cond":
            _by_path(p["branches"][-1], (*path, "cond"), times, out)
        elif any(k in p for k in ("call_jaxpr", "fun_jaxpr", "jaxpr")):
            _by_path(next(p[k] for k in ("call_jaxpr", "fun_jaxpr", "jaxpr") if k in p), (*path, name), times, out)
        else:
            n = sum(float(np.prod(v.aval.shape)) for v in e.outvars)
            if name == "dot_general":
                (lc, _), _ = p["dimension_numbers"]
                n *= 2 * float(np.prod([e.invars[0].aval.shape[d] for d in lc]))
            for d in range(1, min(len(path), 3) + 1):
                out[path[:d]] += n * times
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default="sweeps/million.toml")
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--horizon-s", type=float, default=1.0)
    ap.add_argument("--top", type=int, default=6)
    args = ap.parse_args()
    cfg = load_config(args.config, ["run.vision_kernels=fused", f"run.horizon_s={args.horizon_s}"])
    p = design_batch(cfg, args.batch)
    base = settings_from_config(cfg, record=False)
    print(
        f"device: {jax.devices()[0].device_kind}; jax {jax.__version__}; {args.config}, batch {args.batch}, {base.n_frames} frames"
    )
    for kernel in ("xla", "lanes"):
        s = dataclasses.replace(base, frame_kernel=kernel)
        t0 = time.perf_counter()
        lowered = batched_rollout(s).lower(p)
        t1 = time.perf_counter()
        text = lowered.compile().as_text()
        t2 = time.perf_counter()
        print(f"{kernel:6s} trace+lower {t1 - t0:5.1f} s  compile {t2 - t1:5.1f} s  optimized HLO {text.count(chr(10)):,} lines, "
              f"{text.count(' fusion('):,} fusions")  # fmt: skip

    one = jax.tree.map(lambda x: x[0], p)

    start, frame = start_and_frame(base)
    j_start = jax.make_jaxpr(start)(one)
    c_start, c_frame = count_jaxpr(j_start), count_jaxpr(jax.make_jaxpr(frame)(one))
    ops_start = c_start.flops + c_start.transcendentals
    ops_frame = c_frame.flops + c_frame.transcendentals - ops_start
    print(f"\nper rollout: the start {ops_start:,.0f} operations, a frame {ops_frame:,.0f} "
          f"(the start = {ops_start / ops_frame:,.0f} frames)")  # fmt: skip
    print("the start's costliest parts (elements computed, by path):")
    for path, n in _by_path(j_start).most_common(args.top):
        print(f"  {n:14,.0f}  {'/'.join(path)}")


if __name__ == "__main__":
    main()
