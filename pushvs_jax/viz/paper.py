"""Paper-style figures of pushing rollouts (the paper's Figs. 5-8).

Every plotting function takes ``traj`` (a dict of numpy arrays over C cases
and T samples) and ``meta`` (a dict of case names, box size, ...), returns a
:class:`matplotlib.figure.Figure` and, when ``out_dir`` is given, writes
``<name>.png`` (200 dpi) and ``<name>.pdf`` (vector, TrueType fonts embedded)
there.

``traj`` keys (C cases, T samples):

* ``t`` (T) s; ``object_pose`` (C,T,3) x, y [m], θ [rad] (0 at the target,
  the object moves along (−sin θ, cos θ)); ``robot_pose`` (C,T,2,3);
  ``est_state`` (C,T,3) ρ̄ [units of L], ᾱ, φ̄ [rad]; ``true_state`` (C,T,3)
  ρ [m], α, φ [rad]; ``cmd`` (C,T,2) v [m/s], ω [rad/s]; ``robot_cmd``
  (C,T,2,2); ``contact`` (C,T,2) bool; ``failure`` (C,) int;
* optional: ``valid`` (C,T) bool (False samples are not drawn),
  ``features_px`` (C,T,N,2), ``target_px`` (N,2), ``marker_px``
  (C,T,2,2,2: robot, marker (rear, front), uv), ``object_vel`` (C,T,2: the
  object's actual v [m/s] and ω [rad/s] in the plant, drawn beside ``cmd``),
  ``outcome`` (C,) ``failures.Outcome`` codes (the legends then say
  converged / stopped outside tolerance / failed and why; without it the
  failure code alone decides), ``t_stop`` (C,) s, NaN where the controller
  never stopped (marked on the time series; also read from ``meta``).

``meta`` keys: ``box_size`` (3,) m, optional ``polygon`` (object.polygon: the top face drawn instead of the
box), ``case_names``, ``failure_names``
(``failure_names[code]``; code 0 means success), ``image_size`` (W, H) px,
optional ``robot_radius`` m (the videos of ``viz.animate``), optional
``title`` (figure title; leave it out for paper figures) and optional
``length_scale`` (L in metres, see :func:`plot_states`).  :func:`run_meta`
reads it from a ``pushvs reproduce-paper`` run's ``summary.json``.

Figures are built with :class:`matplotlib.figure.Figure` directly, never
through pyplot, so nothing is registered in pyplot's figure manager (no leak,
no backend switch, nothing to close) and the module works headless.  NaN
samples and ``valid`` masks break lines instead of raising; a failed case is
simply drawn shorter and its last valid sample marked with ×.  The rc
settings, palette and file writing are ``viz.style``'s.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import matplotlib as mpl
import numpy as np
from matplotlib.artist import Artist
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Polygon

from ..failures import FAILURE_NAMES, Outcome
from ..geometry import polygon_area_centroid
from ..paper import BOX_SIZE, ROBOT_RADIUS
from .style import (
    COLOURS,
    COLUMN_WIDTH_IN,
    LINE_STYLES,
    PAPER_RC,
    TARGET_LINE,
    object_vertices,
    polygon_outline,
    save,
    style,
    target_patch,
)

__all__ = [
    "plot_all",
    "plot_camera_view",
    "plot_paths",
    "plot_speeds",
    "plot_states",
    "recorded_pixels",
    "run_meta",
]

_LEGEND_MAX_CASES = 10
_SUCCESS_WORDS = {"", "none", "ok", "success", "succeeded", "converged", "no failure", "reached"}


# --------------------------------------------------------------------------- meta


def run_meta(doc: Mapping, traj: Mapping) -> dict:
    """The figures' ``meta`` of a ``pushvs reproduce-paper`` run from its ``summary.json`` (``doc``): the object's
    size, robot radius and image size from its saved config, the case and failure names; the image size from
    the trajectories' pixels where the summary has no camera (and the defaults of a missing config)."""
    cfg = doc.get("config") or {}
    camera = cfg.get("camera") or {}
    names = [str(r["name"]) for r in doc.get("cases", [])]
    return {
        "box_size": list(cfg.get("object", {}).get("size", BOX_SIZE)),
        "polygon": [list(v) for v in cfg.get("object", {}).get("polygon", [])] or None,
        "case_names": names if len(names) == _n_cases(traj) else [f"case{c}" for c in range(_n_cases(traj))],
        "failure_names": list(doc.get("failure_names", FAILURE_NAMES)),
        "image_size": (camera["width"], camera["height"]) if "width" in camera and "height" in camera else _image_extent(traj),
        "robot_radius": float(cfg.get("robots", {}).get("radius", ROBOT_RADIUS)),
    }


