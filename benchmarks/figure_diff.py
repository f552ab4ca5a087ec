"""Two folders' PNG figures compared pixel by pixel: for each name in both, the share of pixels that differ and the
largest difference in a colour channel (of 255).

    python benchmarks/figure_diff.py BEFORE/figures AFTER/figures

E.g. the figures ``benchmarks/finished_run_time.py`` draws (``DIR/full/figures``) at two commits, copied aside
between them.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from PIL import Image


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before", type=Path)
    ap.add_argument("after", type=Path)
    args = ap.parse_args(argv)
    names = sorted({p.name for p in args.before.glob("*.png")} & {p.name for p in args.after.glob("*.png")})
    if not names:
        print(f"no PNG figure in both {args.before} and {args.after}", file=sys.stderr)
        return 2
    for name in names:
        a, b = (np.asarray(Image.open(d / name).convert("RGB"), dtype=int) for d in (args.before, args.after))
        if a.shape != b.shape:
            print(f"{name}: sizes differ, {a.shape[1]} x {a.shape[0]} against {b.shape[1]} x {b.shape[0]} px")
            continue
        d = np.abs(a - b).max(axis=-1)
        print(
            f"{name}: {a.shape[1]} x {a.shape[0]} px, {np.mean(d > 0):.2%} differ, {np.mean(d > 1):.2%} by more than 1; largest difference {d.max()}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
