"""What `pushvs run` of the 10^6-rollout map costs besides its compile and rollouts, timed over a finished run.

    python benchmarks/finished_run_time.py --out DIR --repeats 5    # the command 5 times, then its stages once
    python benchmarks/finished_run_time.py --out DIR --profile 30   # and the stages' 30 costliest calls (cProfile)

1. The CPU-size run of ``sweeps/million.toml`` (1,000 real rollouts) into ``DIR/seed`` (kept: a later call
   reuses it).
2. A finished full-size run (``[sweep.full]``, 10^6 rollouts in chunks of 262,144) in ``DIR/full``: its
   manifest and design written by ``run_sweep`` itself (``max_chunks=0``), its chunks by ``write_chunk`` with
   the seed's per-rollout results repeated to 10^6 rows, so that the classes, failure codes and dtypes are
   those of real rollouts.
3. ``pushvs run sweeps/million.toml --full --out DIR/full --no-progress`` in a fresh process, timed from the
   command to its exit: the warm end-to-end run less its compile and rollouts (start-up, the chunks'
   checks, loading, the summary, the three figures and their tables).  Then the same stages in this process,
   each timed: ``run_study`` (finds every chunk done), ``load_study``, ``plot_study``.

It first times ``load_config`` of the config, the first in its process (parsing and the camera check).
Run it at two commits to compare them (``PYTHONPATH`` at the other checkout; a finished run already in
``DIR/full`` is kept, so a commit without ``write_chunk`` can time the same files).  The figures are written
by worker processes where there are several large ones (``$PUSHVS_FIGURE_WORKERS``, ``viz.figure_files``).
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import io
import os
import pstats
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from pushvs_jax.cli import full_sized
from pushvs_jax.loop.settings import Summary
from pushvs_jax.study.config import config_hash, load_config
from pushvs_jax.study.sweep import CHUNKS, load_results, load_study, run_study, run_sweep
from pushvs_jax.viz.sweeps import plot_study

CONFIG = "sweeps/million.toml"


def _pushvs(*args: str) -> tuple[list[str], dict[str, str]]:
    """The ``pushvs`` command line of the package this script imported, and its environment.

    ``python -m`` puts the working directory first on the module path, so a checkout there would shadow a
    package named by ``PYTHONPATH``; ``-P`` leaves it out and ``PYTHONPATH`` names this script's package.
    """
    import pushvs_jax

    home = str(Path(pushvs_jax.__file__).resolve().parents[1])
    path = os.pathsep.join([home, *filter(None, [os.environ.get("PYTHONPATH")])])
    return [sys.executable, "-P", "-m", "pushvs_jax.cli", *args], dict(os.environ, PYTHONPATH=path)


def seed_results(out: Path):
    """The CPU-size run's results (run here when ``out`` holds no finished run)."""
    try:
        return load_results(out)
    except (FileNotFoundError, ValueError):
        pass
    cmd, env = _pushvs("-q", "run", CONFIG, "--out", str(out), "--no-plots", "--no-progress")
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, env=env)
    return load_results(out)


def finished_full_run(seed, out: Path) -> int:
    """Write a finished full-size run into ``out`` from the seed's results (kept if there is one); its rollout count."""
    try:
        return len(load_results(out)["converged"])
    except (FileNotFoundError, ValueError):
        pass
    from pushvs_jax.study.sweep import write_chunk  # here: older commits can time a run written by this one

    cfg = full_sized(load_config(CONFIG, []), [])
    run_sweep(cfg, out, max_chunks=0, progress=False, log=lambda *_: None)  # the manifest and design, no rollout
    size, h = cfg.sweep.chunk, config_hash(cfg)
    with np.load(out / "design.npz") as z:
        n = len(z["case"])
    for k in range(-(-n // size)):
        rows = np.arange(k * size, min((k + 1) * size, n))
        summary = {f: np.resize(np.asarray(seed[f]), len(rows)) for f in Summary._fields}
        write_chunk(out / CHUNKS, k, summary, rows, h, wall_s=2.0, compile_s=0.0, peak_bytes=-1)
    return n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, help="directory for the seed run, the full run and its figures")
    ap.add_argument("--repeats", type=int, default=1, help="times to run the command")
    ap.add_argument("--profile", type=int, default=0, metavar="N", help="print the stages' N costliest calls (cProfile)")
    args = ap.parse_args()
    root = Path(args.out)
    t0 = time.perf_counter()
    load_config(CONFIG, [])  # the first in this process: what every command's start pays (the camera check's compiles)
    print(f"load_config({CONFIG!r}), the first in a process: {time.perf_counter() - t0:.2f} s")
    t0 = time.perf_counter()
    seed = seed_results(root / "seed")
    print(f"seed run ({len(seed['converged'])} rollouts): {time.perf_counter() - t0:.1f} s")
    full = root / "full"
    t0 = time.perf_counter()
    n = finished_full_run(seed, full)
    print(f"finished run of {n} rollouts in {full}: {time.perf_counter() - t0:.1f} s")

    cmd, env = _pushvs("-q", "run", CONFIG, "--full", "--out", str(full), "--no-progress")
    env["PUSHVS_COMPILE_CACHE"] = "off"
    walls = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, env=env)
        walls.append(time.perf_counter() - t0)
    each = ", ".join(f"{w:.1f}" for w in walls)
    print(f"`pushvs run {CONFIG} --full` over it, command to exit: median {np.median(walls):.1f} s ({each} s)")

    cfg = full_sized(load_config(CONFIG, []), [])
    prof = cProfile.Profile() if args.profile else None
    stages = {
        "run_study (every chunk done)": lambda: run_study(cfg, full, progress=False, log=lambda *_: None),
        "load_study": lambda: load_study(full),
        "plot_study": lambda: plot_study(full),
    }
    for name, stage in stages.items():
        t0 = time.perf_counter()
        if prof is not None:
            prof.enable()
        with contextlib.redirect_stdout(io.StringIO()):  # the summary table
            stage()
        if prof is not None:
            prof.disable()
        print(f"  {name}: {time.perf_counter() - t0:.1f} s" + (" (under cProfile)" if prof else ""))
    if prof is not None:
        pstats.Stats(prof).sort_stats("cumulative").print_stats(args.profile)


if __name__ == "__main__":
    main()
