"""The ``pushvs`` command line.

Bad input (a malformed config, an unknown key, an impossible value) is
reported as ``error: FILE: KEY: REASON`` with exit status 2, before any work.
"""

from __future__ import annotations

import argparse
import sys


def _demo(args) -> int:
    from .demo import vision_demo

    vision_demo(noise_px=args.noise_px, seed=args.seed)
    return 0


def _load(args):
    from .study.config import load_config

    overrides = list(args.set or [])
    if getattr(args, "backend", None):
        overrides.append(f"run.backend={args.backend}")
    return load_config(args.config, overrides)


def _reproduce(args) -> int:
    from .study.experiment import reproduce_paper

    cfg = _load(args)
    reproduce_paper(cfg, args.out, plot=not args.no_plots)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pushvs", description="Uncalibrated image-based pushing with two mobile robots, in JAX.")
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("demo", help="print a demonstration of the vision front-end on a synthetic scene")
    d.add_argument("--noise-px", type=float, default=0.5, help="pixel noise (standard deviation, px)")
    d.add_argument("--seed", type=int, default=0)
    d.set_defaults(func=_demo)

    r = sub.add_parser("reproduce-paper", help="the paper's three pushes: a table, figures, summary.json, trajectories.npz")
    r.add_argument("--backend", choices=["ideal", "mjx"], default=None, help="plant (default: the config's run.backend)")
    r.add_argument("--out", default="out/paper", help="output directory (default: out/paper)")
    r.add_argument("--config", default=None, help="experiment config (TOML; default: the built-in experiments/paper.toml)")
    r.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config key, e.g. camera.eye=[6,-14,9] (repeatable)")
    r.add_argument("--no-plots", action="store_true", help="skip the figures")
    r.set_defaults(func=_reproduce)
    return p


def main(argv=None) -> int:
    from .study.config import ConfigError
    from .study.experiment import BackendUnavailable

    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except BackendUnavailable as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
