"""Minimal reproducer of the XLA:CPU hang of jaxlib 0.10.0-0.11.0 (batched LAPACK calls deadlock).

    python benchmarks/xla_cpu_hang.py                 # one run: 30 calls of the minimal program
    python benchmarks/xla_cpu_hang.py --rollout       # the same with the package's rollout (a smoke-sweep chunk)
    benchmarks/xla_cpu_hang_loop.sh 200 --load        # 200 runs in a row beside a CPU-heavy process

The minimal program is two independent batched LAPACK calls in one jitted
function: ``eigh`` of a batch of 8x8 matrices (LAPACK syevd) and ``solve`` of
another (getrf + getrs).  On jaxlib 0.10.x each such call, once the batch holds
more than about 2e5 flops of work, splits the batch over XLA:CPU's intra-op
thread pool from inside a worker of that same pool and then blocks on a
counter until the pieces are done (``jax::ParallelBatchMap`` in
``jaxlib/cpu/lapack_kernels.cc``).  When concurrent LAPACK calls occupy every
worker of the pool (2 on a 2-core machine), no worker is left to run the
pieces: every thread waits on a futex and nothing runs.  Upstream turned the
batch splitting off in open-source builds after jax 0.11.0 ("Don't try to
parallelize LAPACK kernels in opensource builds", jax-ml/jax#36927).

Each call runs under a watchdog: a call that takes more than ``--limit-s``
prints ``HANG`` (with the native stacks if gdb is installed and ``--gdb`` is
given) and the process exits with status 3.  Exit status 0 means every call
finished.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time


def _watchdog(limit_s: float, what: str, gdb: bool):
    done = threading.Event()

    def watch():
        if done.wait(limit_s):
            return
        print(f"HANG: {what} did not finish in {limit_s:g} s", flush=True)
        if gdb:
            # gdb stops this process while it reads the stacks: its output goes to a file, not a pipe that
            # this (stopped) process would have to drain.
            with tempfile.TemporaryFile("w+") as f:
                subprocess.run(["gdb", "-p", str(os.getpid()), "-batch", "-ex", "thread apply all bt 20"],
                               stdout=f, stderr=subprocess.STDOUT, check=False)
                f.seek(0)
                dump = f.read()
            frames = [ln for ln in dump.splitlines() if "ParallelBatchMap" in ln or "lapack_" in ln]
            print("\n".join(frames) or dump[-4000:], flush=True)
        os._exit(3)

    threading.Thread(target=watch, daemon=True).start()
    return done


def minimal(batch: int, calls: int, limit_s: float, gdb: bool) -> None:
    import jax
    import jax.numpy as jnp

    @jax.jit
    def two_lapack_calls(a, b, x):
        w = jnp.linalg.eigh(a)[0]
        y = jnp.linalg.solve(b, x[..., None])[..., 0]
        return w.sum() + y.sum()

    k = jax.random.split(jax.random.PRNGKey(0), 3)
    a = jax.random.normal(k[0], (batch, 8, 8))
    a = a + a.transpose(0, 2, 1)
    b = jax.random.normal(k[1], (batch, 8, 8)) + 8.0 * jnp.eye(8)
    x = jax.random.normal(k[2], (batch, 8))
    for i in range(calls):
        done = _watchdog(limit_s, f"call {i} (batch {batch})", gdb)
        two_lapack_calls(a + i, b, x).block_until_ready()
        done.set()


def rollout(batch: int, calls: int, limit_s: float, gdb: bool) -> None:
    """The package's compiled rollout on a chunk of the smoke sweep (the program that hung in `pushvs run`)."""
    import jax
    import numpy as np

    from pushvs_jax.study.config import load_config
    from pushvs_jax.loop import batched_rollout
    from pushvs_jax.study.experiment import params_from_config, settings_from_config
    from pushvs_jax.study.sweep import design, params_for_rows

    here = os.path.dirname(os.path.abspath(__file__))
    cfg = load_config(os.path.join(here, "..", "sweeps", "smoke.toml"), overrides=[f"sweep.samples={batch}"])
    keys, values, case_idx = design(cfg)
    fn = batched_rollout(settings_from_config(cfg, record=False))
    base = params_from_config(cfg)
    for i in range(calls):
        rows = (i * batch + np.arange(batch)) % len(case_idx)
        p = params_for_rows(cfg, base, keys, values, case_idx, rows)
        done = _watchdog(limit_s, f"rollout chunk {i} (batch {batch})", gdb)
        jax.device_get(fn(p))
        done.set()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rollout", action="store_true", help="run the package's rollout instead of the minimal program")
    ap.add_argument("--batch", type=int, default=None, help="batch (default: 4096 minimal, 128 rollout)")
    ap.add_argument("--calls", type=int, default=None, help="calls per run (default: 30 minimal, 4 rollout)")
    ap.add_argument("--limit-s", type=float, default=None, help="a call slower than this is a hang (default: 20 s minimal, 120 s rollout)")
    ap.add_argument("--gdb", action="store_true", help="on a hang, print the native frames in LAPACK (needs gdb)")
    args = ap.parse_args(argv)
    import jax
    import jaxlib

    print(f"jax {jax.__version__}, jaxlib {jaxlib.__version__}, python {platform.python_version()}, "
          f"{os.cpu_count()} cores, XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}", flush=True)
    t0 = time.perf_counter()
    if args.rollout:
        rollout(args.batch or 128, args.calls or 4, args.limit_s or 120.0, args.gdb)
    else:
        minimal(args.batch or 4096, args.calls or 30, args.limit_s or 20.0, args.gdb)
    print(f"ok: every call finished ({time.perf_counter() - t0:.1f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
