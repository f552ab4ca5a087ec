"""The two pushing-point rules side by side, per shape, from a run of sweeps/shapes_margin*.toml.

    python sweeps/compare_rules.py out/sweeps/shapes_margin_full            # the ideal plant's run
    python sweeps/compare_rules.py out/sweeps/shapes_margin_mjx_full        # the MJX plant's run
    python sweeps/compare_rules.py RUN --rules offset,margin --against RUN2  # variants of two runs

For each shape (variants named SHAPE_offset and SHAPE_margin, on the same start poses) prints one Markdown row
per rule: the converged share with one binomial standard error, the share per start heading, the failures by
code, the starts that converge under this rule only (the discordant pairs) and a two-sided exact sign test on
them.  A shape whose pair of variants is not both complete is named and skipped.  ``--rules A,B`` compares the
variants SHAPE_A and SHAPE_B instead (any two suffixes); with ``--against RUN2`` the second one is read from
RUN2 (for instance an ablation run beside the shape sweep).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections import Counter
from pathlib import Path

import numpy as np
from pushvs_jax import load_results
from pushvs_jax.failures import FAILURE_NAMES

RULES = ("offset", "margin")


def sign_test_p(a: int, b: int) -> float:
    """Two-sided exact binomial test of a successes against b under p = 1/2."""
    n = a + b
    if n == 0:
        return 1.0
    k = min(a, b)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2**n
    return min(1.0, 2 * tail)


def _shapes(run: Path, rule: str) -> list[str]:
    names = sorted(p.name for p in run.iterdir() if p.is_dir())
    return [n[: -len(rule) - 1] for n in names if n.endswith(f"_{rule}")]


def _load(runs: tuple[Path, Path], shape: str, rules: tuple[str, str]):
    out = {}
    for run, rule in zip(runs, rules, strict=True):
        try:
            r = load_results(run / f"{shape}_{rule}")
        except Exception as e:  # an unfinished variant: say so, compare the others
            print(f"{shape}: {rule} not loadable ({e})", file=sys.stderr)
            return None
        order = np.lexsort((r["start.theta_deg"], r["start.y"], r["start.x"]))
        out[rule] = {k: np.asarray(r[k])[order] for k in ("converged", "failure", "start.x", "start.y", "start.theta_deg")}
    a, b = out[rules[0]], out[rules[1]]
    for k in ("start.x", "start.y", "start.theta_deg"):
        if a[k].shape != b[k].shape or not np.allclose(a[k], b[k]):
            print(f"{shape}: the two rules ran on different starts ({k}); skipped", file=sys.stderr)
            return None
    return out


def rows(run: Path, rules: tuple[str, str] = RULES, against: Path | None = None) -> list[str]:
    runs = (run, run if against is None else against)
    ra, rb = rules
    lines = [
        "| shape | rule | converged | per θ₀ | failures | converged under this rule only | sign test p |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for shape in _shapes(run, ra):
        res = _load(runs, shape, rules)
        if res is None:
            continue
        conv = {rule: res[rule]["converged"].astype(bool) for rule in rules}
        only = {ra: int(np.sum(conv[ra] & ~conv[rb])), rb: int(np.sum(conv[rb] & ~conv[ra]))}
        p = sign_test_p(only[ra], only[rb])
        thetas = np.unique(res[ra]["start.theta_deg"])
        for rule in rules:
            c, n = conv[rule], conv[rule].size
            rate = c.mean()
            se = math.sqrt(rate * (1 - rate) / n)
            per = " / ".join(f"{100 * c[res[rule]['start.theta_deg'] == t].mean():.0f}" for t in thetas)
            # no failure code and not converged: the run stopped outside the tolerance (or ran out of time)
            fails = Counter(
                FAILURE_NAMES[int(f)] if int(f) else "stopped_outside_tolerance"
                for f, ok in zip(res[rule]["failure"], c, strict=True)
                if not ok
            )
            ftxt = ", ".join(f"{k} {v}" for k, v in fails.most_common()) or "none"
            ptxt = ("< 1e-12" if p < 1e-12 else f"{p:.2g}") if rule == rb else ""
            lines.append(
                f"| {shape} | {rule} | {100 * rate:.1f} % ± {100 * se:.1f} (n = {n}) | {per} % | {ftxt} | {only[rule]} | {ptxt} |"
            )
        lines.append(f"<!-- {shape}: θ₀ = {', '.join(f'{t:g}' for t in thetas)} deg -->")
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="the run directory of a sweeps/shapes_margin*.toml study")
    ap.add_argument("--rules", default=",".join(RULES), help="the two variant suffixes to compare (default: offset,margin)")
    ap.add_argument("--against", type=Path, default=None, help="read the second suffix's variants from this run directory")
    args = ap.parse_args()
    rules = tuple(r.strip() for r in args.rules.split(","))
    if len(rules) != 2 or not all(rules) or rules[0] == rules[1]:
        print(f"error: --rules {args.rules!r}: give two different variant suffixes, as offset,margin", file=sys.stderr)
        return 2
    for d in (args.run, args.against):
        if d is not None and not d.is_dir():
            print(f"error: {d} is not a directory", file=sys.stderr)
            return 2
    print("\n".join(rows(args.run, (rules[0], rules[1]), args.against)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
