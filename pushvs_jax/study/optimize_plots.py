"""Figures of ``pushvs optimize``: the loss curve, the gains over steps, before / after trajectories.

Built with :class:`matplotlib.figure.Figure` directly (no pyplot), in the style
of ``pushvs_jax.plots``; each figure is written as PNG and PDF into OUT/figures.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..plots import _COLOURS, _save, _style, box_outline

GAIN_NAMES = ("k_rho", "k_alpha", "k_phi", "k_omega")
GAIN_LABELS = (r"$k_\rho$", r"$k_\alpha$", r"$k_\phi$", r"$k_\omega$")


def plot_loss(history, summary, search, out_dir=None) -> Figure:
    with _style():
        fig = Figure(figsize=(5.0, 3.2), layout="constrained")
        ax = fig.add_subplot()
        n_train = summary["n_train"]
        x = (np.arange(len(history)) + 1) * n_train
        ax.plot(x, [r["objective"] for r in history], color=_COLOURS[0], label="gradient: training objective")
        if search:
            hs = np.asarray(search["history"], float)
            ax.plot((np.arange(len(hs)) + 1) * n_train, np.minimum.accumulate(hs), color=_COLOURS[1],
                    ls=(0, (5.0, 2.0)), label="random search: best so far")
        xe = x[-1] if len(x) else 1
        ax.plot([0], [summary["heldout_objective_initial"]], "o", color=_COLOURS[2], label="held-out, initial gains")
        ax.plot([xe], [summary["heldout_objective_final"]], "s", color=_COLOURS[2], label="held-out, optimised gains")
        ax.set_xlabel("rollouts used")
        ax.set_ylabel("objective J (s)")
        ax.set_yscale("log")
        ax.legend(fontsize="small")
        _save(fig, out_dir, "loss")
    return fig


def plot_gains(history, out_dir=None) -> Figure:
    with _style():
        fig = Figure(figsize=(5.0, 3.2), layout="constrained")
        ax = fig.add_subplot()
        g = np.asarray([r["gains"] for r in history], float)
        steps = np.arange(len(history))
        for j in range(4):
            ax.plot(steps, g[:, j], color=_COLOURS[j], label=GAIN_LABELS[j])
        ax.set_xlabel("step")
        ax.set_ylabel("gain (1/s)")
        ax.set_yscale("log")
        ax.legend(fontsize="small", ncols=2)
        _save(fig, out_dir, "gains")
    return fig


def plot_before_after(outs, labels, box_size, out_dir=None) -> Figure | None:
    """Paths and rho(t) of the first held-out rollouts under each gain set."""
    if not outs or outs[0][1] is None or outs[0][1]["object_pose"].shape[0] == 0:
        return None
    with _style():
        fig = Figure(figsize=(8.0, 3.4), layout="constrained")
        ax, ax2 = fig.subplots(1, 2, width_ratios=[1.0, 1.2])
        styles = ["--", "-", ":"]
        n = outs[0][1]["object_pose"].shape[0]
        for k, ((_, tr), lab) in enumerate(zip(outs, labels)):
            for i in range(n):
                pose = tr["object_pose"][i]
                valid = tr["valid"][i] if "valid" in tr else np.ones(len(pose), bool)
                p = np.where(valid[:, None], pose, np.nan)
                c = _COLOURS[i % len(_COLOURS)]
                ax.plot(p[:, 0], p[:, 1], ls=styles[k % 3], color=c, label=f"{lab}" if i == 0 else None)
                last = np.flatnonzero(valid)
                if last.size:
                    o = box_outline(pose[last[-1]], box_size)
                    ax.plot(o[:, 0], o[:, 1], ls=styles[k % 3], color=c, lw=0.6)
                ax2.plot(tr["t"][i], np.where(valid, tr["true_state"][i, :, 0], np.nan), ls=styles[k % 3], color=c,
                         label=f"{lab}" if i == 0 else None)
        if n:
            o = box_outline((0.0, 0.0, 0.0), box_size)
            ax.plot(o[:, 0], o[:, 1], color="0.4", lw=1.0)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.legend(fontsize="small")
        ax2.set_xlabel("t (s)")
        ax2.set_ylabel(r"$\rho$ (m)")
        ax2.set_yscale("log")
        ax2.legend(fontsize="small")
        _save(fig, out_dir, "before_after")
    return fig


def plot_optimisation(out, history, summary, search, outs, cfg) -> list[str]:
    fig_dir = Path(out) / "figures"
    plot_loss(history, summary, search, fig_dir)
    plot_gains(history, fig_dir)
    labels = ["initial gains", "optimised gains"] + (["random search"] if search else [])
    plot_before_after(outs, labels, cfg.object.size, fig_dir)
    return sorted(str(p) for p in fig_dir.glob("*.png"))
