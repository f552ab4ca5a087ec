"""Long device calls that can neither hang a run nor ignore Ctrl-C.

A compiled rollout is one call into XLA that Python cannot interrupt: while
it runs, the main thread sits in C++ and a Ctrl-C (or a watchdog) has no
say.  So long calls run in a worker thread and the calling thread only waits,
in short slices, where signals are delivered at once:

* ``call_with_limit(fn, limit_s=..., what=...)`` runs ``fn()`` and returns its
  result; past ``limit_s`` it raises ``Stalled`` (the call made no progress
  for that long), and on Ctrl-C it raises ``KeyboardInterrupt`` at once.  The
  abandoned call goes on in its (daemon) thread; its result is dropped.
* ``protected_write()`` is a context for a write that must not be cut short
  (a chunk being saved): a first Ctrl-C inside it waits for the write to
  finish and is raised after it; a second ends the process at once (the
  writes are atomic: a temporary file renamed into place, so even then no
  broken file is left).
* ``exit_now(code)`` flushes the standard streams and ends the process without
  the interpreter's teardown, which can crash while an abandoned XLA call
  is still running in another thread.  The ``pushvs`` command ends that way
  after an interrupt or a stall.
* ``on_host()`` is a context in which JAX's eager calls run on the host's CPU
  device: the few numbers of a config check or a figure (a projection, the
  pushing points of (23)-(26)), which op by op on a GPU cost a kernel compile
  and a launch per operation.  Arrays made there are not committed to the CPU:
  a compiled call on the GPU takes them as any input.

Signal handlers can only be set in the main thread: called from another
thread, ``protected_write`` is a plain context and ``call_with_limit`` waits
the same way (Ctrl-C then reaches whichever thread Python gives it to).
"""

from __future__ import annotations

import atexit
import contextlib
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from importlib.metadata import version
from typing import Any, TypeVar

__all__ = [
    "INTERRUPT_EXIT",
    "STALL_EXIT",
    "Stalled",
    "call_with_limit",
    "exit_now",
    "jaxlib_lapack_deadlock",
    "on_host",
    "protected_write",
    "wait_for_writes",
]

T = TypeVar("T")

STALL_EXIT = 3  # exit status of a command that aborted a stalled call
INTERRUPT_EXIT = 130  # exit status after Ctrl-C (128 + SIGINT), as shells report it

_WAIT_SLICE_S = 0.2
_writes = threading.Condition()  # guards _active_writes: protected writes in progress, in any thread
_active_writes = 0


