"""Runs that a hang cannot eat: call limits, stalled chunks that resume, Ctrl-C that stops cleanly."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest

from pushvs_jax import RolloutOutput, load_results
from pushvs_jax.runtime import Stalled, call_with_limit, jaxlib_lapack_deadlock, protected_write
from pushvs_jax.study import sweep as sweep_module
from pushvs_jax.study.config import loads_config
from pushvs_jax.study.sweep import ChunkStalled, run_sweep, stall_limit_s

ROOT = Path(__file__).resolve().parents[1]
# `python -m pushvs_jax.cli` with SIGINT handled as in a terminal: a test runner started as a background job
# passes SIGINT on as "ignored", and a Python process that inherits "ignored" keeps it.
SIGINT_AS_IN_A_TERMINAL = ("import runpy, signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
                           "sys.argv[0] = 'pushvs'; runpy.run_module('pushvs_jax.cli', run_name='__main__')")

SWEEP = """
[run]
horizon_s = 1.0
[sweep]
seed = 3
samples = 8
chunk = 2
[[cases]]
start = [4.0, -6.0, -50.0]
"""


def test_call_with_limit_returns_raises_and_stalls():
    assert call_with_limit(lambda: 41 + 1, limit_s=5.0, what="a sum") == 42
    with pytest.raises(ZeroDivisionError):
        call_with_limit(lambda: 1 / 0, limit_s=5.0, what="a division")
    release = threading.Event()
    t0 = time.monotonic()
    with pytest.raises(Stalled, match="a wait made no progress"):
        call_with_limit(lambda: release.wait(600), limit_s=0.5, what="a wait")
    release.set()
    # abandoned at its limit, not after the wait: a bound far from both, so that load cannot cross it
    assert time.monotonic() - t0 < 120.0


def test_stall_limit():
    assert stall_limit_s(1.0, 20.0, 120.0) == 120.0
    assert stall_limit_s(30.0, 20.0, 120.0) == 600.0
    assert stall_limit_s(30.0, None) is None and stall_limit_s(30.0, 0.0) is None


@pytest.mark.skipif(threading.current_thread() is not threading.main_thread(), reason="signals reach the main thread only")
def test_a_write_is_not_cut_short_by_ctrl_c():
    finished = []
    with pytest.raises(KeyboardInterrupt):
        with protected_write():
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(100):  # the handler runs between bytecodes: give it many
                time.sleep(0.001)
            finished.append(True)
    assert finished == [True]


def test_the_jaxlib_in_use_is_not_one_that_deadlocks():
    """The requirements exclude the jaxlib releases with the LAPACK deadlock (benchmarks/xla_cpu_hang.py)."""
    assert jaxlib_lapack_deadlock() is None


class _Summary(NamedTuple):
    converged: np.ndarray
    failure: np.ndarray


class _FakeRollout:
    """Stands in for the compiled rollout: instant, except chunk ``hang_at`` (a call that never returns)."""

    def __init__(self, hang_at, release):
        self.hang_at, self.release, self.calls = hang_at, release, 0

    def lower(self, p):
        return self

    def compile(self):
        return self

    def __call__(self, p):
        self.calls += 1
        if self.calls - 1 == self.hang_at:
            self.release.wait(600)
        n = p.start.shape[0]
        return RolloutOutput(_Summary(np.ones(n, bool), np.zeros(n, np.int32)), None, None)


def test_a_stalled_chunk_stops_the_run_and_the_rerun_finishes_it(tmp_path, monkeypatch):
    cfg = loads_config(SWEEP)
    release = threading.Event()
    fake = _FakeRollout(hang_at=2, release=release)
    monkeypatch.setattr(sweep_module, "batched_rollout", lambda settings: fake)
    out = tmp_path / "run"
    try:
        with pytest.raises(ChunkStalled) as e:
            # 3 s: far above an instant chunk even on a loaded machine (0.5 s was within reach of a slow thread start)
            run_sweep(cfg, out, progress=False, log=lambda m: None, stall_factor=20.0, stall_min_s=3.0)
    finally:
        release.set()
    msg = str(e.value)
    assert "chunk 2" in msg and "2 of 4 chunks are finished" in msg and "run the same command again" in msg
    assert sorted(p.name for p in (out / "chunks").iterdir()) == ["chunk_00000.npz", "chunk_00001.npz"]
    fake2 = _FakeRollout(hang_at=None, release=release)
    monkeypatch.setattr(sweep_module, "batched_rollout", lambda settings: fake2)
    run_sweep(cfg, out, progress=False, log=lambda m: None)
    assert fake2.calls == 2  # only the two missing chunks
    res = load_results(out)
    assert res["row"].tolist() == list(range(8)) and res["converged"].all()


def test_ctrl_c_during_the_compile_stops_at_once(tmp_path):
    """The first Ctrl-C stops `pushvs run` within seconds, even in the middle of a compile, and cleanly."""
    cfg = tmp_path / "c.toml"
    cfg.write_text(SWEEP)
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-c", SIGINT_AS_IN_A_TERMINAL, "run", str(cfg), "--out", str(out), "--no-plots"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path, env=env)
    # the run's progress lines are diagnostics, on stderr (logging): "pushvs run:" is logged just before the compile
    before: list[str] = []
    try:
        while not any("pushvs run:" in ln for ln in before):
            before.append(proc.stderr.readline())
            assert before[-1], before  # stderr ended before the line came
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        t0 = time.monotonic()
        out_text, err = proc.communicate(timeout=300)
    finally:
        proc.kill()
    err = "".join(before) + err
    assert proc.returncode == 130, err
    assert "pushvs run:" not in out_text, out_text
    assert "interrupted: the finished chunks are kept" in err
    # stopped in the compile, not after it: no chunk ran (the progress bar counts each one), none was written
    assert "rollouts/s" not in err, err
    assert not list((out / "chunks").glob("*.npz"))
    assert time.monotonic() - t0 < 60.0  # within a second as a rule; the bound leaves room for a loaded machine


def test_importing_the_package_leaves_xla_flags_alone():
    code = "import os; os.environ.pop('XLA_FLAGS', None); import pushvs_jax; print(repr(os.environ.get('XLA_FLAGS')))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0 and r.stdout.strip() == "None", r.stderr


def test_importing_the_package_starts_no_jax_backend():
    """XLA flags set after `import pushvs_jax` still take effect: the import built no array, started no backend."""
    code = ("import os; os.environ.pop('XLA_FLAGS', None); import pushvs_jax, jax; "
            "os.environ['XLA_FLAGS'] = '--xla_force_host_platform_device_count=3'; print(len(jax.devices('cpu')))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT,
                       env={k: v for k, v in os.environ.items() if k != "XLA_FLAGS"})
    assert r.returncode == 0 and r.stdout.strip() == "3", (r.stdout, r.stderr)


def test_on_host_runs_eager_calls_on_the_cpu_without_committing_their_arrays():
    import jax
    import jax.numpy as jnp

    from pushvs_jax.runtime import on_host

    with on_host():
        x = jnp.arange(3.0) * 2.0
    assert {d.platform for d in x.devices()} == {"cpu"}
    assert x.committed is False  # a compiled call on any device may take it as an input
    np.testing.assert_array_equal(np.asarray(jax.jit(lambda v: v + 1.0)(x)), [1.0, 3.0, 5.0])


def test_heartbeat_speaks_while_its_block_runs_and_stops_with_it():
    from pushvs_jax.runtime import heartbeat

    said: list[str] = []
    twice = threading.Event()

    def log(message):
        said.append(message)
        if len(said) >= 2:
            twice.set()

    with heartbeat("compiling the rollout", log, first_s=0.01, every_s=0.01):
        assert twice.wait(60), said  # a block that outlasts the first beat hears from it, and again
    n = len(said)
    assert not any(t.name.startswith("heartbeat:") for t in threading.enumerate())  # joined on the way out
    assert len(said) == n and all(m.startswith("compiling the rollout: still under way after ") for m in said)
    quiet: list[str] = []
    with heartbeat("a quick compile", quiet.append, first_s=600):
        pass
    assert quiet == []


# The `pushvs` program as its entry point runs it: exit handlers and weakref finalizers registered before the
# command (a temporary folder's cleanup among them), output buffered in a pipe, then `console()`.
CONSOLE = ("import atexit, sys, tempfile; keep = tempfile.TemporaryDirectory(); print(keep.name); "
           "atexit.register(print, 'exit handler ran'); sys.stdout.write('buffered, unflushed'); "
           "sys.argv = ['pushvs', *sys.argv[1:]]; from pushvs_jax.cli import console; console()")


@pytest.mark.parametrize("argv, status", [(["--version"], 0), (["no-such-command"], 2)])
def test_the_program_ends_with_its_status_after_its_exit_handlers_and_output(argv, status):
    """`console()` skips the interpreter's teardown but not what a process owes at exit: the exit status of
    `main` (or of argparse's SystemExit), the exit handlers, the finalizers, the buffered output."""
    r = subprocess.run([sys.executable, "-c", CONSOLE, *argv], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == status, (r.stdout, r.stderr)
    lines = r.stdout.splitlines()
    assert "exit handler ran" in r.stdout and "buffered, unflushed" in r.stdout, r.stdout
    assert not Path(lines[0]).exists(), f"the temporary folder {lines[0]} was not cleaned up"
    if status == 0:
        assert "pushvs_jax" in r.stdout
    else:
        assert "invalid choice: 'no-such-command'" in r.stderr
