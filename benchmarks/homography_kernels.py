"""The homography's kernels alone: a batch of ``estimate_homography`` calls and of the unrolled 8x8 Cholesky
solve, under one kernel style, timed and traced (the device's kernels by time).

    python benchmarks/homography_kernels.py --batch 65536 --style fused --trace DIR

Prints, for each of the two programs: compile time, the median of ``--repeats`` timed calls after a warm-up,
the rate in problems per second and, with ``--trace``, the kernels of one traced call with their share of the
device time and their launch count.  The points are 8 noisy views of a square (the loop's feature count), so
the program is the one a camera frame runs.  Run it at two commits (``PYTHONPATH`` at the other checkout) to
compare two versions of the vision's linear algebra.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np
from pushvs_jax.tools.bench import timed
from pushvs_jax.tools.profiling import trace_kernels
from pushvs_jax.vision import estimate_homography
from pushvs_jax.vision._linalg import cholesky_solve
from pushvs_jax.vision.kernels import kernel_style


def _problems(batch: int, points: int, seed: int):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 2.0 * np.pi, points, endpoint=False)
    src = np.stack([np.cos(t), np.sin(t)], axis=1) * 100.0 + 320.0
    H = np.eye(3) + rng.normal(scale=[[0.05, 0.05, 5.0], [0.05, 0.05, 5.0], [1e-4, 1e-4, 0.0]], size=(batch, 3, 3))
    hs = np.concatenate([src, np.ones((points, 1))], axis=1) @ np.swapaxes(H, 1, 2)
    dst = hs[..., :2] / hs[..., 2:] + rng.normal(scale=0.3, size=(batch, points, 2))
    a = rng.normal(size=(batch, 8, 10))
    spd = a @ np.swapaxes(a, 1, 2) / 10 + 0.1 * np.eye(8)

    def f32(x):
        return jnp.asarray(x, jnp.float32)

    return f32(np.broadcast_to(src, dst.shape)), f32(dst), f32(spd), f32(rng.normal(size=(batch, 8)))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batch", type=int, default=65536)
    ap.add_argument("--points", type=int, default=8)
    ap.add_argument("--style", default="auto", help="vision kernel style: auto, fused, fused-dlt, fused-barrier or library")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--trace", default=None, metavar="DIR", help="also trace one call of each and list its kernels")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    src, dst, spd, rhs = _problems(args.batch, args.points, args.seed)
    print(
        f"jax {jax.__version__} on {jax.devices()[0].device_kind}; batch {args.batch}, {args.points} points, style {args.style}"
    )
    with kernel_style(args.style):
        programs = {
            "estimate_homography": (jax.jit(jax.vmap(lambda s, d: estimate_homography(s, d).H)), (src, dst)),
            "cholesky_solve 8x8": (jax.jit(jax.vmap(lambda m, b: cholesky_solve(m, b)[0])), (spd, rhs)),
        }
        for name, (fn, fargs) in programs.items():
            t0 = time.perf_counter()
            compiled = fn.lower(*fargs).compile()
            comp = time.perf_counter() - t0
            run = timed(compiled, *fargs, repeats=args.repeats)[0]
            print(f"{name}: compile {comp:.2f} s, run {run * 1e3:.3f} ms, {args.batch / run:.3e} problems/s")
            if args.trace:
                tr = trace_kernels(compiled, fargs, f"{args.trace}/{name.split()[0]}", top=8)
                if tr["kernels"]:
                    print(f"  traced: {tr['launches']} launches, {tr['busy_us']:.1f} us busy ({tr['source']})")
                for k in tr["kernels"]:
                    print(f"  {k['share'] * 100:5.1f} %  {k['total_us']:9.1f} us  x{k['count']:<4d} {k['name']}")


if __name__ == "__main__":
    main()