def recorded_pixels(traj: Mapping, c: int | None = None, idx: np.ndarray | None = None) -> np.ndarray:
    """(M, 2) px: the finite image points a run recorded (the features, the markers and the target image), of
    every case or of case ``c`` only, at every sample or at the samples ``idx`` only."""
    pts = [np.asarray(traj["target_px"], dtype=float).reshape(-1, 2)] if "target_px" in traj else []
    for key in ("features_px", "marker_px"):
        if key in traj:
            a = np.asarray(traj[key], dtype=float)  # (C, T, ...): cases, then samples
            a = a if c is None else a[c : c + 1]
            pts.append((a if idx is None else a[:, idx]).reshape(-1, 2))
    allp = np.concatenate(pts) if pts else np.zeros((0, 2))
    return allp[np.isfinite(allp).all(axis=1)]


def _image_extent(traj: Mapping) -> tuple[float, float]:
    """(W, H) px: the largest u and v of the recorded pixels (features, markers, target), rounded up."""
    allp = recorded_pixels(traj)
    if not allp.size:
        return 640.0, 480.0
    w, h = np.ceil(np.maximum(allp.max(axis=0), 1.0))
    return float(w), float(h)


# --------------------------------------------------------------------------- helpers


def _n_cases(traj) -> int:
    return int(np.asarray(traj["object_pose"]).shape[0])


def _case_indices(traj, cases) -> list[int]:
    n = _n_cases(traj)
    if cases is None:
        return list(range(n))
    return [int(c) for c in cases if -n <= int(c) < n]


def _valid(traj, c: int, T: int) -> np.ndarray:
    v = traj.get("valid")
    if v is None:
        return np.ones(T, bool)
    v = np.asarray(v, bool)
    if v.ndim == 1:  # (T) shared by all cases
        return v[:T]
    return v[c, :T]


def _series(traj, key, c: int) -> np.ndarray | None:
    """traj[key][c] as float with the invalid samples set to NaN (None if absent)."""
    if key not in traj or traj[key] is None:
        return None
    a = np.array(np.asarray(traj[key])[c], dtype=float, copy=True)
    T = a.shape[0]
    ok = _valid(traj, c, T)
    if ok.shape[0] < T:
        ok = np.concatenate([ok, np.zeros(T - ok.shape[0], bool)])
    a[~ok] = np.nan
    return a


def _required_series(traj, key, c: int) -> np.ndarray:
    """:func:`_series` of a key the figure cannot do without (KeyError if absent)."""
    a = _series(traj, key, c)
    if a is None:
        raise KeyError(f"traj has no {key!r}")
    return a


def _time(traj) -> np.ndarray:
    return np.asarray(traj["t"], dtype=float).reshape(-1)


def _first_last(mask: np.ndarray):
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return None, None
    return int(idx[0]), int(idx[-1])


def _finite_rows(a: np.ndarray) -> np.ndarray:
    return np.all(np.isfinite(a.reshape(a.shape[0], -1)), axis=1)


def _fmt_num(v: float) -> str:
    s = f"{v:.3g}"
    if s in ("-0", "-0.0"):
        s = "0"
    return s.replace("-", "\u2212")


def _failure_code(traj, c: int) -> int:
    f = traj.get("failure")
    if f is None:
        return 0
    try:
        return int(np.asarray(f).reshape(-1)[c])
    except (IndexError, ValueError, TypeError):
        return -1


