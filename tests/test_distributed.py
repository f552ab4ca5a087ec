"""`pushvs run` as several processes on jax.distributed (docs/distributed.md): local CPU processes on the
loopback address (gloo), merged results against one process bit for bit in float64, and a resume after one
process is killed mid-run.

The three runs that compile share one persistent compile cache in a module directory (the one-process
reference fills it, the processes of the group load it), so each process pays the trace and a cache load,
not a compile.
"""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pushvs_jax import load_results

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.xdist_group("distributed")

# 2 cases x 2 k_alpha x 3 samples = 12 rollouts in 6 chunks of 2
SWEEP = """
[run]
horizon_s = 40.0  # chunks of a second or so: the kill lands inside one
dtype = "float64"
[sweep]
seed = 5
samples = 3
chunk = 2
[sweep.axes]
"gains.k_alpha" = [0.5, 0.8]
"object.mu_c" = { uniform = [0.4, 0.9] }
"camera.noise_px" = { uniform = [0.0, 0.2] }
[[cases]]
start = [4.0, -6.0, -50.0]
[[cases]]
start = [-3.0, -8.0, 40.0]
"""
N_CHUNKS = 6
WRITTEN = re.compile(r"^chunk (\d+) written", re.M)
RUN_S = 300  # each subprocess's own time limit


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env() -> dict:
    env = dict(os.environ, JAX_ENABLE_X64="1", PYTHONUNBUFFERED="1")
    env.pop("XLA_FLAGS", None)  # one CPU device per process
    for k in ("PUSHVS_COORDINATOR", "PUSHVS_NUM_PROCESSES", "PUSHVS_PROCESS_ID", "SLURM_NTASKS", "SLURM_PROCID"):
        env.pop(k, None)
    return env


def _command(cfg: Path, out: Path, cache: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "pushvs_jax.cli", "-v", "run", str(cfg), "--out", str(out), "--no-plots",
            "--no-progress", "--compile-cache", str(cache), *extra]


def _group(cfg: Path, out: Path, cache: Path, n: int, logs: Path, *extra: str) -> list[subprocess.Popen]:
    port = _free_port()
    procs = []
    for i in range(n):
        flags = ("--coordinator", f"127.0.0.1:{port}", "--num-processes", str(n), "--process-id", str(i), *extra)
        log = open(logs / f"p{i}.log", "w")
        procs.append(subprocess.Popen(_command(cfg, out, cache, *flags), stdout=log, stderr=subprocess.STDOUT,
                                      env=_env(), cwd=ROOT))
        log.close()
    return procs


