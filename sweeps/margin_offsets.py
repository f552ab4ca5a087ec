"""The pushing points each start of a saved shape sweep began with, beside its outcome.

    python sweeps/margin_offsets.py sweeps/shapes_margin_mjx.toml out/sweeps/shapes_margin_mjx [--variant box_margin]

For every variant of the config (or the one named) re-runs the start of each rollout (the target image, the
calibration, the first image and the choice of the direction and the pushing points: ``loop.initial_view``, on
the saved design rows with their noise keys, so the very choice the sweep's rollouts made) and prints, per start,
the direction delta, the offset w (units of L) and, under the margin rule, its fraction of the half-width
available at delta, with the rollout's outcome from the saved chunks; then the means over the converged and the
lost starts.  It asks
what the rule chose where it failed (docs/shapes.md, "Both rules on the MJX plant").
"""

from __future__ import annotations

import argparse
import functools
import sys
from pathlib import Path

import numpy as np
from pushvs_jax.xla_flags import apply_cpu_compile_flags


def start_choice(settings, q):
    """One rollout's start as the loop runs it: (delta, the offset w, w over the half-width at delta)."""
    import jax.numpy as jnp
    from pushvs_jax.loop import start_view

    model, _ = start_view(q, settings)
    # "margin": the fraction chosen with delta.  "offset" asks for robots.offset_fraction of the half-width and
    # falls back to the clear candidate nearest it where that is not clear (contacts.pushing_points): its w is
    # the one used, its fraction not known here (NaN).
    fraction = model.choice.fraction if model.choice.fraction is not None else jnp.nan * model.pp.w
    return model.delta, model.pp.w, fraction


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", help="the sweep's config file")
    ap.add_argument("run", type=Path, help="its run directory")
    ap.add_argument("--variant", default=None, help="one variant only")
    args = ap.parse_args()
    apply_cpu_compile_flags()
    import jax
    from pushvs_jax import load_results
    from pushvs_jax.failures import FAILURE_NAMES
    from pushvs_jax.study.build import params_for_rows, params_from_config, settings_from_config
    from pushvs_jax.study.config import load_config
    from pushvs_jax.study.config.load import variant_configs

    cfg = load_config(args.config, [], backend_presets=True)
    variants = [(n, c) for n, c in variant_configs(cfg, args.config) if args.variant in (None, n)]
    if not variants:
        print(f"error: {args.config}: no variant named {args.variant!r}", file=sys.stderr)
        return 2
    for name, vcfg in variants:
        vdir = args.run if name is None else args.run / name
        try:
            res = load_results(vdir)
        except Exception as e:  # an unfinished variant: say so, go on with the others
            print(f"{name}: not loadable ({e})", file=sys.stderr)
            continue
        design = np.load(vdir / "design.npz")
        settings = settings_from_config(vcfg, record=False)
        rows = np.asarray(res["row"], np.int64)
        p = params_for_rows(vcfg, params_from_config(vcfg), list(design["axes"]), design["values"], design["case"], rows)

        delta, w, fraction = jax.jit(jax.vmap(functools.partial(start_choice, settings)))(p)
        delta, w, fraction = (np.asarray(a, np.float64) for a in (delta, w, fraction))
        conv = np.asarray(res["converged"], bool)
        print(
            f"{name}: control.pushing_points = {settings.pushing_points.value}, robots.offset_fraction = {settings.offset_fraction}"
        )
        print("| " + " | ".join([*design["axes"], "delta (deg)", "w (L)", "w / W", "outcome"]) + " |")
        print("|" + " --- |" * (len(design["axes"]) + 4))
        for i, r in enumerate(rows):
            vals = " | ".join(f"{v:g}" for v in design["values"][r])
            out = "converged" if conv[i] else FAILURE_NAMES[int(res["failure"][i])]
            print(f"| {vals} | {np.rad2deg(delta[i]):.1f} | {w[i]:.3f} | {fraction[i]:.2f} | {out} |")
        for label, sel in (("converged", conv), ("lost", ~conv)):
            txt = f"{fraction[sel].mean():.2f} over {int(sel.sum())}" if sel.any() else "none"
            print(f"  mean w / W, {label}: {txt}")
            print(f"  mean w (L), {label}: {w[sel].mean():.3f}" if sel.any() else f"  mean w (L), {label}: none")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