def _outcome_code(traj, c: int) -> int | None:
    """Case c's ``failures.Outcome`` code; None when the trajectories predate it (no ``outcome``)."""
    o = traj.get("outcome")
    if o is None:
        return None
    try:
        return int(np.asarray(o).reshape(-1)[c])
    except (IndexError, ValueError, TypeError):
        return None


def _outcome(traj, meta, c: int) -> tuple[str, bool]:
    """(outcome text, failed?) of case c: its ``outcome`` when recorded (converged, stopped outside tolerance,
    or failed and why), else its failure code alone (older trajectories)."""
    oc = _outcome_code(traj, c)
    if oc == Outcome.CONVERGED:
        return "converged", False
    if oc == Outcome.STOPPED_OUTSIDE_TOLERANCE:
        return "stopped outside tolerance", False
    code = _failure_code(traj, c)
    if oc is not None and code == 0:
        return ("failed" if oc == Outcome.FAILED else f"outcome {oc}"), True
    names = list(meta.get("failure_names") or [])
    if code == 0:
        return "converged", False
    if 0 <= code < len(names):
        name = str(names[code])
        if name.strip().lower() in _SUCCESS_WORDS:
            return "converged", False
        return name.replace("_", " "), True
    return f"failure {code}", True


def _case_name(meta, c: int) -> str:
    names = list(meta.get("case_names") or [])
    return str(names[c]) if 0 <= c < len(names) else f"case{c}"


def _case_label(traj, meta, c: int, with_pose: bool = True) -> str:
    name = _case_name(meta, c)
    if with_pose and "[" not in name:
        pose = _required_series(traj, "object_pose", c)
        i0, _ = _first_last(_finite_rows(pose))
        if i0 is not None:
            x, y, th = pose[i0]
            name += f" [{_fmt_num(x)}, {_fmt_num(y)}, {_fmt_num(math.degrees(th))}\u00b0]"
    text, _ = _outcome(traj, meta, c)
    return f"{name}: {text}"


def _look(k: int, n: int):
    """(colour, line style) of the k-th drawn case out of n."""
    colour: str | tuple[float, float, float, float]
    if n <= len(COLOURS):
        colour = COLOURS[k % len(COLOURS)]
    else:
        colour = mpl.colormaps["viridis"](0.85 * k / max(n - 1, 1))  # no pale yellow
    return colour, LINE_STYLES[k % len(LINE_STYLES)]


def _thin_for_many(n: int) -> float:
    """Line-width factor: many cases are drawn thinner (a sweep, not a figure of three)."""
    return 1.0 if n <= _LEGEND_MAX_CASES else 0.5


def _title(fig: Figure, meta):
    title = meta.get("title")
    if title:
        fig.suptitle(str(title), fontsize=PAPER_RC["axes.titlesize"] + 1)


def _case_legend(fig: Figure, handles, extra=(), loc="outside lower center", ncols=1):
    """Case entries (then key entries) in one legend outside the axes."""
    hs = list(handles) + list(extra)
    if not hs:
        return None
    return fig.legend(handles=hs, loc=loc, ncols=ncols, borderaxespad=0.2, handlelength=PAPER_RC["legend.handlelength"])


def _key_legend(ax, key, loc="best"):
    """What line widths and styles mean, inside the axes (in the emptiest corner)."""
    if not key:
        return None
    return ax.legend(
        handles=list(key), loc=loc, fontsize=PAPER_RC["legend.fontsize"] - 0.5, handlelength=2.2, borderpad=0.35, labelspacing=0.3
    )


def _note(ax, text):
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", color="0.35", fontstyle="italic")


def _end_marker(ax, x, y, colour, zorder=5):
    ax.plot([x], [y], linestyle="none", marker="x", markersize=5, markeredgewidth=1.2, color=colour, zorder=zorder)


def _path_ends(ax, xy, i0, i1, colour, ended):
    """A path's first valid point (a dot) and, for a run that ended early, its last one (a cross)."""
    if i0 is None:
        return
    ax.plot(
        [xy[i0, 0]],
        [xy[i0, 1]],
        linestyle="none",
        marker="o",
        markersize=3.5,
        markerfacecolor=colour,
        markeredgecolor="white",
        markeredgewidth=0.5,
        zorder=5,
    )
    if ended:
        _end_marker(ax, xy[i1, 0], xy[i1, 1], colour)


