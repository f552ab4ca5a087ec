"""How far the rectifier calibrated on noisy views puts phi_bar off, along the paper's pushes (docs/robust.md).

For each case, noise draw and setting (calibration views, frames averaged at rest), the target image and the
calibration views are taken with pixel noise, the rectifier is fused from them (``loop.rollout.calibrate``),
and phi_bar is read from *noise-free* images of the object at poses along the straight line from the start to
the target.  The error is then the rectifier's and the target image's alone, not the current frame's.

    python benchmarks/rectifier_bias.py [--sigma 1.0] [--draws 100]

Prints, per setting: the median and 90th percentile of |phi_bar error| over draws and poses (deg), and the
median of the per-draw mean error along the path (the part a filter cannot average away).
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np
from pushvs_jax.geometry import wrap
from pushvs_jax.loop.rollout import calibrate, make_eye, still
from pushvs_jax.study.build import params_from_config, settings_from_config
from pushvs_jax.study.config import load_config
from pushvs_jax.vision import image_state, normalise_points, normaliser


def phi_errors(cfg_overrides, sigma, draws, poses_per_case=12, seed=0):
    cfg = load_config(None, [*cfg_overrides, f"camera.noise_px={sigma}"])
    settings = settings_from_config(cfg, record=False)
    params = params_from_config(cfg)
    dtype = params.start.dtype
    s = jnp.linspace(0.0, 1.0, poses_per_case, dtype=dtype)

    def one(p, key):
        see = make_eye(p, settings)
        see_clean = make_eye(p._replace(noise_px=jnp.zeros_like(p.noise_px)), settings)
        k_t, k_c = jax.random.split(key)
        target_px, _ = still(see, settings.still_frames)(jnp.zeros(3, dtype), k_t)
        nrm = normaliser(target_px)
        tq = normalise_points(nrm, target_px)
        rect = calibrate(see, tq, nrm, k_c, settings, dtype)
        poses = p.start[None, :] * (1.0 - s[:, None])

        def read(pose):
            px, _ = see_clean(pose, key)
            st = image_state(tq, normalise_points(nrm, px), rect.T, 0.0, outline=settings.outline)
            return st.phi_bar

        phi = jax.vmap(read)(poses)
        return jnp.degrees(wrap(phi - poses[:, 2]))

    keys = jax.random.split(jax.random.PRNGKey(seed), draws)
    f = jax.jit(jax.vmap(jax.vmap(one, in_axes=(None, 0)), in_axes=(0, None)))
    return np.asarray(f(params, keys))  # (cases, draws, poses)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sigma", type=float, default=1.0)
    ap.add_argument("--draws", type=int, default=100)
    args = ap.parse_args()
    settings = [
        ("8 views, 1 frame (the paper)", []),
        ("8 views, 10 frames (first robust)", ["vision.still_frames=10"]),
        ("32 views, 10 frames", ["vision.still_frames=10", "rectifier.calibration_views=32"]),
        ("32 views, 30 frames (robust)", ["vision.still_frames=30", "rectifier.calibration_views=32"]),
        ("64 views, 30 frames", ["vision.still_frames=30", "rectifier.calibration_views=64"]),
    ]
    print(f"sigma = {args.sigma} px, {args.draws} draws, noise-free current images along each case's path")
    print(f"{'setting':32s} {'case':>5s} {'median |e|':>11s} {'p90 |e|':>9s} {'median |mean e|':>16s}  (deg)")
    for name, over in settings:
        err = phi_errors(over, args.sigma, args.draws)
        for c in range(err.shape[0]):
            e = err[c]
            print(
                f"{name:32s} {c:5d} {np.median(np.abs(e)):11.3f} {np.percentile(np.abs(e), 90):9.3f}"
                f" {np.median(np.abs(e.mean(axis=1))):16.3f}"
            )


if __name__ == "__main__":
    main()
