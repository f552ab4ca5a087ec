"""Writing figures as PNG and PDF, in this process or several figures at once in worker processes.

One home for the files' format (resolution, metadata, the layout kept from the PNG for the PDF).  A large
map takes seconds to draw, almost all of it matplotlib's Python; several of them are written side by side by
workers, each a fresh Python that runs this file by path (``python -P figure_files.py``), so that it starts
with matplotlib alone (no JAX, no package import), and receives its figure pickled with the caller's rc
settings.  The files are the ones the caller would have written itself (tests/test_figure_files.py).  This
module imports nothing from the package for that reason.
"""

from __future__ import annotations

import logging
import os
import pickle
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

import matplotlib as mpl
from matplotlib.figure import Figure

__all__ = ["PARALLEL_MIN_BYTES", "PNG_DPI", "WORKERS_ENV", "figure_workers", "write_figure", "write_figures"]

PNG_DPI = 200
# A figure goes to a worker only when its pickle is at least this large: a worker's start (about 0.5 s:
# Python and matplotlib) is more than a small figure takes to write.
PARALLEL_MIN_BYTES = 1 << 20
WORKERS_ENV = "PUSHVS_FIGURE_WORKERS"  # the most figures written at once (1: all in this process)
_RC_SKIP = ("backend", "backend_fallback", "interactive")  # process settings, not the figure's look

_log = logging.getLogger(__name__)


def write_figure(fig: Figure, out_dir, name: str) -> list[str]:
    """Write ``fig`` as ``<out_dir>/<name>.png`` (:data:`PNG_DPI`) and ``.pdf`` (vector, fonts embedded).

    Returns the written paths (PNG, then PDF); ``out_dir`` None writes nothing.  The rc settings in force
    apply (as to ``Figure.savefig``).
    """
    if out_dir is None:
        return []
    os.makedirs(out_dir, exist_ok=True)
    paths = []
    # The layout (constrained, as a rule) is computed for the PNG and kept for the PDF: the positions are
    # fractions of the figure, the same at either resolution, and the second layout was a third of the time
    # that a many-panel map took to write.  The PDF is drawn with no layout engine at all, not a placeholder:
    # matplotlib draws a figure that has an engine, whatever it is, once more before it prints it (one draw
    # less a figure, the files byte for byte the same: docs/performance.md, "Around the rollouts").
    engine = fig.get_layout_engine()
    try:
        for ext in ("png", "pdf"):
            p = os.path.join(os.fspath(out_dir), f"{name}.{ext}")
            fig.savefig(p, dpi=PNG_DPI, facecolor="white", metadata=_metadata(ext))
            paths.append(p)
            if engine is not None:
                with mpl.rc_context({"figure.autolayout": False, "figure.constrained_layout.use": False}):
                    fig.set_layout_engine(None)  # None, not the engine these rc settings would name
    finally:
        if engine is not None:
            fig.set_layout_engine(engine)
    return paths


def _metadata(ext: str) -> dict:
    # Reproducible PDFs (no creation date) and a neutral creator string.
    if ext == "pdf":
        return {"Creator": "pushvs_jax.viz", "CreationDate": None}
    return {"Software": "pushvs_jax.viz"}


def figure_workers() -> int:
    """How many figures ``write_figures`` writes at once: ``$PUSHVS_FIGURE_WORKERS``, else the CPUs there are."""
    text = os.environ.get(WORKERS_ENV, "").strip()
    if text:
        try:
            n = int(text)
        except ValueError:
            raise ValueError(f"{WORKERS_ENV}={text!r}: expected a whole number of figures (1: no workers)") from None
        if n < 1:
            raise ValueError(f"{WORKERS_ENV}={text!r}: at least 1")
        return n
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def write_figures(
    figs: list[tuple[Figure, str]], out_dir, workers: int | None = None, min_bytes: int = PARALLEL_MIN_BYTES
) -> list[str]:
    """Write every ``(figure, name)`` of ``figs`` as ``write_figure`` does; returns the paths in their order.

    The large figures (a pickle of at least ``min_bytes``) are written by up to ``workers``
    processes at once (None: ``figure_workers()``), this one writing the first of them; the others, and every
    figure when there is one worker, a single large figure or a figure that cannot be pickled, here.  A
    worker that fails is named in the log and its figure written here instead.
    """
    if out_dir is None:
        return []
    workers = figure_workers() if workers is None else workers
    payloads: dict[int, bytes] = {}
    if workers > 1:
        rc = {k: v for k, v in mpl.rcParams.items() if k not in _RC_SKIP}
        for i, (fig, name) in enumerate(figs):
            try:
                blob = pickle.dumps((rc, fig, os.fspath(out_dir), name), protocol=pickle.HIGHEST_PROTOCOL)
            except Exception as e:  # an artist that does not pickle (a lambda formatter, say): written here
                _log.debug("figure %s does not pickle (%s: %s): written in this process", name, type(e).__name__, e)
                continue
            if len(blob) >= min_bytes:
                payloads[i] = blob
    away = sorted(payloads)[1:workers]  # the first large figure is this process's
    if not away:
        return [p for fig, name in figs for p in write_figure(fig, out_dir, name)]
    os.makedirs(out_dir, exist_ok=True)
    paths: dict[int, list[str]] = {}
    with ThreadPoolExecutor(len(away)) as pool:  # threads that wait on the workers
        running = {i: pool.submit(_in_worker, payloads[i]) for i in away}
        for i, (fig, name) in enumerate(figs):
            if i not in running:
                paths[i] = write_figure(fig, out_dir, name)
        for i, job in running.items():
            fig, name = figs[i]
            problem = job.result()
            if problem is None:
                paths[i] = [os.path.join(os.fspath(out_dir), f"{name}.{ext}") for ext in ("png", "pdf")]
            else:
                _log.warning("figure %s: its worker failed (%s); writing it here", name, problem)
                paths[i] = write_figure(fig, out_dir, name)
    return [p for i in range(len(figs)) for p in paths[i]]


def _in_worker(blob: bytes) -> str | None:
    """Run a worker on one pickled figure; None when it wrote the files, else what went wrong."""
    try:
        done = subprocess.run([sys.executable, "-P", os.path.abspath(__file__)], input=blob, capture_output=True, check=False)
    except OSError as e:
        return f"{type(e).__name__}: {e}"
    if done.returncode != 0:
        tail = done.stderr.decode(errors="replace").strip().splitlines()[-1:] or ["no message"]
        return f"exit status {done.returncode}: {tail[0]}"
    return None


def _serve() -> None:
    """The worker: one pickled ``(rc, figure, out_dir, name)`` on stdin, its files written."""
    rc, fig, out_dir, name = pickle.loads(sys.stdin.buffer.read())
    with mpl.rc_context(rc):
        write_figure(fig, out_dir, name)


if __name__ == "__main__":
    _serve()