# --------------------------------------------------------------------------- Fig. 6


class _CasePath(NamedTuple):
    """What Fig. 6 draws of one case."""

    k: int  # drawing order (colour, line style)
    c: int  # case index
    pose: np.ndarray  # (T, 3) object pose, NaN where invalid
    rob: np.ndarray | None  # (T, 2, 3) robot poses
    i0: int | None  # first and last valid sample
    i1: int | None
    start_box: np.ndarray | None  # (5, 2) box outline at the first valid pose


def _gather_paths(traj, idx, verts) -> tuple[list[_CasePath], np.ndarray, np.ndarray]:
    """The cases' paths and the padded (lower, upper) corners of everything drawn (to size the figure);
    ``verts``: the object's body-frame top face (``style.object_vertices``)."""
    items = []
    pts = [polygon_outline((0.0, 0.0, 0.0), verts)]
    for k, c in enumerate(idx):
        pose = _required_series(traj, "object_pose", c)
        rob = _series(traj, "robot_pose", c)
        ok = _finite_rows(pose[:, :2])
        i0, i1 = _first_last(ok)
        start_box = polygon_outline(pose[i0], verts) if i0 is not None and np.isfinite(pose[i0]).all() else None
        items.append(_CasePath(k, c, pose, rob, i0, i1, start_box))
        pts.append(pose[:, :2])
        if rob is not None:
            pts.append(rob[..., :2].reshape(-1, 2))
        if start_box is not None:
            pts.append(start_box)
    allp = np.concatenate([p.reshape(-1, 2) for p in pts])
    allp = allp[np.isfinite(allp).all(axis=1)]
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    span = np.maximum(hi - lo, 1e-6)
    pad = 0.06 * span.max()
    return items, lo - pad, hi + pad


def _draw_case_path(ax, traj, meta, item: _CasePath, n: int, wf: float, reference) -> tuple[Line2D, bool]:
    """One case of Fig. 6: start box, robot traces, contact losses, object path, reference, start / end markers.

    Returns the object path's line (for the legend) and whether a contact loss was marked.
    """
    k, c, pose, rob, i0, i1, start_box = item
    colour, ls = _look(k, n)
    contact_lost = False
    if start_box is not None:
        ax.add_patch(
            Polygon(
                start_box[:-1],
                closed=True,
                facecolor=mpl.colors.to_rgba(colour, 0.12),
                edgecolor=colour,
                linewidth=0.8 * wf,
                zorder=2,
            )
        )
    if rob is not None:
        for r in range(rob.shape[1]):
            ax.plot(rob[:, r, 0], rob[:, r, 1], color=colour, linestyle=ls, linewidth=0.6 * wf, alpha=0.9, zorder=3)
        for r, j in _contact_loss(traj, c, rob.shape[0]):
            if np.isfinite(rob[j, r, :2]).all():
                contact_lost = True
                ax.plot(
                    [rob[j, r, 0]],
                    [rob[j, r, 1]],
                    linestyle="none",
                    marker="D",
                    markersize=3.2,
                    markerfacecolor="white",
                    markeredgecolor=colour,
                    markeredgewidth=0.8,
                    zorder=6,
                )
    (line,) = ax.plot(
        pose[:, 0], pose[:, 1], color=colour, linestyle=ls, linewidth=2.0 * wf, zorder=4, label=_case_label(traj, meta, c)
    )
    if reference is not None:
        rp = np.array(reference["object_pose"][c], dtype=float)
        if "valid" in reference:
            rp[~np.asarray(reference["valid"][c], bool)] = np.nan
        ax.plot(rp[:, 0], rp[:, 1], color=colour, linestyle=(0, (1.0, 1.2)), linewidth=1.0 * wf, zorder=4.5)
    _path_ends(ax, pose, i0, i1, colour, i0 is not None and _outcome(traj, meta, c)[1])
    return line, contact_lost


