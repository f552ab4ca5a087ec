"""The ``pushvs`` command line."""

from __future__ import annotations

import argparse
import sys


def _demo(args) -> int:
    from .demo import vision_demo

    vision_demo(noise_px=args.noise_px, seed=args.seed)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pushvs", description="Uncalibrated image-based pushing with two mobile robots, in JAX.")
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="print a demonstration of the vision front-end on a synthetic scene")
    d.add_argument("--noise-px", type=float, default=0.5, help="pixel noise (standard deviation, px)")
    d.add_argument("--seed", type=int, default=0)
    d.set_defaults(func=_demo)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