@contextlib.contextmanager
def heartbeat(what: str, log: Callable[[str], Any], first_s: float = 30.0, every_s: float = 60.0) -> Iterator[None]:
    """While the block runs, say every so often that ``what`` is still under way (a compile that takes
    minutes should not look like a hang): ``log("<what>: still under way after N s ...")`` after ``first_s``,
    then every ``every_s`` seconds, from a daemon thread; nothing when the block ends sooner."""
    done = threading.Event()
    t0 = time.monotonic()

    def beat() -> None:
        wait = first_s
        while not done.wait(wait):
            log(f"{what}: still under way after {time.monotonic() - t0:.0f} s ...")
            wait = every_s

    thread = threading.Thread(target=beat, name=f"heartbeat: {what}", daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join()


def on_host() -> contextlib.AbstractContextManager:
    """A context that runs JAX's eager calls on the host's CPU device (the module docstring says why)."""
    import jax

    return jax.default_device(jax.local_devices(backend="cpu")[0])


class Stalled(RuntimeError):
    """A device call made no progress within its time limit (it was abandoned)."""


def call_with_limit(fn: Callable[..., T], *args: Any, limit_s: float | None, what: str) -> T:
    """``fn(*args)`` in a worker thread; the caller waits in short slices (so Ctrl-C is delivered at once).

    Args:
        fn: the call (a compile, a compiled rollout and its transfer to the host).
        *args: its arguments.
        limit_s: seconds after which the call counts as stalled; None for no limit.
        what: the call's name in the ``Stalled`` message ("chunk 3 of run DIR").

    Returns fn's result; re-raises its exception.  Raises ``Stalled`` past the
    limit and ``KeyboardInterrupt`` on Ctrl-C; either way the worker is
    abandoned (a call into XLA cannot be cancelled) and finishes or hangs on
    its own.
    """
    box: dict = {}
    done = threading.Event()

    def work():
        try:
            box["value"] = fn(*args)
        except BaseException as e:  # handed to the waiting thread
            box["error"] = e
        finally:
            done.set()

    worker = threading.Thread(target=work, name=f"pushvs: {what}", daemon=True)
    t0 = time.monotonic()
    worker.start()
    while not done.wait(_WAIT_SLICE_S):
        waited = time.monotonic() - t0
        if limit_s is not None and waited > limit_s:
            raise Stalled(f"{what} made no progress for {waited:.3g} s (limit {limit_s:.3g} s) and was abandoned")
    if "error" in box:
        raise box["error"]
    return box["value"]


@contextlib.contextmanager
def protected_write():
    """A write that a first Ctrl-C does not cut short (raised after it); a second Ctrl-C ends the process.

    In the main thread the context defers SIGINT itself; in any thread it
    counts as a write in progress for ``wait_for_writes``.
    """
    global _active_writes
    with _writes:
        _active_writes += 1
    try:
        if threading.current_thread() is not threading.main_thread():
            yield
        else:
            with _deferred_interrupt():
                yield
    finally:
        with _writes:
            _active_writes -= 1
            _writes.notify_all()


def wait_for_writes() -> None:
    """Wait until no protected write is in progress (in any thread); a Ctrl-C meanwhile ends the process."""

    def handler(signum, frame):
        os.write(2, b"\ninterrupted again: stopping now\n")
        os._exit(INTERRUPT_EXIT)

    previous = signal.signal(signal.SIGINT, handler) if threading.current_thread() is threading.main_thread() else None
    try:
        with _writes:
            while _active_writes:
                _writes.wait(_WAIT_SLICE_S)
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def _deferred_interrupt() -> Iterator[None]:
    pending: list[int] = []

    def handler(signum: int, frame: object) -> None:
        if pending:
            os.write(2, b"\ninterrupted again: stopping now\n")
            os._exit(INTERRUPT_EXIT)
        pending.append(signum)
        os.write(2, b"\ninterrupt: stopping after the file being written (Ctrl-C again to stop at once)\n")

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if pending:
        raise KeyboardInterrupt


def exit_now(code: int) -> None:
    """Flush stdout and stderr, then end the process at once (no interpreter teardown)."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:  # pragma: no cover - a closed stream
            pass
    os._exit(code)


def end_process(code: object) -> None:
    """End a finished command's process as ``sys.exit(code)`` would, less the interpreter's teardown.

    The exit handlers run (JAX's, multiprocessing's, ``weakref.finalize``'s: temporary folders, child
    processes) and the log and the streams are flushed; what is skipped is the teardown of every module and
    object that follows them: 0.7 s after a ``pushvs run`` on the 2-core CPU, 1.5 s on a GPU's host
    (BENCHMARKS.md, "Where a warm run's time goes"), paid after the work is done and written.  ``code``:
    ``SystemExit``'s (None is 0; anything else not an int is printed to stderr and is 1).
    """
    if code is None:
        status = 0
    elif isinstance(code, int):
        status = code
    else:
        print(code, file=sys.stderr)
        status = 1
    atexit._run_exitfuncs()  # what the interpreter itself calls first at exit (CPython's, since 2.x)
    logging.shutdown()
    exit_now(status)


def jaxlib_lapack_deadlock() -> str | None:
    """A warning if the installed jaxlib is one whose batched LAPACK kernels can deadlock on a CPU, else None.

    jaxlib 0.10.0 to 0.11.0 split a batched LAPACK call (eigh, solve,
    cholesky) over XLA:CPU's intra-op pool from inside that pool and block:
    concurrent calls that hold every worker wait forever
    (benchmarks/xla_cpu_hang.py).  The package's requirements exclude them.
    """
    try:
        v = version("jaxlib")
    except Exception:  # pragma: no cover - jaxlib not installed as a distribution
        return None
    if v.startswith("0.10.") or v == "0.11.0":
        return (
            f"jaxlib {v} can deadlock on a CPU in batched linear algebra (every thread waits, nothing runs; "
            "see benchmarks/xla_cpu_hang.py): install the package's requirements (jaxlib!=0.10.*,!=0.11.0)"
        )
    return None