def plot_paths(
    traj: Mapping,
    meta: Mapping,
    out_dir=None,
    name: str = "fig6_paths",
    cases: Sequence[int] | None = None,
    reference: Mapping | None = None,
) -> Figure:
    """Fig. 6: object CoM traces (thick), robot traces (thin), start and target boxes, on the floor.

    ``reference``: optional ``{"object_pose": (C, T, 3), "valid": (C, T), "label": str}``, another
    plant's object paths for the same cases, drawn dotted in each case's colour (the MJX
    reproduction overlays the ideal plant's).

    One colour and line style per case; the box is drawn (lightly filled) at
    each case's first valid pose and, dashed and hatched, at the target
    (0, 0, 0).  ○ marks a start, × where a failed case stopped, ◇ where a
    robot first lost contact.  Equal aspect, metres.
    """
    with style():
        idx = _case_indices(traj, cases)
        n = len(idx)
        verts = object_vertices(meta.get("box_size", (1.0, 0.8, 0.5)), meta.get("polygon"))
        wf = _thin_for_many(n)
        # Gather the drawables first so the figure can be sized to the data.
        items, lo, hi = _gather_paths(traj, idx, verts)
        span = hi - lo

        n_leg = n if n <= _LEGEND_MAX_CASES else 0
        legend_h = 0.14 * n_leg + 0.1
        ax_w = COLUMN_WIDTH_IN - 0.55
        ax_h = float(np.clip(ax_w * span[1] / span[0], 1.6, 6.5))
        fig = Figure(figsize=(COLUMN_WIDTH_IN, ax_h + 0.45 + legend_h), layout="constrained")
        ax = fig.add_subplot()
        _title(fig, meta)

        # Target box.
        ax.add_patch(target_patch(polygon_outline((0.0, 0.0, 0.0), verts)[:-1]))
        ax.plot([0.0], [0.0], marker="+", color="0.15", markersize=6, markeredgewidth=0.9, zorder=3)

        handles = []
        any_contact_loss = False
        for item in items:
            line, lost = _draw_case_path(ax, traj, meta, item, n, wf, reference)
            handles.append(line)
            any_contact_loss |= lost

        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("$x$ (m)")
        ax.set_ylabel("$y$ (m)")

        key: list[Artist] = [
            Line2D([], [], color="0.2", linewidth=2.0 * wf, label="object centre of mass"),
            Line2D([], [], color="0.2", linewidth=0.6 * wf, label="pushing robots"),
            Patch(facecolor="none", edgecolor="0.15", label="object at the target pose", **TARGET_LINE),
        ]
        if reference is not None:
            key.append(
                Line2D(
                    [],
                    [],
                    color="0.2",
                    linestyle=(0, (1.0, 1.2)),
                    linewidth=1.0 * wf,
                    label=reference.get("label", "reference plant"),
                )
            )
        if any_contact_loss:
            key.append(
                Line2D(
                    [],
                    [],
                    linestyle="none",
                    marker="D",
                    markersize=3.2,
                    markerfacecolor="white",
                    markeredgecolor="0.2",
                    label="contact lost",
                )
            )
        _key_legend(ax, key)
        if n <= _LEGEND_MAX_CASES:
            _case_legend(fig, handles)
        save(fig, out_dir, name)
    return fig


def _contact_loss(traj, c: int, T: int) -> list[tuple[int, int]]:
    """(robot, sample) of each robot's first True → False contact transition within the valid samples."""
    ct = traj.get("contact")
    if ct is None:
        return []
    ct = np.asarray(ct, bool)[c, :T]
    ok = _valid(traj, c, T)
    out = []
    ok = ok[: ct.shape[0]]
    for r in range(ct.shape[1]):
        lost = np.flatnonzero(ct[:-1, r] & ~ct[1:, r] & ok[1:])
        if lost.size:
            out.append((r, int(lost[0] + 1)))
    return out


# --------------------------------------------------------------------------- time series


def _stop_time(traj, meta, c: int) -> float | None:
    """When the controller stopped case c's robots (s): ``traj["t_stop"]`` or ``meta["t_stop"]`` (per case,
    NaN if it never stopped); None when neither holds it."""
    for src in (traj, meta):
        v = src.get("t_stop")
        if v is None:
            continue
        try:
            t = float(np.asarray(v, dtype=float).reshape(-1)[c])
        except (IndexError, ValueError, TypeError):
            return None
        return t if math.isfinite(t) else None
    return None


