"""Write the golden outputs that tests/test_golden.py holds the code to (float64, so the comparison is tight).

    python tests/golden/make_golden.py OUT       # write the outputs of the code as it stands into OUT
    python tests/golden/make_golden.py --update  # ... into tests/golden/ (only for a change meant to alter results)

Three runs, each a command a user types:
  pushvs reproduce-paper                       the paper's three pushes, ideal plant, the whole 120 s horizon
  pushvs reproduce-paper --backend mjx         the same on the MJX plant, the first 2 s (and the ideal reference)
  pushvs run tests/golden/sweep.toml           12 rollouts: gains, friction and noise swept, noisy camera
and the first and the third again under the earlier semantics (LEGACY: the true pose stops the robots, pulling is
terminal), written as legacy_*: tests/golden/legacy/ holds what the code gave before the semantics changed,
recorded then and never rewritten by --update.
It enables x64 for its own process only, so call it as a script (the test runs it in a subprocess).

It also pins OpenBLAS's kernels (OPENBLAS_CORETYPE=Haswell, before NumPy or SciPy load it).  The CPU's LAPACK
calls (the vision's homography and the solver's factorisations, through SciPy's OpenBLAS) run kernels that
OpenBLAS picks by the CPU at run time: with AVX-512 it takes others than with AVX2, their sums round
differently, and over a 120 s closed loop that moved a result by 4e-9 (relative), past the 1e-9 the
comparison allows.  Haswell's kernels run on every x86-64 CPU with AVX2; the golden files were recorded
with them.  Elsewhere (another architecture) the variable is ignored.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
F64 = ["--set", 'run.dtype="float64"']
RUNS = {
    "paper_ideal": ["reproduce-paper", "--backend", "ideal", "--no-plots", *F64],
    "paper_mjx": ["reproduce-paper", "--backend", "mjx", "--no-plots", "--set", "run.horizon_s=2", *F64],
    "sweep": ["run", str(HERE / "sweep.toml"), "--no-plots", "--no-progress"],
}
# The earlier semantics, two keys away: the paper's reading of pulling, and the ground-truth stop.
LEGACY = ["--set", 'convergence.stop="ground_truth"', "--set", 'control.contact_semantics="strict"']
RUNS |= {f"legacy_{name}": [*RUNS[name], *LEGACY] for name in ("paper_ideal", "sweep")}


PINNED_ENV = {"JAX_ENABLE_X64": "1", "OPENBLAS_CORETYPE": "Haswell"}


def make(out: Path, legacy: bool = True) -> None:
    if "numpy" in sys.modules and os.environ.get("OPENBLAS_CORETYPE") != PINNED_ENV["OPENBLAS_CORETYPE"]:
        raise RuntimeError("make_golden: NumPy was loaded before OPENBLAS_CORETYPE was pinned; run it as a script")
    os.environ.update(PINNED_ENV)
    import numpy as np

    from pushvs_jax import load_results
    from pushvs_jax.cli import main

    out.mkdir(parents=True, exist_ok=True)
    work = out / "work"
    for name, args in RUNS.items():
        if name.startswith("legacy_") and not legacy:
            continue
        run_dir = work / name
        shutil.rmtree(run_dir, ignore_errors=True)
        rc = main([*args, "--out", str(run_dir)])
        if rc != 0:
            raise SystemExit(f"{name}: pushvs exited {rc}")
        if name.endswith("sweep"):
            res = load_results(run_dir)
            np.savez(out / f"{name}_results.npz", **{k: np.asarray(v) for k, v in res.items()})
            manifest = json.loads((run_dir / "manifest.json").read_text())
            keep = {k: manifest[k] for k in ("config_hash", "config")}  # the hash guards resumed runs: it must not drift
            (out / f"{name}_manifest.json").write_text(json.dumps(keep, indent=1, sort_keys=True))
        else:
            shutil.copy(run_dir / "summary.json", out / f"{name}.summary.json")
            shutil.copy(run_dir / "trajectories.npz", out / f"{name}.trajectories.npz")
    shutil.rmtree(work)


if __name__ == "__main__":
    if sys.argv[1:] == ["--update"]:
        make(HERE, legacy=False)
    elif len(sys.argv) == 2 and not sys.argv[1].startswith("-"):
        make(Path(sys.argv[1]))
    else:
        raise SystemExit(__doc__)
