"""The four-point homography against the DLT in float32: the error of each against the true H.

    python benchmarks/four_point_accuracy.py [--sets 2000] [--spread 0.3] [--seed 0]

Random sets of four points in [-1, 1]^2 and true homographies H = I + N(0, spread^2) per entry (sets whose
points map near the line at infinity, |w| < 0.2, are left out), estimated in float32 by
``estimate_homography`` in the kernel styles "fused" (the closed form, ``solver="four-point"``) and
"fused-dlt" (the DLT's normal equations and two Gauss-Newton steps).  Prints, over the sets both call OK,
the largest entry-wise error of the unit-norm, sign-fixed estimate against the true H: median, 99th
percentile and largest; and whether the statuses agree (docs/performance.md, "The four-point homography").
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np
from pushvs_jax import HomographyStatus, estimate_homography
from pushvs_jax.vision import kernel_style


def unit(H):
    """H of unit Frobenius norm, its largest-magnitude entry positive (float64)."""
    H = np.asarray(H, float)
    H = H / np.linalg.norm(H, axis=(1, 2), keepdims=True)
    flat = H.reshape(len(H), -1)
    sign = np.sign(flat[np.arange(len(H)), np.abs(flat).argmax(1)])
    return H * sign[:, None, None]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sets", type=int, default=2000)
    ap.add_argument("--spread", type=float, default=0.3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    src = rng.uniform(-1, 1, (args.sets, 4, 2))
    H = np.eye(3) + rng.normal(0, args.spread, (args.sets, 3, 3))
    ph = np.einsum("bij,bnj->bni", H, np.concatenate([src, np.ones((args.sets, 4, 1))], -1))
    dst = ph[..., :2] / ph[..., 2:]
    front = (np.abs(ph[..., 2]) > 0.2).all(1)
    S, D = jnp.asarray(src, jnp.float32), jnp.asarray(dst, jnp.float32)
    truth = unit(H)
    status = {}
    for style in ("fused", "fused-dlt"):
        with kernel_style(style):  # traced (and so compiled) inside the style
            out = jax.jit(jax.vmap(lambda s, d: estimate_homography(s, d)))(S, D)
            err = np.abs(unit(out.H) - truth).max((1, 2))
        status[style] = np.asarray(out.status)
        ok = front & (status[style] == HomographyStatus.OK)
        e = err[ok]
        print(f"{style:10s} {ok.sum()} sets OK of {front.sum()}: error median {np.median(e):.3g}, "
              f"99th percentile {np.quantile(e, 0.99):.3g}, largest {e.max():.3g}")  # fmt: skip
    print(f"statuses agree on {np.mean(status['fused'] == status['fused-dlt']) * 100:.1f} % of the {args.sets} sets")


if __name__ == "__main__":
    main()