_TRUTH_KEY = ("as seen by the controller", "ground truth")


def _time_figure(traj, meta, idx, specs, name, out_dir, overlay=None, overlay_key=_TRUTH_KEY, overlay_gid="truth"):
    """Stacked axes sharing t; specs = [(key, column, scale, ylabel)].

    ``overlay(traj, c, a)``: a second series of case c on axis a (or None), drawn thin and dotted; its gid is
    ``f"{overlay_gid}-{c}"`` and ``overlay_key`` the key's words for (the thick line, the thin one).  A case's
    stop time (``_stop_time``), when recorded, is a thin vertical line in its colour (gid ``stop-<c>``)."""
    t = _time(traj)
    n = len(idx)
    wf = _thin_for_many(n)
    n_leg = n if n <= _LEGEND_MAX_CASES else 0
    legend_h = 0.14 * n_leg + (0.1 if n_leg else 0.0)
    fig = Figure(figsize=(COLUMN_WIDTH_IN, 1.35 * len(specs) + 0.45 + legend_h), layout="constrained")
    axes = fig.subplots(len(specs), 1, sharex=True, squeeze=False)[:, 0]
    _title(fig, meta)
    handles = []
    t_max = 0.0
    stopped = False
    for k, c in enumerate(idx):
        colour, ls = _look(k, n)
        failed = _outcome(traj, meta, c)[1]
        for a, (key, col, scale, _) in enumerate(specs):
            s = _series(traj, key, c)
            if s is None:
                continue
            y = s[:, col] * scale
            tt = t[: y.shape[0]]
            (line,) = axes[a].plot(
                tt, y, color=colour, linestyle=ls, linewidth=1.3 * wf, zorder=3, label=_case_label(traj, meta, c)
            )
            if a == 0:
                handles.append(line)
            _i0, i1 = _first_last(np.isfinite(y))
            if i1 is not None:
                t_max = max(t_max, float(tt[i1]))
                if failed:
                    _end_marker(axes[a], tt[i1], y[i1], colour)
            if overlay is not None:
                g = overlay(traj, c, a)
                if g is not None:
                    axes[a].plot(
                        t[: g.shape[0]],
                        g,
                        color=colour,
                        linestyle=(0, (1.6, 1.2)),
                        linewidth=0.75 * wf,
                        zorder=4,
                        gid=f"{overlay_gid}-{c}",
                    )
        t_stop = _stop_time(traj, meta, c)
        if t_stop is not None:
            stopped = True
            for ax in axes:
                ax.axvline(
                    t_stop, color=colour, linestyle=(0, (3.0, 1.0, 1.0, 1.0)), linewidth=0.7 * wf, zorder=2, gid=f"stop-{c}"
                )
    for a, (key, _, _, ylabel) in enumerate(specs):
        ax = axes[a]
        ax.set_ylabel(ylabel)
        ax.axhline(0.0, color="0.6", linewidth=0.5, zorder=1)
        if key not in traj:
            _note(ax, f"no '{key}' recorded")
    axes[-1].set_xlabel("time (s)")
    finite_t = t[np.isfinite(t)]
    if finite_t.size:
        right = t_max if t_max > finite_t.min() else finite_t.max()
        if right > finite_t.min():
            axes[-1].set_xlim(finite_t.min(), right)
    for ax in axes:
        ax.margins(x=0.0)
        ax.yaxis.set_major_locator(mpl.ticker.MaxNLocator(5))
    key = []
    if overlay is not None:
        key = [
            Line2D([], [], color="0.2", linewidth=1.3, label=overlay_key[0]),
            Line2D([], [], color="0.2", linewidth=0.75, linestyle=(0, (1.6, 1.2)), label=overlay_key[1]),
        ]
    if stopped:
        key.append(Line2D([], [], color="0.2", linewidth=0.7, linestyle=(0, (3.0, 1.0, 1.0, 1.0)), label="controller stopped"))
    _key_legend(axes[0], key)
    if n <= _LEGEND_MAX_CASES:
        _case_legend(fig, handles)
    save(fig, out_dir, name)
    return fig