def _wait(procs, limit_s=RUN_S) -> list[int]:
    end = time.monotonic() + limit_s
    try:
        return [p.wait(timeout=max(1.0, end - time.monotonic())) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()


def _writes(*logs: Path) -> list[int]:
    """Every chunk written, as the -v logs of the runs say (one entry per write)."""
    return sorted(int(k) for log in logs for k in WRITTEN.findall(log.read_text()))


def _claims_of(out: Path, process: int) -> list[int]:
    """The chunks whose claim files name ``process``."""
    found = []
    for c in sorted((out / "chunks").glob("chunk_*.claim")) if (out / "chunks").exists() else []:
        try:
            if f'"process": {process},' in c.read_text():
                found.append(int(c.name[6:11]))
        except FileNotFoundError:  # released meanwhile
            pass
    return found


def _bit_equal(a, b) -> None:
    assert sorted(a) == sorted(b)
    for k in a:
        assert a[k].dtype == b[k].dtype and a[k].shape == b[k].shape, k
        assert a[k].tobytes() == b[k].tobytes(), f"{k} differs"  # bit for bit, NaNs included


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The one-process run (it fills the compile cache the groups load)."""
    base = tmp_path_factory.mktemp("distributed")
    cfg = base / "sweep.toml"
    cfg.write_text(SWEEP)
    cache, out = base / "cache", base / "one"
    r = subprocess.run(_command(cfg, out, cache), capture_output=True, text=True, env=_env(), cwd=ROOT, timeout=RUN_S)
    assert r.returncode == 0, r.stderr[-3000:]
    res = load_results(out)
    assert len(res["row"]) == 12 and "processes" not in res.manifest
    return cfg, cache, res


def test_two_processes_give_the_one_process_results_bit_for_bit(reference, tmp_path):
    cfg, cache, one = reference
    out = tmp_path / "two"
    codes = _wait(_group(cfg, out, cache, 2, tmp_path))
    logs = [tmp_path / "p0.log", tmp_path / "p1.log"]
    assert codes == [0, 0], "\n".join(f"--- {p}\n{p.read_text()[-3000:]}" for p in logs)
    res = load_results(out)
    _bit_equal(res, one)
    assert res.manifest["processes"] == 2 and len(res.manifest["devices"]) == 2
    assert _writes(*logs) == list(range(N_CHUNKS))  # every chunk once, by one process or the other
    text = [p.read_text() for p in logs]
    assert "process 1 of 2 (flags; coordinator 127.0.0.1:" in text[1] and "joined in" in text[1]
    assert "on 2 processes x 1 cpu device(s) each" in text[0]
    assert "converged" in text[0] and "process 0 prints the results" in text[1]
    assert not list((out / "chunks").glob("*.claim")) and not list((out / "chunks").glob("*.tmp"))


def test_a_killed_process_leaves_its_claim_and_the_rerun_finishes_its_work(reference, tmp_path):
    cfg, cache, one = reference
    out, first, second = tmp_path / "run", tmp_path / "first", tmp_path / "second"
    first.mkdir()
    second.mkdir()
    procs = _group(cfg, out, cache, 2, first, "--heartbeat-timeout-s", "10")
    try:
        end = time.monotonic() + RUN_S
        while not (held := _claims_of(out, 1)):  # process 1 has claimed its first chunk (and is compiling it) ...
            assert procs[1].poll() is None and time.monotonic() < end, (first / "p1.log").read_text()[-3000:]
            time.sleep(0.05)
        procs[1].kill()  # ... and is killed in it
        procs[1].wait()
        codes = _wait(procs[:1])
    finally:
        _wait(procs, 1)
    log0 = (first / "p0.log").read_text()
    assert codes == [3], log0[-3000:]  # process 0 finished what it could and says what is missing
    assert "process(es) 1 of 2 stopped before finishing: 1 of 6 chunks are missing" in log0, log0[-3000:]
    assert "run the same command again" in log0
    done = {k: chunk.stat().st_mtime_ns for k in range(N_CHUNKS)
            if (chunk := out / "chunks" / f"chunk_{k:05d}.npz").exists()}
    assert len(done) == N_CHUNKS - 1 and held[0] not in done
    assert _claims_of(out, 1) == held  # the state on disk: the dead process's claim, naming it
    codes = _wait(_group(cfg, out, cache, 2, second))
    assert codes == [0, 0], (second / "p0.log").read_text()[-3000:]
    _bit_equal(load_results(out), one)
    writes = _writes(first / "p0.log", first / "p1.log", second / "p0.log", second / "p1.log")
    assert writes == list(range(N_CHUNKS)), writes  # nothing lost, nothing computed twice
    assert {k: (out / "chunks" / f"chunk_{k:05d}.npz").stat().st_mtime_ns for k in done} == done
    assert f"{len(done)} chunks already done" in (second / "p0.log").read_text()
    assert not list((out / "chunks").glob("*.claim"))  # the stale claim was taken over and released


def test_a_process_id_out_of_range_and_a_silent_coordinator_are_named(tmp_path):
    cfg = tmp_path / "sweep.toml"
    cfg.write_text(SWEEP)
    flags = ("--coordinator", f"127.0.0.1:{_free_port()}", "--num-processes", "2")
    r = subprocess.run(_command(cfg, tmp_path / "o", tmp_path / "c", *flags, "--process-id", "2"),
                       capture_output=True, text=True, env=_env(), cwd=ROOT, timeout=RUN_S)
    assert r.returncode == 2 and "--process-id=2 is out of range for --num-processes=2" in r.stderr, r.stderr[-2000:]
    r = subprocess.run(_command(cfg, tmp_path / "o", tmp_path / "c", *flags, "--process-id", "1",
                                "--coordinator-timeout-s", "3"),
                       capture_output=True, text=True, env=_env(), cwd=ROOT, timeout=RUN_S)
    assert r.returncode == 2, r.stderr[-2000:]
    assert f"the coordinator {flags[1]} did not answer within 3 s" in r.stderr, r.stderr[-2000:]
    assert not (tmp_path / "o").exists()


def test_the_group_comes_from_the_environment_or_slurm():
    from pushvs_jax.study.cluster import ClusterError, DistributedSpec, resolve_spec

    assert resolve_spec(env={}) is None
    env = {"PUSHVS_COORDINATOR": "h:1234", "PUSHVS_NUM_PROCESSES": "4", "PUSHVS_PROCESS_ID": "3"}
    assert resolve_spec(env=env) == DistributedSpec("h:1234", 4, 3, "environment")
    assert resolve_spec("a:1", 2, 0, env=env) == DistributedSpec("a:1", 2, 0, "flags")  # flags win
    assert resolve_spec(env={"SLURM_NTASKS": "8", "SLURM_PROCID": "5"}) == DistributedSpec(None, 8, 5, "SLURM")
    assert resolve_spec(env={"SLURM_NTASKS": "1", "SLURM_PROCID": "0"}) is None  # one task: one process
    with pytest.raises(ClusterError, match="PUSHVS_PROCESS_ID not set"):
        resolve_spec(env={"PUSHVS_COORDINATOR": "h:1", "PUSHVS_NUM_PROCESSES": "2"})
    with pytest.raises(ClusterError, match="HOST:PORT"):
        resolve_spec("nohost", 2, 0, env={})
    with pytest.raises(ClusterError, match="give all three"):
        resolve_spec(None, 2, 0, env={})
