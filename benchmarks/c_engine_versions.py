"""MuJoCo's C engine on the scene of the MJX plant, for whichever mujoco this interpreter imports.

    python benchmarks/c_engine_versions.py [--batch 2048] [--horizon-s 2] [--repeats 3] [--threads N]

Runs ``pushvs_jax.tools.bench.bench_c_engine`` (``mujoco.rollout`` over every CPU thread, the same scene,
settings and open-loop commands as ``pushvs bench``'s C-engine baseline, with its accuracy against a converged
solve) and prints one JSON line with the mujoco version.  Run it once per installed version on the same host
to compare versions (BENCHMARKS.md, "MuJoCo 3.17 against 4.1").
"""

from __future__ import annotations

import argparse
import json
import os

import mujoco

from pushvs_jax.study.config import load_config
from pushvs_jax.tools.bench import bench_c_engine


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=2048)
    ap.add_argument("--horizon-s", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args()
    cfg = load_config(None, ["run.backend=mjx"], backend_presets=True)
    r = bench_c_engine(cfg, args.batch, args.horizon_s, args.repeats, threads=args.threads)
    print(json.dumps({"mujoco": mujoco.__version__, "cpus": os.cpu_count(), **r}))


if __name__ == "__main__":
    main()