def plot_speeds(
    traj: Mapping, meta: Mapping, out_dir=None, name: str = "fig7_speeds", cases: Sequence[int] | None = None
) -> Figure:
    """Fig. 7: the object's linear speed v [m/s] and angular speed ω [rad/s] against time: as the law commanded
    them (thick) and, where the trajectories hold ``object_vel`` (C, T, 2), as the object actually moved in the
    plant over each frame (thin, dotted).  Older trajectories without it show the commands alone."""
    with style():
        specs = [("cmd", 0, 1.0, "$v$ (m/s)"), ("cmd", 1, 1.0, r"$\omega$ (rad/s)")]

        def actual(traj, c, a):
            vel = _series(traj, "object_vel", c)
            return None if vel is None else vel[:, a]

        use = actual if traj.get("object_vel") is not None else None
        key = ("commanded (the law)", "the object's actual (plant)")
        return _time_figure(traj, meta, _case_indices(traj, cases), specs, name, out_dir, use, key, "actual")


def _length_scale(meta) -> float:
    L = meta.get("length_scale")
    if L is not None:
        return float(L)
    if meta.get("polygon"):
        return float(np.sqrt(polygon_area_centroid(meta["polygon"])[0]))
    size = np.asarray(meta.get("box_size", (1.0, 0.8, 0.5)), dtype=float)
    return float(np.sqrt(size[0] * size[1]))


def plot_states(
    traj: Mapping,
    meta: Mapping,
    out_dir=None,
    name: str = "fig8_states",
    cases: Sequence[int] | None = None,
    truth: str = "length",
) -> Figure:
    """Fig. 8: ρ̄ and φ̄ [deg] as the controller saw them, with the ground truth thin and dotted.

    The truth of ρ̄ is drawn in the same unit as ρ̄:

    * ``truth="length"`` (default): ρ / L with L = ``meta["length_scale"]``
      or √(box x extent · box y extent), the similarity plane's scale when the
      features are the box's top face (see the README), so an error of the
      estimated scale shows;
    * ``truth="initial"``: ρ · ρ̄₀ / ρ₀ (rescaled at each case's first valid
      sample), which hides a constant scale error and shows only the shape;
    * ``truth="none"``: no overlay.

    φ̄ is compared with φ directly (eq. 16: φ̄ = φ).
    """
    with style():
        L = _length_scale(meta)

        def overlay(traj, c, a):
            ts = _series(traj, "true_state", c)
            if ts is None:
                return None
            if a == 1:
                return np.degrees(ts[:, 2])
            if truth == "initial":
                est = _series(traj, "est_state", c)
                both = np.isfinite(ts[:, 0]) & (ts[:, 0] > 0)
                if est is not None:
                    both &= np.isfinite(est[:, 0])
                i0, _ = _first_last(both)
                if est is None or i0 is None:
                    return None
                return ts[:, 0] * (est[i0, 0] / ts[i0, 0])
            return ts[:, 0] / L

        specs = [("est_state", 0, 1.0, r"$\bar{\rho}$ (units of $L$)"), ("est_state", 2, 180.0 / math.pi, r"$\bar{\phi}$ (deg)")]
        use = overlay if truth in ("length", "initial") and "true_state" in traj else None
        return _time_figure(traj, meta, _case_indices(traj, cases), specs, name, out_dir, overlay=use)


# --------------------------------------------------------------------------- camera


