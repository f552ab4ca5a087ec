"""Run every sweep of this folder and draw its figures (the figures of sweeps/README.md).

    python sweeps/run_all.py                      # CPU size, into out/sweeps/<name>
    python sweeps/run_all.py --full               # the [sweep.full] sizes (a GPU), into out/sweeps/<name>_full
    python sweeps/run_all.py --only noise gains   # some of them
    python sweeps/run_all.py --publish            # also copy each figure (PNG) and summary.md into sweeps/figures/

Each sweep is `pushvs run sweeps/<name>.toml` (resumable: run the same command
again after an interruption); `pushvs plot out/sweeps/<name>` redraws its
figures from the saved results.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
SWEEPS = ["pose_region", "camera", "friction", "gains", "rectifier", "noise"]


def main(argv=None) -> int:
    from pushvs_jax.cli import main as pushvs

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--full", action="store_true", help="run the [sweep.full] size of each sweep")
    ap.add_argument("--only", nargs="+", choices=SWEEPS, default=SWEEPS, help="which sweeps (default: all)")
    ap.add_argument("--out", default="out/sweeps", help="parent output directory (default: out/sweeps)")
    ap.add_argument("--publish", action="store_true", help="copy the PNG figures and summary.md into sweeps/figures/")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    for name in args.only:
        out = Path(args.out) / (name + ("_full" if args.full else ""))
        t0 = time.perf_counter()
        print(f"== {name} -> {out}", flush=True)
        cmd = ["run", str(HERE / f"{name}.toml"), "--out", str(out)] + (["--full"] if args.full else [])
        if args.no_progress:
            cmd.append("--no-progress")
        rc = pushvs(cmd)
        if rc != 0:
            print(f"{name}: pushvs run exited with {rc}", file=sys.stderr)
            return rc
        print(f"== {name}: {time.perf_counter() - t0:.0f} s", flush=True)
        if args.publish:
            dst = HERE / "figures"
            dst.mkdir(exist_ok=True)
            for png in sorted((out / "figures").glob("*.png")):
                shutil.copy(png, dst / png.name)
            shutil.copy(out / "figures" / "summary.md", dst / f"{name}_summary.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
