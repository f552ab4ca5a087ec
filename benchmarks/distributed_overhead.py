"""The cost of running one sweep as 1, 2 and 4 local processes on jax.distributed (CPU, gloo, loopback).

    .venv/bin/python benchmarks/distributed_overhead.py [--processes 1 2 4] [--samples 16] [--horizon-s 20]

Each run is `pushvs -v run sweeps/smoke.toml` (its 6 starts x gains at --samples draws, chunks of 8) into a
fresh directory; the 1-process run fills a compile cache that the groups load, so the compile is paid once
and the figures below compare like with like.  Printed per process count: the wall time of the whole run
(launch to the last exit), the start-up (``jax.distributed.initialize`` until every process has joined), the
trace + cache load ("compile"), the median chunk time, process 0's end of run (from its last chunk to its
results: the wait for the others, leaving the group, reading the chunks back) and the merge alone
(``load_results`` of the directory, timed here).  On a 2-core machine 4 processes oversubscribe the cores.
"""

from __future__ import annotations

import argparse
import os
import re
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pushvs_jax import load_results  # noqa: E402


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _read(proc, lines):
    for line in proc.stdout:
        lines.append((time.monotonic(), line.rstrip("\n")))


def run(n: int, out: Path, cache: Path, sets: list[str]) -> dict:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.pop("XLA_FLAGS", None)
    cmd = [sys.executable, "-m", "pushvs_jax.cli", "-v", "run", str(ROOT / "sweeps" / "smoke.toml"), "--out", str(out),
           "--no-plots", "--no-progress", "--compile-cache", str(cache), *sets]
    port = _port()
    t0 = time.monotonic()
    procs, logs, readers = [], [], []
    for i in range(n):
        group = ["--coordinator", f"127.0.0.1:{port}", "--num-processes", str(n), "--process-id", str(i)] if n > 1 else []
        p = subprocess.Popen(cmd + group, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd=ROOT)
        lines: list = []
        t = threading.Thread(target=_read, args=(p, lines), daemon=True)
        t.start()
        procs.append(p)
        logs.append(lines)
        readers.append(t)
    codes = [p.wait(timeout=1800) for p in procs]
    wall = time.monotonic() - t0
    for t in readers:
        t.join()
    if any(codes):
        for i, lines in enumerate(logs):
            print(f"--- process {i} (exit {codes[i]})", *[x for _, x in lines[-30:]], sep="\n")
        raise SystemExit(f"{n} processes: a process failed")
    text = ["\n".join(x for _, x in lines) for lines in logs]
    chunk = [float(s) for t in text for s in re.findall(r"^chunk \d+ written \(\d+ rollouts, ([\d.]+) s\)", t, re.M)]
    joined = [float(s) for t in text for s in re.findall(r"joined in ([\d.]+) s", t)]
    compile_s = [float(s) for t in text for s in re.findall(r"\(compile ([\d.]+) s\)", t)]
    per_process = [len(re.findall(r"^chunk \d+ written", t, re.M)) for t in text]
    last_chunk = max(tm for tm, x in logs[0] if x.startswith("chunk ")) if per_process[0] else t0
    results = min(tm for tm, x in logs[0] if " rollouts, " in x and "converged" in x)
    m0 = time.perf_counter()
    res = load_results(out)
    merge = time.perf_counter() - m0
    return {
        "processes": n,
        "rollouts": len(res["row"]),
        "wall_s": wall,
        "startup_s": max(joined) if joined else 0.0,
        "compile_s": max(compile_s),
        "chunk_s": statistics.median(chunk),
        "chunks_per_process": per_process,
        "end_s": results - last_chunk,
        "merge_s": merge,
        "res": res,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--processes", type=int, nargs="+", default=[1, 2, 4])
    ap.add_argument("--samples", type=int, default=16, help="draws per grid point (smoke.toml has 6 grid points x cases)")
    ap.add_argument("--horizon-s", type=float, default=20.0)
    a = ap.parse_args()
    sets = ["--set", f"sweep.samples={a.samples}", "--set", f"run.horizon_s={a.horizon_s}"]
    with tempfile.TemporaryDirectory(prefix="pushvs-distributed-") as tmp:
        cache = Path(tmp) / "cache"
        run(1, Path(tmp) / "warm", cache, sets)  # fills the compile cache: every timed run below loads it
        rows = [run(n, Path(tmp) / f"p{n}", cache, sets) for n in a.processes]
    base = rows[0]["res"]
    import jax
    import jaxlib

    print(f"jax {jax.__version__}, jaxlib {jaxlib.__version__}, {os.cpu_count()} CPU cores, {base['row'].size} rollouts")
    print("procs  wall s  start-up s  compile s  chunk s  chunks/process  end s  merge s  same results")
    for r in rows:
        same = all(r["res"][k].tobytes() == base[k].tobytes() for k in base)
        print(f"{r['processes']:>5}  {r['wall_s']:6.1f}  {r['startup_s']:10.2f}  {r['compile_s']:9.1f}  {r['chunk_s']:7.2f}  "
              f"{'/'.join(map(str, r['chunks_per_process'])):>14}  {r['end_s']:5.2f}  {r['merge_s']:7.3f}  {same}")


if __name__ == "__main__":
    main()
