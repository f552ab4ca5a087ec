"""Ctrl-C at random moments of `pushvs run`: never a crash, never ignored, never a broken chunk.

    python benchmarks/ctrl_c_stress.py --tries 30 --work DIR

Each try starts ``pushvs run CONFIG --out DIR/run`` (the same directory every
time, so that each try resumes the last), waits a random time (0 to
``--max-wait-s``, which spans the start, the compile, the chunks and the
writes), sends SIGINT, and in one try of three a second SIGINT shortly after.
A try passes when the process ends within ``--grace-s`` with status 130 (or 0
if it had finished), never by a signal (a segfault is status -11), and every
chunk file in the directory loads whole.  At the end the run is completed and
its results compared, array by array, with an uninterrupted run of the same
config: resumed work must equal the work done in one go.
"""

from __future__ import annotations

import argparse
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


# `python -m pushvs_jax.cli`, with SIGINT handled as in a terminal: a shell starts background jobs with SIGINT
# ignored, and a process that inherits "ignored" keeps it (as Python does), which would make every try a no-op.
SIGINT_AS_IN_A_TERMINAL = ("import runpy, signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
                           "sys.argv[0] = 'pushvs'; runpy.run_module('pushvs_jax.cli', run_name='__main__')")


def _pushvs(config: str, out: Path, extra=()) -> list[str]:
    return [sys.executable, "-c", SIGINT_AS_IN_A_TERMINAL, "run", config, "--out", str(out), "--no-plots", "--no-progress",
            *extra]


def _check_chunks(run: Path) -> int:
    n = 0
    for f in sorted((run / "chunks").glob("chunk_*.npz")) if (run / "chunks").exists() else []:
        with np.load(f) as z:
            for k in z.files:
                z[k]  # reads and checks every array (a truncated file raises)
        n += 1
    return n


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "sweeps" / "smoke.toml"))
    ap.add_argument("--set", action="append", default=["sweep.samples=16", "sweep.chunk=16"], metavar="KEY=VALUE")
    ap.add_argument("--tries", type=int, default=30)
    ap.add_argument("--max-wait-s", type=float, default=25.0)
    ap.add_argument("--grace-s", type=float, default=30.0, help="a try that has not ended this long after SIGINT failed")
    ap.add_argument("--work", default="out/ctrl_c_stress")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rng = random.Random(args.seed)
    work = Path(args.work)
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    extra = [a for s in args.set for a in ("--set", s)]
    failures = 0
    counts = {"interrupted": 0, "finished": 0, "finished early": 0}
    for i in range(args.tries):
        run = work / "run"
        proc = subprocess.Popen(_pushvs(args.config, run, extra), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        wait = rng.uniform(0.0, args.max_wait_s)
        time.sleep(wait)
        double = rng.random() < 1 / 3
        sent = 0
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            sent = 1
            if double:
                time.sleep(rng.uniform(0.0, 0.5))
                if proc.poll() is None:
                    proc.send_signal(signal.SIGINT)
                    sent = 2
        t0 = time.monotonic()
        try:
            _, err = proc.communicate(timeout=args.grace_s)
            ended_s = time.monotonic() - t0
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
            ended_s = None
        try:
            chunks = _check_chunks(run)
            broken = None
        except Exception as e:  # a chunk that does not load
            chunks, broken = -1, f"{type(e).__name__}: {e}"
        rc = proc.returncode
        ok = ended_s is not None and rc in (0, 130) and broken is None
        counts["finished early" if sent == 0 else "finished" if rc == 0 else "interrupted"] += rc in (0, 130)
        failures += not ok
        what = {0: "finished before the SIGINT", 1: "SIGINT", 2: "SIGINT x2"}[sent]
        print(f"try {i + 1}: {what} after {wait:.1f} s -> status {rc}"
              f"{'' if ended_s is None else f' in {ended_s:.1f} s'}, {chunks} whole chunks"
              f"{'' if ok else '  FAILED ' + (broken or err.strip().splitlines()[-1] if err.strip() else str(broken))}",
              flush=True)
        if rc == 0:  # the run finished: start it over, so that later tries interrupt it again
            shutil.rmtree(run)
    # complete the interrupted run and compare it with one made in one go
    done = subprocess.run(_pushvs(args.config, work / "run", extra), capture_output=True, text=True)
    ref = subprocess.run(_pushvs(args.config, work / "reference", extra), capture_output=True, text=True)
    if done.returncode or ref.returncode:
        print(f"completing runs failed: {done.stderr[-500:]} {ref.stderr[-500:]}")
        return 1
    sys.path.insert(0, str(ROOT))
    from pushvs_jax import load_results

    a, b = load_results(work / "run"), load_results(work / "reference")
    same = sorted(a) == sorted(b) and all(np.array_equal(a[k], b[k], equal_nan=True) for k in a)
    print(f"{args.tries} tries: {failures} failed ({counts['interrupted']} stopped by Ctrl-C, {counts['finished']} finished "
          f"although signalled (the signal came after the last write), {counts['finished early']} finished before the "
          f"signal); the resumed run {'equals' if same else 'DIFFERS FROM'} the uninterrupted one")
    return 0 if failures == 0 and same else 1


if __name__ == "__main__":
    sys.exit(main())