def plot_camera_view(
    traj: Mapping, meta: Mapping, out_dir=None, name: str = "camera_view", cases: Sequence[int] | None = None
) -> Figure:
    """The camera's image (like Fig. 5, middle row): target features, start polygons, centroid tracks.

    The axes are the image, (u, v) in pixels with v downwards.  The target
    image's feature polygon is black, dashed and hatched; per case the
    feature polygon at its first valid frame (filled lightly), the track of
    the features' centroid (thick) and, with ``marker_px``, each robot's
    track as the mid-point of its two markers (thin).  Without
    ``features_px`` only a note is drawn.
    """
    with style():
        W, H = (float(v) for v in meta.get("image_size", (640, 480)))
        idx = _case_indices(traj, cases)
        n = len(idx)
        wf = _thin_for_many(n)
        feats = traj.get("features_px")
        has = feats is not None
        n_leg = n if (has and n <= _LEGEND_MAX_CASES) else 0
        legend_h = 0.14 * n_leg + (0.1 if n_leg else 0.0)
        ax_w = COLUMN_WIDTH_IN - 0.6
        fig = Figure(figsize=(COLUMN_WIDTH_IN, ax_w * H / W + 0.5 + legend_h), layout="constrained")
        ax = fig.add_subplot()
        _title(fig, meta)
        ax.set_xlim(0.0, W)
        ax.set_ylim(H, 0.0)  # image rows grow downwards
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("$u$ (px)")
        ax.set_ylabel("$v$ (px)")
        if not has:
            _note(ax, "no image features recorded")
            save(fig, out_dir, name)
            return fig

        handles = []
        tgt = traj.get("target_px")
        if tgt is not None:
            tgt = np.asarray(tgt, float)
            if np.isfinite(tgt).all() and tgt.shape[0] >= 2:
                ax.add_patch(target_patch(tgt, edgecolor="0.1"))
        for k, c in enumerate(idx):
            colour, ls = _look(k, n)
            f = _required_series(traj, "features_px", c)  # (T, N, 2)
            ok = _finite_rows(f)
            i0, i1 = _first_last(ok)
            cen = (
                np.where(ok[:, None], np.nanmean(np.where(ok[:, None, None], f, 0.0), axis=1), np.nan)
                if f.shape[1]
                else np.full((f.shape[0], 2), np.nan)
            )
            if i0 is not None:
                ax.add_patch(
                    Polygon(
                        f[i0],
                        closed=True,
                        facecolor=mpl.colors.to_rgba(colour, 0.12),
                        edgecolor=colour,
                        linewidth=0.8 * wf,
                        zorder=2,
                    )
                )
            mk = _series(traj, "marker_px", c)
            if mk is not None:
                mid = 0.5 * (mk[:, :, 0, :] + mk[:, :, 1, :])  # (T, robot, uv)
                for r in range(mid.shape[1]):
                    ax.plot(mid[:, r, 0], mid[:, r, 1], color=colour, linestyle=ls, linewidth=0.6 * wf, alpha=0.9, zorder=3)
            (line,) = ax.plot(
                cen[:, 0], cen[:, 1], color=colour, linestyle=ls, linewidth=1.8 * wf, zorder=4, label=_case_label(traj, meta, c)
            )
            handles.append(line)
            _path_ends(ax, cen, i0, i1, colour, i0 is not None and _outcome(traj, meta, c)[1])
        key: list[Artist] = [Line2D([], [], color="0.2", linewidth=1.8, label="centroid of the features")]
        if "marker_px" in traj and traj["marker_px"] is not None:
            key.append(Line2D([], [], color="0.2", linewidth=0.6, label="robot markers"))
        key.append(Patch(facecolor="none", edgecolor="0.1", label="target image", **TARGET_LINE))
        _key_legend(ax, key)
        if n <= _LEGEND_MAX_CASES:
            _case_legend(fig, handles)
        save(fig, out_dir, name)
    return fig


# --------------------------------------------------------------------------- all


def plot_all(traj: Mapping, meta: Mapping, out_dir, reference: Mapping | None = None) -> list[str]:
    """All four figures into ``out_dir``; returns the written paths (PNG and PDF of each).

    ``reference``: another plant's object paths, overlaid in fig6_paths (see ``plot_paths``)."""
    paths = []
    for fn, nm in (
        (plot_paths, "fig6_paths"),
        (plot_speeds, "fig7_speeds"),
        (plot_states, "fig8_states"),
        (plot_camera_view, "camera_view"),
    ):
        if fn is plot_paths:
            fn(traj, meta, out_dir=out_dir, name=nm, reference=reference)
        else:
            fn(traj, meta, out_dir=out_dir, name=nm)
        paths += [os.path.join(os.fspath(out_dir), f"{nm}.{ext}") for ext in ("png", "pdf")]
    return paths
