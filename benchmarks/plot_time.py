"""Time the figures and tables of a pose map (``viz.sweeps.plot_results``) on synthetic results.

The results have the shape ``load_results`` gives, on the grid of ``sweeps/million.toml``'s ``[sweep.full]``
(100 x 100 start positions) with ``--thetas`` headings (100: the 10^6-rollout map; 10: 10^5), outcomes
drawn at random from ``--seed``.  Prints the wall time of ``plot_results`` (reductions, drawing, PNG and
PDF, tables).  Run it at two commits to compare them:

    python benchmarks/plot_time.py --thetas 100 --out /tmp/plots
    python benchmarks/plot_time.py --thetas 100 --out /tmp/plots --profile 25   # and where the time goes

``--profile N`` runs ``plot_results`` under cProfile and prints its N most expensive calls by cumulative time.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time
from pathlib import Path

import numpy as np

from pushvs_jax.study.config import config_to_dict, full_size, loads_config
from pushvs_jax.study.sweep import Results, design
from pushvs_jax.viz.sweeps import plot_results


def synthetic(thetas: int, seed: int):
    text = Path("sweeps/million.toml").read_text()
    full_theta = '"start.theta_deg" = { linspace = [-60.0, 60.0, 100] }'
    assert full_theta in text, "sweeps/million.toml's [sweep.full] headings moved"
    cfg = full_size(loads_config(text.replace(full_theta, f'"start.theta_deg" = {{ linspace = [-60.0, 60.0, {thetas}] }}')))
    keys, values, case = design(cfg)
    n = len(case)
    rng = np.random.default_rng(seed)
    outcome = rng.choice(3, n, p=[0.5, 0.2, 0.3])
    failure = np.where(outcome == 2, rng.choice([3, 6, 8], n), 0).astype(np.int32)
    res = Results(
        converged=outcome == 0, failure=failure,
        final_pos_err=np.where(outcome == 0, rng.uniform(0.001, 0.04, n), rng.uniform(0.06, 3.0, n)),
        final_ori_err=np.radians(rng.uniform(0.05, 40.0, n)), t_converge=np.full(n, 40.0), t_failure=np.full(n, 20.0),
        delta=rng.uniform(-0.3, 0.3, n), rho0=np.full(n, 6.0), row=np.arange(n), case=case,
        outcome=outcome.astype(np.int32), failure_phase=np.where(outcome == 2, rng.choice([1, 2], n), 0).astype(np.int32),
        t_stop=np.full(n, 35.0), strict_converged=outcome == 0, strict_failure=failure,
    )  # fmt: skip
    for j, k in enumerate(keys):
        res[k] = values[:, j]
    res.manifest = {"axes": keys, "config": config_to_dict(cfg)}
    return res, cfg


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--thetas", type=int, default=100, help="headings of the grid (100: 10^6 rollouts)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True, help="directory for the figures")
    ap.add_argument("--profile", type=int, default=0, metavar="N", help="print the N most expensive calls (cProfile)")
    args = ap.parse_args()
    res, cfg = synthetic(args.thetas, args.seed)
    prof = cProfile.Profile() if args.profile else None
    t0 = time.perf_counter()
    if prof is not None:
        prof.enable()
    plot_results({None: res}, cfg, args.out, log=lambda *_: None)
    if prof is not None:
        prof.disable()
    print(f"{len(res['case'])} rollouts: plot_results {time.perf_counter() - t0:.1f} s" + (" (under cProfile)" if prof else ""))
    if prof is not None:
        pstats.Stats(prof).sort_stats("cumulative").print_stats(args.profile)


if __name__ == "__main__":
    main()
