"""Do two codes give the same rollouts?  The per-rollout summaries of a config's first rows, field by field.

    PYTHONPATH=OLD python benchmarks/same_summaries.py run sweeps/million.toml old.npz --set run.horizon_s=30.0
    python benchmarks/same_summaries.py run sweeps/million.toml new.npz --set run.horizon_s=30.0
    python benchmarks/same_summaries.py compare old.npz new.npz

``run`` writes the summaries of the config's first ``--rows`` rows (one compiled batch, no trajectories);
``compare`` prints the fields that differ (NaN equal to NaN): none means bit for bit the same; for each that
differs, how many rows and the largest difference over the rollouts both runs call converged and over the others.
"""

from __future__ import annotations

import argparse

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="what", required=True)
    run = sub.add_parser("run")
    run.add_argument("config")
    run.add_argument("out")
    run.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    run.add_argument("--rows", type=int, default=64)
    cmp = sub.add_parser("compare")
    cmp.add_argument("a")
    cmp.add_argument("b")
    args = ap.parse_args()
    if args.what == "compare":
        a, b = np.load(args.a), np.load(args.b)
        differ = [f for f in a.files if f not in b.files or not np.array_equal(a[f], b[f], equal_nan=True)]
        print(f"{len(a['converged'])} rollouts, {len(a.files)} fields; differ: {differ or 'none'}")
        conv = np.asarray(a["converged"], bool) & np.asarray(b["converged"], bool)
        for f in differ:  # by how much: over the rollouts both call converged, and over the others
            if f not in b.files:
                continue
            d = np.abs(np.asarray(a[f], float) - np.asarray(b[f], float))
            rows = int(np.sum(~np.isclose(a[f], b[f], rtol=0, atol=0, equal_nan=True)))
            parts = [f"{name} max {np.nanmax(d[m]):.3g}" for name, m in (("converged", conv), ("others", ~conv))
                     if np.isfinite(d[m]).any()]  # fmt: skip
            print(f"  {f}: {rows} rows differ; " + ", ".join(parts))
        return
    from pushvs_jax.loop import batched_rollout
    from pushvs_jax.study.build import params_for_rows, params_from_config, settings_from_config
    from pushvs_jax.study.config import load_config
    from pushvs_jax.study.sweep import design

    cfg = load_config(args.config, args.set)
    settings, base = settings_from_config(cfg, record=False), params_from_config(cfg)
    keys, values, case = design(cfg)
    p = params_for_rows(cfg, base, keys, values, case, np.arange(args.rows) % len(case))
    out = batched_rollout(settings)(p)
    np.savez(args.out, **{f: np.asarray(getattr(out.summary, f)) for f in out.summary._fields})
    print(f"{args.out}: {args.rows} rollouts of {args.config}")


if __name__ == "__main__":
    main()
