"""How large the ideal loop's traced program is, and where: its jaxpr's equations by function of the package.

    python benchmarks/jaxpr_size.py [--set KEY=VALUE ...] [--top 40]

Traces `pushvs reproduce-paper`'s ideal loop (summary only, 10 s, 3 rollouts) to a jaxpr and counts its
equations, the bodies of loops and calls included once each (as XLA compiles them), by the package's functions on
each equation's call stack (inclusive: an equation counts for every function it was traced under) and by the
innermost line.  Compile time grows with this size; it says which parts of a rollout to shrink for a shorter
compile (docs/performance.md, "Compiling on a CPU").
"""

from __future__ import annotations

import argparse
import collections
import dataclasses

import jax
import jax.extend as jex
from pushvs_jax.loop import batched_rollout
from pushvs_jax.study.build import settings_from_config
from pushvs_jax.study.config import load_config
from pushvs_jax.tools.bench import loop_params


def _subjaxprs(eqn):
    for v in eqn.params.values():
        for w in v if isinstance(v, (tuple, list)) else (v,):
            if isinstance(w, jex.core.ClosedJaxpr):
                yield w.jaxpr
            elif isinstance(w, jex.core.Jaxpr):
                yield w


def count(jaxpr, by_fn: collections.Counter, by_line: collections.Counter) -> int:
    total = 0
    for e in jaxpr.eqns:
        inner = list(_subjaxprs(e))
        if inner:
            total += sum(count(j, by_fn, by_line) for j in inner)
            continue
        total += 1
        tb = e.source_info.traceback
        frames = [f for f in (tb.frames if tb is not None else []) if "pushvs_jax" in f.file_name]
        if not frames:
            continue
        name = lambda f: f"{f.file_name.split('pushvs_jax/')[-1]}:{f.function_name}"
        by_line[f"{name(frames[0])}:{frames[0].line_num}"] += 1
        for k in {name(f) for f in frames}:
            by_fn[k] += 1
    return total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a config override (repeatable)")
    ap.add_argument("--top", type=int, default=40)
    args = ap.parse_args()
    cfg = load_config(None, ["run.horizon_s=10", *args.set], backend_presets=True)
    settings = dataclasses.replace(settings_from_config(cfg, record=False), record_every=0)
    jaxpr = jax.make_jaxpr(batched_rollout(settings))(loop_params(cfg, 3))
    by_fn: collections.Counter = collections.Counter()
    by_line: collections.Counter = collections.Counter()
    total = count(jaxpr.jaxpr, by_fn, by_line)
    print(f"jax {jax.__version__}; {args.set}: {total} equations")
    print("-- by function (inclusive)")
    for k, v in by_fn.most_common(args.top):
        print(f"{v:7d} {100 * v / total:5.1f} %  {k}")
    print("-- by innermost line")
    for k, v in by_line.most_common(args.top // 2):
        print(f"{v:7d}  {k}")


if __name__ == "__main__":
    main()
