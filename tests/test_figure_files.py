"""``viz.figure_files``: figures written by worker processes are the files this process writes."""

import hashlib
import logging

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter

from pushvs_jax.viz import figure_files
from pushvs_jax.viz.figure_files import write_figures
from pushvs_jax.viz.style import style


def _figures(unpicklable: bool = False):
    figs = []
    rng = np.random.default_rng(0)
    with style():
        for k in range(3):
            fig = Figure(figsize=(2.5, 2.0), layout="constrained")
            ax = fig.subplots()
            ax.pcolormesh(rng.uniform(size=(20, 20)), cmap="viridis")
            ax.set_title(f"map {k}")
            if unpicklable and k == 1:
                ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.0f} m"))
            figs.append((fig, f"fig{k}"))
    return figs


def _digests(paths):
    return [hashlib.sha256(open(p, "rb").read()).hexdigest() for p in paths]


def test_workers_write_the_same_files_in_the_same_order(tmp_path):
    here = write_figures(_figures(), tmp_path / "here", workers=1)
    away = write_figures(_figures(), tmp_path / "away", workers=3, min_bytes=0)
    assert [p.split("/")[-1] for p in away] == [f"fig{k}.{e}" for k in range(3) for e in ("png", "pdf")]
    assert _digests(away) == _digests(here)


def test_a_figure_that_does_not_pickle_or_a_failing_worker_is_written_here(tmp_path, monkeypatch):
    here = write_figures(_figures(unpicklable=True), tmp_path / "here", workers=1)
    away = write_figures(_figures(unpicklable=True), tmp_path / "away", workers=3, min_bytes=0)
    assert _digests(away) == _digests(here)
    monkeypatch.setattr(figure_files.sys, "executable", "false")  # every worker exits at once, unsuccessfully
    records: list[logging.LogRecord] = []
    handler = logging.Handler(logging.WARNING)
    handler.emit = records.append  # type: ignore[method-assign]  # the package's logger may not propagate
    logger = logging.getLogger("pushvs_jax.viz.figure_files")
    logger.addHandler(handler)
    try:
        failed = write_figures(_figures(), tmp_path / "failed", workers=3, min_bytes=0)
    finally:
        logger.removeHandler(handler)
    assert _digests(failed) == _digests(write_figures(_figures(), tmp_path / "again", workers=1))
    text = "\n".join(r.getMessage() for r in records)
    assert "its worker failed" in text and "fig1" in text and "fig2" in text
