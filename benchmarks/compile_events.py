"""Where a ``pushvs`` command's compile time goes, by JAX's own compile events: tracing, lowering, XLA's
compile, and the persistent cache's retrieval (reading and deserialising a cached executable).

    python benchmarks/compile_events.py -- sensitivity experiments/optimize_gains.toml --set optimize.batch=2 --no-plots
    PUSHVS_COMPILE_CACHE=DIR python benchmarks/compile_events.py -- run sweeps/smoke.toml --no-plots --restart

The command (``pushvs``'s arguments) runs in this process; after it, one line per event: its count, its total
seconds and its longest.  Run it twice against one cache: the second run's compile is the warm one, and
``cache_retrieval_time_sec`` is what a warm compile cannot save (XLA loading the executable).  Events under 1 ms
are summed but not counted apart.
"""

from __future__ import annotations

import collections
import sys
import time

import jax
from timeline import command_after_dashes


def main(argv: list[str] | None = None) -> int:
    cmd = command_after_dashes(__doc__.splitlines()[0], argv, "pushvs's arguments")
    totals: dict[str, float] = collections.defaultdict(float)
    counts: dict[str, int] = collections.Counter()
    longest: dict[str, float] = collections.defaultdict(float)

    def listen(event: str, duration: float, **_) -> None:
        totals[event] += duration
        longest[event] = max(longest[event], duration)
        if duration >= 1e-3:
            counts[event] += 1

    jax.monitoring.register_event_duration_secs_listener(listen)
    from pushvs_jax.cli import main as pushvs

    t0 = time.perf_counter()
    rc = pushvs(cmd)
    wall = time.perf_counter() - t0
    print(f"\npushvs {' '.join(cmd)}: exit status {rc}, {wall:.2f} s in this process")
    print(f"{'event':<58} {'count':>6} {'total (s)':>10} {'longest (s)':>12}")
    for event in sorted(totals, key=totals.get, reverse=True):
        print(f"{event:<58} {counts[event]:>6} {totals[event]:>10.3f} {longest[event]:>12.3f}")
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
