"""Figures and summary tables of sweeps (``pushvs plot DIR``), drawn from saved results only.

``plot_study(DIR)`` reloads a ``pushvs run`` directory (one run, or a study of
``[sweep.variants]``), draws the figures its ``sweep.figures`` kind names, and
writes into ``DIR/figures``: every figure as PNG (200 dpi) and PDF (vector),
``summary.md`` (the summary table, Markdown) and ``summary.json`` (the same
rows, machine-readable).  Nothing is rerun.

Kinds (``sweep.figures``) and the axes each one reads:

* ``pose_region``: outcome over (start.x, start.y), one panel per start.theta_deg
  value and one row per variant (e.g. with / without the direction choice
  (22)), with the start distances below which (25) fails, printed and
  corrected, drawn as circles about the target.
* ``camera``: success and final error over (camera.eye.z, camera.target.y),
  one column per camera.focal_px, with the camera's tilt drawn as contours.
* ``friction``: outcome over (object.mu_f, object.mu_c), one panel per case,
  with μ_c = tan|δ| for the direction (22) chooses where the cones do not bind
  (the largest μ_c): below it that direction is outside the contacts'
  friction cones and is clipped to them.
* ``gains``: success over (gains.k_alpha, gains.k_phi), one panel per
  gains.k_rho, with the regions where (19), (20), (25), (26) hold as the paper
  prints them and as corrected (docs/conditions.md), and the grid cells where
  map and the corrected conditions disagree marked (a cell "succeeds" when at
  least half of its rollouts converge).
* ``rectifier``: success and final error against camera.noise_px, one line
  per variant (rectifier mode) and camera.focal_px (the object's size in the
  image, in px, is computed from the camera).
* ``noise``: success rate (95 % Wilson interval) and final error (median and
  quartiles) against camera.noise_px, one line per case.
* ``auto``: success rate against each swept axis.

Outcomes are coloured by failure code (``pushvs_jax.failures``); a map cell
shows the most frequent outcome of its rollouts.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from matplotlib import patheffects
from matplotlib.colors import BoundaryNorm, ListedColormap, LogNorm
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

from ..control import Gains, condition_margins
from ..failures import FAILURE_NAMES, Failure
from ..runtime import on_host
from ..sim.camera import project
from ..study.build import camera_from_config, gains_from_config
from ..study.config import FIGURE_KINDS, config_from_dict, config_to_dict
from ..study.experiment import condition_scales
from ..study.sweep import STUDY, load_study
from .cells import cell_class_fractions, cell_mean, cell_median, cell_mode
from .classes import (
    CLASS_COLOURS,
    CLASS_LABELS,
    CLASS_NAMES,
    LEGACY_NOTE,
    STOPPED,
    STOPPED_KEY,
    class_fractions,
    class_rates,
    has_outcome,
    outcome_keys,
    rollout_classes,
)
from .style import COLOURS, COLUMN_WIDTH_IN, LINE_STYLES, object_vertices, polygon_outline, save_all, style

__all__ = ["OUTCOME_COLOURS", "grid_map", "plot_results", "plot_study"]

# One colour per failure code (index = code); success is green.
OUTCOME_COLOURS = [
    "#009E73",  # none (converged)
    "#000000",  # numerical
    "#999999",  # no_feasible_pushing_points
    "#56B4E9",  # out_of_view
    "#0072B2",  # vision_degenerate
    "#E69F00",  # forward_motion
    "#D55E00",  # contact_lost
    "#CC79A7",  # angular_speed
    "#F0E442",  # not_converged
    "#882255",  # sliding
    "#44AA99",  # penetration
    "#332288",  # tipped
]
assert len(OUTCOME_COLOURS) == len(Failure) == STOPPED_KEY
# The dominant-outcome maps: the failure codes, then "stopped outside tolerance" (classes.STOPPED_KEY).
_MAP_COLOURS = [*OUTCOME_COLOURS, CLASS_COLOURS[STOPPED]]

_LABELS = {
    "start.x": r"$x_0$ [m]",
    "start.y": r"$y_0$ [m]",
    "start.theta_deg": r"$\theta_0$ [deg]",
    "camera.eye.z": "camera height [m]",
    "camera.target.y": r"look-at point $y$ [m]",
    "camera.focal_px": "focal length [px]",
    "camera.noise_px": r"pixel noise $\sigma$ [px]",
    "object.mu_f": r"object-floor friction $\mu_f$",
    "object.mu_c": r"robot-object friction $\mu_c$",
    "gains.k_rho": r"$k_\rho$ [1/s]",
    "gains.k_alpha": r"$k_\alpha$ [1/s]",
    "gains.k_phi": r"$k_\phi$ [1/s]",
    "gains.k_omega": r"$k_\omega$ [1/s]",
}


def _label(key: str) -> str:
    return _LABELS.get(key, key)


def _outcome_name(code: int) -> str:
    if code == STOPPED_KEY:
        return "stopped outside tolerance"
    return "converged" if code == 0 else FAILURE_NAMES[code].replace("_", " ")


# --------------------------------------------------------------------------- data helpers


class _Need(ValueError):
    """The results lack an axis a figure kind needs."""


def _need(res, *keys):
    missing = [k for k in keys if k not in res]
    if missing:
        raise _Need(f"needs the swept axes {', '.join(missing)} (has: {', '.join(res.manifest['axes']) or 'none'})")


def _levels(a) -> np.ndarray:
    return np.unique(np.asarray(a, float))


def _cells(res, xkey, ykey, mask=None):
    """(xs, ys, index lists): the rollouts in each (y, x) cell of a grid over two axes."""
    x, y = np.asarray(res[xkey], float), np.asarray(res[ykey], float)
    inside = np.arange(len(x)) if mask is None else np.flatnonzero(mask)
    x, y = x[inside], y[inside]
    xs, ys = _levels(x), _levels(y)
    # One pass over the masked rollouts (a grid of 10^4 cells over 10^6 rollouts): group them by cell, each
    # cell's indices in increasing order as np.flatnonzero would give them.
    flat = np.searchsorted(ys, y) * len(xs) + np.searchsorted(xs, x)
    order = np.argsort(flat, kind="stable")
    groups = np.split(inside[order], np.cumsum(np.bincount(flat, minlength=len(xs) * len(ys)))[:-1])
    cells = [groups[j * len(xs) : (j + 1) * len(xs)] for j in range(len(ys))]
    return xs, ys, cells


def _level_index(levels, values) -> np.ndarray:
    """Each value's index in the sorted ``levels`` where it is np.isclose to one (the nearest), else -1: one
    pass over 10^6 rollouts instead of an np.isclose per level."""
    v = np.asarray(values, float)
    hi = np.clip(np.searchsorted(levels, v), 0, len(levels) - 1)
    lo = np.clip(hi - 1, 0, len(levels) - 1)
    near = np.where(np.abs(v - levels[lo]) <= np.abs(v - levels[hi]), lo, hi)
    return np.where(np.isclose(v, levels[near]), near, -1)


def _median_err(res, idx):
    e = np.asarray(res["final_pos_err"][idx], float)
    e = e[np.isfinite(e)]
    return float(np.median(e)) if len(e) else np.nan


def _ori_deg(res) -> np.ndarray:
    return np.degrees(np.abs(np.asarray(res["final_ori_err"], float)))


def _median_ori_deg(res, idx):
    e = np.degrees(np.abs(np.asarray(res["final_ori_err"][idx], float)))
    e = e[np.isfinite(e)]
    return float(np.median(e)) if len(e) else np.nan


def _wilson(k, n, z=1.96):
    if n == 0:
        return np.nan, np.nan
    p = k / n
    den = 1 + z * z / n
    c = (p + z * z / (2 * n)) / den
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return c - h, c + h


def _edges(levels):
    """Cell edges around sorted grid levels (for pcolormesh)."""
    lv = np.asarray(levels, float)
    if len(lv) == 1:
        return np.array([lv[0] - 0.5, lv[0] + 0.5])
    mid = (lv[1:] + lv[:-1]) / 2
    return np.concatenate([[2 * lv[0] - mid[0]], mid, [2 * lv[-1] - mid[-1]]])


def _dominant_failure(res, idx):
    f = res["failure"][idx]
    f = f[f != 0]
    if len(f) == 0:
        return "-", 0.0
    codes, counts = np.unique(f, return_counts=True)
    k = int(np.argmax(counts))
    return FAILURE_NAMES[int(codes[k])], float(counts[k] / len(idx))


def _fmt(v, nd=3):
    if isinstance(v, str):
        return v
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{v:.{nd}g}"


def _case_names(res):
    return [c["name"] for c in res.manifest["config"]["cases"]]


def _outcome_map(ax, res, xkey, ykey, mask):
    """The dominant outcome of each cell: the most frequent failure code, converged or stopped outside tolerance."""
    xs, ys, cells = _cells(res, xkey, ykey, mask)
    keys = outcome_keys(res)
    codes = cell_mode(keys, cells)
    cmap = ListedColormap(_MAP_COLOURS)
    norm = BoundaryNorm(np.arange(len(_MAP_COLOURS) + 1) - 0.5, cmap.N)
    grid_map(
        ax,
        _edges(xs),
        _edges(ys),
        np.ma.masked_invalid(codes),
        fine=_fine(xs, ys),
        cmap=cmap,
        norm=norm,
        lines=_cell_lines(xs, ys, 0.3),
    )
    return xs, ys, cells, codes


def _fine(xs, ys, split: int = 1) -> bool:
    """A grid fine enough to be drawn as an image in vector files: more than 40 cells a side, or, with each cell
    split into ``split`` columns (a class map's), more than 6,400 quadrilaterals.  A PDF of the 10^6 map's class
    maps held 26 MB of cell polygons; one of the shape sweep's (12 maps of 25 x 20 cells, 24 columns a cell) held
    12 MB and took most of ``pushvs plot``'s minute to write."""
    return max(len(xs), len(ys)) > 40 or len(xs) * len(ys) * split > 6400


def _cell_lines(xs, ys, width: float) -> float:
    """The width of the white lines between a map's cells: none on a fine grid (more than 40 cells a side)."""
    return width if max(len(xs), len(ys)) <= 40 else 0.0


def grid_map(ax, x_edges, y_edges, values, *, fine: bool, cmap, norm, lines: float = 0.0):
    """A map of ``values`` (rows along y) over the rectangular grid of ``x_edges`` x ``y_edges``.

    A coarse grid is a ``pcolormesh`` (vector cells in a PDF, white lines ``lines`` wide between them); a
    ``fine`` one (``_fine``, already an image in vector files) is drawn as an image by ``pcolorfast``: the same
    cells and colours (the pixels on a boundary may go to either side), without Agg drawing every cell as a
    polygon (a 10^6 map's class maps hold 240,000 cells a panel; its three figures took 4.5-5.8 s instead of
    6.1-7.9 s on the 2-core CPU: BENCHMARKS.md, "Where a warm run's time goes")."""
    if fine:
        return ax.pcolorfast(x_edges, y_edges, values, cmap=cmap, norm=norm)
    return ax.pcolormesh(x_edges, y_edges, values, cmap=cmap, norm=norm, edgecolors="white", linewidth=lines)


def _outcome_handles(codes_seen):
    seen = sorted({int(c) for c in codes_seen if np.isfinite(c)})
    handles = [Patch(facecolor=_MAP_COLOURS[c], edgecolor="none", label=_outcome_name(c)) for c in seen]
    return handles


# --------------------------------------------------------------------------- outcome classes and final errors

_SUB = 24  # columns a class-map cell is split into (fractions shown to 1/24: exact for 1, 2, 3, 4, 6, 8 rollouts)


class _Panel(NamedTuple):
    """One panel of a companion figure: its grid position, title and rollouts (``mask`` of ``res``)."""

    row: int
    col: int
    title: str
    res: Mapping
    cls: np.ndarray
    mask: np.ndarray | None


def _class_map(ax, res, cls, xkey, ykey, mask):
    """Each cell split left to right into the outcome classes, in proportion to their shares of its rollouts.

    Returns (xs, ys, fractions (len(ys), len(xs), len(CLASS_NAMES))), NaN for an empty cell."""
    xs, ys, cells = _cells(res, xkey, ykey, mask)
    fr = cell_class_fractions(cls, cells)
    ex, ey = _edges(xs), _edges(ys)
    centres = (np.arange(_SUB) + 0.5) / _SUB
    cum = np.cumsum(np.nan_to_num(fr), axis=-1)
    code = np.minimum(np.sum(cum[..., None, :] <= centres[:, None], axis=-1), len(CLASS_NAMES) - 1).astype(float)
    code[~np.isfinite(fr[..., 0])] = np.nan
    sub_x = np.append((ex[:-1, None] + np.diff(ex)[:, None] * np.arange(_SUB) / _SUB).ravel(), ex[-1])
    cmap = ListedColormap(list(CLASS_COLOURS))
    norm = BoundaryNorm(np.arange(len(CLASS_COLOURS) + 1) - 0.5, cmap.N)
    grid_map(ax, sub_x, ey, np.ma.masked_invalid(code.reshape(len(ys), -1)), fine=_fine(xs, ys, _SUB), cmap=cmap, norm=norm)
    if lw := _cell_lines(xs, ys, 0.6):
        ax.vlines(ex, ey[0], ey[-1], colors="white", linewidth=lw)
        ax.hlines(ey, ex[0], ex[-1], colors="white", linewidth=lw)
    ax.set_xlim(ex[0], ex[-1])
    ax.set_ylim(ey[0], ey[-1])
    return xs, ys, fr


def _class_handles(seen, legacy: bool):
    handles = [Patch(facecolor=CLASS_COLOURS[k], edgecolor="none", label=CLASS_LABELS[k]) for k in sorted(seen)]
    if legacy:
        handles.append(Patch(facecolor="none", edgecolor="none", label="(older results: no outcome classes)"))
    return handles


def _log_norm(grids, floor: float) -> LogNorm:
    """One logarithmic colour scale for every grid of a figure (whole decades, nothing below ``floor``)."""
    v = np.concatenate([np.asarray(g, float).ravel() for g in grids]) if grids else np.array([])
    v = v[np.isfinite(v) & (v > 0)]
    if v.size == 0:
        return LogNorm(floor, 1.0)
    lo = max(floor, 10.0 ** math.floor(math.log10(v.min())))
    hi = max(10.0 ** math.ceil(math.log10(v.max())), 10 * lo)
    return LogNorm(lo, hi)


def _error_colorbar(fig, mesh, axs, label: str, tol: float, location: str = "right"):
    """A colour bar for error maps, the user's tolerance marked on it (``location``: "right" or "bottom")."""
    cb = fig.colorbar(mesh, ax=axs, label=label, shrink=0.9, location=location)
    if mesh.norm.vmin < tol < mesh.norm.vmax:
        if location == "bottom":
            cb.ax.axvline(tol, color="k", linewidth=1.0)
            cb.ax.text(tol, 1.0, "tol.", transform=cb.ax.get_xaxis_transform(), va="bottom", ha="center", fontsize=6)
        else:
            cb.ax.axhline(tol, color="k", linewidth=1.0)
            cb.ax.text(1.0, tol, " tol.", transform=cb.ax.get_yaxis_transform(), va="center", ha="left", fontsize=6)
    return cb


def _error_maps(axs_pos, axs_ori, panels, xkey, ykey, cfg):
    """Median final position and orientation errors per cell, one shared scale per quantity."""
    grids = []
    for p in panels:
        xs, ys, cells = _cells(p.res, xkey, ykey, p.mask)
        grids.append((xs, ys, cell_median(p.res["final_pos_err"], cells), cell_median(_ori_deg(p.res), cells)))
    norms = (_log_norm([g[2] for g in grids], 1e-4), _log_norm([g[3] for g in grids], 1e-3))
    meshes = [None, None]
    for (xs, ys, pos, ori), a_pos, a_ori in zip(grids, axs_pos, axs_ori, strict=True):
        for q, (ax, grid, norm) in enumerate(((a_pos, pos, norms[0]), (a_ori, ori, norms[1]))):
            shown = np.ma.masked_invalid(np.clip(grid, norm.vmin, norm.vmax))
            meshes[q] = grid_map(
                ax,
                _edges(xs),
                _edges(ys),
                shown,
                fine=_fine(xs, ys),
                cmap="magma_r",
                norm=norm,
                lines=_cell_lines(xs, ys, 0.3),
            )
    return meshes


def _companions(kind, panels, shape, xkey, ykey, cfg, *, errors=True, equal=False, panel_in=(2.3, 2.2)):
    """The class map (and, with ``errors``, the final-error maps) of the panels, laid out as the kind's figure.

    Returns ([(figure, name)], [class-map data: {"figure", "title", "x", "y", "xs", "ys", "fractions"}])."""
    nrows, ncols = shape
    figs, maps = [], []
    legacy = any(not has_outcome(p.res) for p in panels)
    with style():
        fig = Figure(figsize=(panel_in[0] * ncols + 0.3, panel_in[1] * nrows + 0.7), layout="constrained")
        axs = fig.subplots(nrows, ncols, squeeze=False, sharex=True, sharey=True)
        seen = set()
        for p in panels:
            xs, ys, fr = _class_map(axs[p.row, p.col], p.res, p.cls, xkey, ykey, p.mask)
            seen |= {k for k in range(len(CLASS_NAMES)) if np.nan_to_num(fr[..., k]).max() > 0}
            maps.append(
                {"figure": f"{kind}_classes", "title": p.title, "x": xkey, "y": ykey, "xs": xs, "ys": ys, "fractions": fr}
            )
        _frame(axs, panels, xkey, ykey, equal)
        handles = _class_handles(seen, legacy)
        fig.legend(handles=handles, loc="outside lower center", ncols=min(3, len(handles)))
    figs.append((fig, f"{kind}_classes"))
    if not errors:
        return figs, maps
    with style():
        fig = Figure(figsize=(panel_in[0] * ncols + 1.1, 2 * panel_in[1] * nrows + 0.3), layout="constrained")
        axs = fig.subplots(2 * nrows, ncols, squeeze=False, sharex=True, sharey=True)
        pos_axs, ori_axs = axs[0::2], axs[1::2]
        m_pos, m_ori = _error_maps(
            [pos_axs[p.row, p.col] for p in panels], [ori_axs[p.row, p.col] for p in panels], panels, xkey, ykey, cfg
        )
        _frame(
            axs,
            [p._replace(row=2 * p.row, title=f"{p.title} · position") for p in panels]
            + [p._replace(row=2 * p.row + 1, title=f"{p.title} · orientation") for p in panels],
            xkey,
            ykey,
            equal,
        )
        tol = cfg.convergence
        # One bar to the right, the other below: two bars on the right, each over every other row, took the same
        # slot and overlapped.
        _error_colorbar(fig, m_pos, pos_axs.ravel().tolist(), "median final position error [m]", tol.pos_tol_m)
        _error_colorbar(
            fig, m_ori, ori_axs.ravel().tolist(), "median final orientation error [deg]", tol.ori_tol_deg, location="bottom"
        )
    figs.append((fig, f"{kind}_errors"))
    return figs, maps


def _frame(axs, panels, xkey, ykey, equal):
    """Titles, axis labels (outer panels only) and limits; grid positions without a panel are hidden."""
    used = {(p.row, p.col) for p in panels}
    nrows, ncols = axs.shape
    for p in panels:
        ax = axs[p.row, p.col]
        if p.title:
            ax.set_title(p.title)
        if equal:
            ax.set_aspect("equal")
    for r in range(nrows):
        for c in range(ncols):
            if (r, c) not in used:
                axs[r, c].set_visible(False)
                continue
            if r == nrows - 1 or (r + 1, c) not in used:
                axs[r, c].set_xlabel(_label(xkey))
            if c == 0:
                axs[r, c].set_ylabel(_label(ykey))


def _stack(ax, xs, fr, strict=None):
    """The class fractions against a swept value (stacked, summing to 1), the strict grade's success dashed."""
    xs, fr = np.asarray(xs, float), np.nan_to_num(np.asarray(fr, float))
    if len(xs) > 1:
        ax.stackplot(xs, fr.T, colors=CLASS_COLOURS, linewidth=0)
        ax.set_xlim(xs[0], xs[-1])
    else:  # one value: a stacked bar
        below = np.cumsum(fr, axis=1) - fr
        for k, colour in enumerate(CLASS_COLOURS):
            ax.bar(xs, fr[:, k], bottom=below[:, k], color=colour, width=1.0)
    if strict is not None:
        ax.plot(xs, strict, color="k", linestyle=(0, (4.0, 1.5)), linewidth=1.0, marker=".", ms=3)
    ax.set_ylim(0, 1)


def _strict_handle():
    return Line2D([], [], color="k", linestyle=(0, (4.0, 1.5)), linewidth=1.0, label="success, strict grade")


# --------------------------------------------------------------------------- kinds


def _variant_config(res, cfg):
    """The config a variant's results were run with (its manifest's), else the study's."""
    saved = (getattr(res, "manifest", None) or {}).get("config")
    return config_from_dict(saved, "<results>") if saved else cfg


def _pose_region(studies, cfg):
    first = next(iter(studies.values()))
    _need(first, "start.x", "start.y")
    levels = _levels(first["start.theta_deg"]) if "start.theta_deg" in first else np.array([np.nan])
    # At most _MAX_THETA_PANELS columns (the 10^6 map has 100 levels of theta_0): evenly spaced levels, the
    # extremes included; the summary table still has a row for every level.
    picks = np.unique(np.round(np.linspace(0, len(levels) - 1, min(len(levels), _MAX_THETA_PANELS))).astype(int))
    column = {int(level): c for c, level in enumerate(picks)}  # level index -> panel column
    thetas = levels[picks]
    names = list(studies)
    rows_tab, seen, panels = [], [], []
    with style():
        w = 2.3 * len(thetas) + 0.3
        fig = Figure(figsize=(w, 2.35 * len(names) + 0.6), layout="constrained")
        axs = fig.subplots(len(names), len(thetas), squeeze=False, sharex=True, sharey=True)
        if len(thetas) < len(levels):
            fig.suptitle(rf"$\theta_0$: {len(thetas)} of the {len(levels)} levels swept (the summary table has them all)")
        radii_of = {}  # (25)'s radii and the outline depend on the variant's object and gains
        for r, name in enumerate(names):
            res = studies[name]
            cls = rollout_classes(res)
            vcfg = _variant_config(res, cfg)
            inputs = {k: v for k, v in config_to_dict(vcfg).items() if k in ("gains", "control", "object", "robots")}
            key = json.dumps(inputs, sort_keys=True, default=str)  # what (25) and the outline are computed from
            if key not in radii_of:
                radii_of[key] = _eq25_radii(vcfg)
            radii = radii_of[key]
            outline = polygon_outline((0, 0, 0), object_vertices(vcfg.object.size, vcfg.object.polygon))
            level_of = _level_index(levels, res["start.theta_deg"]) if "start.theta_deg" in res else None
            for level, th in enumerate(levels):
                if level not in column:  # a row in the table, no panel
                    rows_tab.append(_pose_row(name, th, res, cls, np.flatnonzero(level_of == level)))
                    continue
                c = column[level]
                ax = axs[r, c]
                mask = np.ones(len(res["converged"]), bool) if level_of is None else level_of == level
                xs, ys, _, codes = _outcome_map(ax, res, "start.x", "start.y", mask)
                seen.extend(codes.ravel())
                ax.plot(*outline.T, color="k", lw=0.8)
                phi = np.linspace(0, 2 * np.pi, 200)
                for (_lab, rad), ls in zip(radii.items(), ("-", "--"), strict=False):
                    if rad is not None and np.isfinite(rad):
                        ax.plot(rad * np.cos(phi), rad * np.sin(phi), color="k", lw=0.8, ls=ls)
                ax.set_aspect("equal")
                ax.set_xlim(_edges(xs)[[0, -1]])
                ax.set_ylim(_edges(ys)[[0, -1]])
                title = "" if np.isnan(th) else rf"$\theta_0 = {th:.3g}^\circ$"
                if name is not None:
                    title = f"{name}: {title}" if title else name
                ax.set_title(title)
                panels.append(_Panel(r, c, title, res, cls, mask))
                if r == len(names) - 1:
                    ax.set_xlabel(_label("start.x"))
                if c == 0:
                    ax.set_ylabel(_label("start.y"))
                rows_tab.append(_pose_row(name, th, res, cls, np.flatnonzero(mask)))
        handles = _outcome_handles(seen)
        handles += [
            Line2D([], [], color="k", lw=0.8, ls=ls, label=f"(25) fails inside ({lab})")
            for (lab, rad), ls in zip(radii.items(), ("-", "--"), strict=False)
            if rad is not None and np.isfinite(rad)
        ]
        fig.legend(handles=handles, loc="outside lower center", ncols=min(4, len(handles)))
    more, maps = _companions("pose_region", panels, axs.shape, "start.x", "start.y", cfg, equal=True)
    return [(fig, "pose_region"), *more], rows_tab, maps


_MAX_THETA_PANELS = 7


def _pose_row(name, th, res, cls, idx) -> dict:
    """The pose-region summary row of one variant and one level of theta_0 (the rollouts ``idx``)."""
    dom, share = _dominant_failure(res, idx)
    return {
        "variant": name or "-",
        "theta0_deg": None if np.isnan(th) else float(th),
        "rollouts": len(idx),
        **class_rates(res, cls, idx),
        "median_final_pos_err_m": _median_err(res, idx),
        "median_final_ori_err_deg": _median_ori_deg(res, idx),
        "dominant_failure": dom,
        "dominant_share": share,
    }


@jax.jit
def _eq25_margins(g, k_min, k_max, rho_bar0, r_bar, eps_alpha):
    # one compiled call: op by op, each of the bisection's 124 evaluations ran a dozen small programs
    m = condition_margins(g, k_min, k_max, rho_bar0, r_bar, eps_alpha, plant="contacts")
    return {"printed": m.eq25_printed, "corrected": m.eq25_corrected}


def _eq25_radii(cfg):
    """Start distance (m) below which (25) fails, as printed and corrected (None if it never holds)."""
    g = gains_from_config(cfg, dtype=None)
    L, r_bar = condition_scales(cfg)
    c = cfg.control
    out = {}
    for lab in ("printed", "corrected"):
        f = lambda rho, lab=lab: float(_eq25_margins(g, c.k_min, c.k_max, rho / L, r_bar, c.eps_alpha)[lab])
        lo, hi = 1e-6, 1e4
        if f(hi) <= 0:
            out[lab] = None
            continue
        if f(lo) > 0:
            out[lab] = 0.0
            continue
        for _ in range(60):
            mid = math.sqrt(lo * hi)
            lo, hi = (mid, hi) if f(mid) <= 0 else (lo, mid)
        out[lab] = hi
    return out


def _tilt_deg(eye_z, target_y, cfg):
    ex, ey, _ = cfg.camera.eye
    tx, _, tz = cfg.camera.target
    return np.degrees(np.arctan2(eye_z - tz, np.hypot(ex - tx, ey - target_y)))


def _camera(studies, cfg):
    figs, rows_tab, maps = [], [], []
    for name, res in studies.items():
        _need(res, "camera.eye.z", "camera.target.y")
        focals = _levels(res["camera.focal_px"]) if "camera.focal_px" in res else np.array([cfg.camera.focal_px])
        cls = rollout_classes(res)
        masks = [np.isclose(res["camera.focal_px"], f) if "camera.focal_px" in res else None for f in focals]
        ori_norm = _log_norm(
            [cell_median(_ori_deg(res), _cells(res, "camera.eye.z", "camera.target.y", m)[2]) for m in masks], 1e-3
        )
        with style():
            fig = Figure(figsize=(COLUMN_WIDTH_IN * 0.9 * len(focals) + 0.8, 6.8), layout="constrained")
            axs = fig.subplots(3, len(focals), squeeze=False, sharex=True, sharey=True)
            for c, f in enumerate(focals):
                mask = masks[c]
                xs, ys, cells = _cells(res, "camera.eye.z", "camera.target.y", mask)
                succ = cell_mean(res["converged"], cells)
                err = cell_median(res["final_pos_err"], cells)
                ori = cell_median(_ori_deg(res), cells)
                m0 = axs[0, c].pcolormesh(_edges(xs), _edges(ys), succ, cmap="viridis", vmin=0, vmax=1)
                m1 = axs[1, c].pcolormesh(
                    _edges(xs),
                    _edges(ys),
                    np.ma.masked_invalid(np.log10(np.maximum(err, 1e-6))),
                    cmap="magma_r",
                    vmin=-3,
                    vmax=0.5,
                )
                m2 = axs[2, c].pcolormesh(
                    _edges(xs), _edges(ys), np.ma.masked_invalid(np.clip(ori, ori_norm.vmin, ori_norm.vmax)),
                    cmap="magma_r", norm=ori_norm,
                )  # fmt: skip
                X, Y = np.meshgrid(np.linspace(*_edges(xs)[[0, -1]], 60), np.linspace(*_edges(ys)[[0, -1]], 60))
                for ax in axs[:, c]:
                    cs = ax.contour(X, Y, _tilt_deg(X, Y, cfg), colors="w", linewidths=0.6, levels=6)
                    ax.clabel(cs, fmt="%g°", fontsize=6)
                axs[0, c].set_title(f"f = {f:g} px")
                axs[2, c].set_xlabel(_label("camera.eye.z"))
                idx = np.flatnonzero(np.ones(len(res["converged"]), bool) if mask is None else mask)
                best = np.unravel_index(np.nanargmax(succ), succ.shape)
                dom, share = _dominant_failure(res, idx)
                rows_tab.append(
                    {
                        "variant": name or "-",
                        "focal_px": float(f),
                        "rollouts": len(idx),
                        **class_rates(res, cls, idx),
                        "median_final_pos_err_m": _median_err(res, idx),
                        "median_final_ori_err_deg": _median_ori_deg(res, idx),
                        "dominant_failure": dom,
                        "dominant_share": share,
                        "best_cell": f"height {xs[best[1]]:g} m, look-at y {ys[best[0]]:g} m ({succ[best]:.0%})",
                    }
                )
            for r in range(3):
                axs[r, 0].set_ylabel(_label("camera.target.y"))
            fig.colorbar(m0, ax=axs[0, :], label="success rate (within tolerance)", shrink=0.9)
            fig.colorbar(m1, ax=axs[1, :], label=r"$\log_{10}$ median final position error [m]", shrink=0.9)
            _error_colorbar(fig, m2, axs[2, :].tolist(), "median final orientation error [deg]", cfg.convergence.ori_tol_deg)
        suffix = f"_{name}" if name else ""
        figs.append((fig, "camera" + suffix))
        panels = [_Panel(0, c, f"f = {f:g} px", res, cls, masks[c]) for c, f in enumerate(focals)]
        more, m = _companions("camera" + suffix, panels, (1, len(focals)), "camera.eye.z", "camera.target.y", cfg, errors=False)
        figs += more
        maps += m
    return figs, rows_tab, maps


def _friction(studies, cfg):
    figs, rows_tab, maps = [], [], []
    for name, res in studies.items():
        _need(res, "object.mu_f", "object.mu_c")
        cases = _case_names(res)
        cls = rollout_classes(res)
        seen, panels = [], []
        with style():
            fig = Figure(figsize=(COLUMN_WIDTH_IN * 0.85 * len(cases) + 0.3, 2.9), layout="constrained")
            axs = fig.subplots(1, len(cases), squeeze=False, sharey=True)[0]
            for c, cname in enumerate(cases):
                mask = res["case"] == c
                _xs, ys, cells, codes = _outcome_map(axs[c], res, "object.mu_f", "object.mu_c", mask)
                seen.extend(codes.ravel())
                # (22)'s direction where the cones do not bind (the largest mu_c): below
                # mu_c = tan|delta| it lies outside the friction cone and is clipped to it.
                top = mask & np.isclose(res["object.mu_c"], ys[-1])
                d = np.abs(np.asarray(res["delta"][top], float))
                d = d[np.isfinite(d)]
                if len(d):
                    mu_lim = math.tan(float(np.median(d)))
                    axs[c].axhline(mu_lim, color="k", lw=0.8, ls="--")
                axs[c].set_title(cname)
                axs[c].set_xlabel(_label("object.mu_f"))
                panels.append(_Panel(0, c, cname, res, cls, mask))
                for j, mc in enumerate(ys):
                    idx = np.concatenate(cells[j])
                    dom, share = _dominant_failure(res, idx)
                    rows_tab.append(
                        {
                            "variant": name or "-",
                            "case": cname,
                            "mu_c": float(mc),
                            "rollouts": len(idx),
                            **class_rates(res, cls, idx),
                            "median_final_pos_err_m": _median_err(res, idx),
                            "median_final_ori_err_deg": _median_ori_deg(res, idx),
                            "dominant_failure": dom,
                            "dominant_share": share,
                        }
                    )
            axs[0].set_ylabel(_label("object.mu_c"))
            handles = _outcome_handles(seen)
            handles.append(
                Line2D(
                    [], [], color="k", lw=0.8, ls="--", label=r"$\mu_c = \tan|\delta_{(22)}|$: below, (22) is clipped to the cone"
                )
            )
            fig.legend(handles=handles, loc="outside lower center", ncols=min(4, len(handles)))
        suffix = f"_{name}" if name else ""
        figs.append((fig, "friction" + suffix))
        more, m = _companions("friction" + suffix, panels, (1, len(cases)), "object.mu_f", "object.mu_c", cfg)
        figs += more
        maps += m
    return figs, rows_tab, maps


def _gain_regions(cfg, k_rho, ka, kp, rho0_m):
    """(printed ok, corrected ok) boolean grids over (k_phi rows, k_alpha cols)."""
    L, r_bar = condition_scales(cfg)
    A, P = np.meshgrid(ka, kp)

    def one(k_a, k_p):
        m = condition_margins(
            Gains(k_rho, k_a, k_p, cfg.gains.k_omega),
            cfg.control.k_min,
            cfg.control.k_max,
            rho0_m / L,
            r_bar,
            cfg.control.eps_alpha,
            plant="contacts",
        )
        return jnp.min(jnp.stack(m.printed())), jnp.min(jnp.stack(m.corrected()))

    pr, co = jax.vmap(one)(jnp.asarray(A.ravel()), jnp.asarray(P.ravel()))
    return np.asarray(pr).reshape(A.shape), np.asarray(co).reshape(A.shape)


def _gains(studies, cfg):
    figs, rows_tab, maps = [], [], []
    for name, res in studies.items():
        _need(res, "gains.k_alpha", "gains.k_phi")
        cls = rollout_classes(res)
        panels = []
        krs = _levels(res["gains.k_rho"]) if "gains.k_rho" in res else np.array([cfg.gains.k_rho])
        rho0 = float(np.min(res["rho0"]))
        with style():
            fig = Figure(figsize=(COLUMN_WIDTH_IN * 0.95 * len(krs) + 0.8, 3.2), layout="constrained")
            axs = fig.subplots(1, len(krs), squeeze=False, sharey=True)[0]
            for c, kr in enumerate(krs):
                ax = axs[c]
                mask = np.isclose(res["gains.k_rho"], kr) if "gains.k_rho" in res else None
                xs, ys, cells = _cells(res, "gains.k_alpha", "gains.k_phi", mask)
                succ = cell_mean(res["converged"], cells)
                mesh = ax.pcolormesh(_edges(xs), _edges(ys), succ, cmap="viridis", vmin=0, vmax=1)
                fa = np.linspace(*_edges(xs)[[0, -1]], 200)
                fp = np.linspace(*_edges(ys)[[0, -1]], 200)
                pr, co = _gain_regions(cfg, float(kr), fa, fp, rho0)
                halo = [patheffects.withStroke(linewidth=2.6, foreground="w")]
                c1 = ax.contour(fa, fp, pr, levels=[0], colors="k", linewidths=1.1, linestyles="-")
                c2 = ax.contour(fa, fp, co, levels=[0], colors="#D55E00", linewidths=1.1, linestyles="--")
                for cs in (c1, c2):
                    cs.set(path_effects=halo)
                prc, coc = _gain_regions(cfg, float(kr), xs, ys, rho0)
                ok_emp = succ >= 0.5
                counts = {}
                for lab, grid in (("printed", prc), ("corrected", coc)):
                    ok_an = grid > 0
                    counts[lab] = (int(np.sum(ok_an & ~ok_emp)), int(np.sum(~ok_an & ok_emp)), int(ok_an.size))
                ok_an = coc > 0
                if succ.size <= 400:  # a coarse grid: one marker per disagreeing cell
                    J, I = np.nonzero(ok_an & ~ok_emp)
                    ax.plot(xs[I], ys[J], "x", color="#D55E00", ms=5, mew=1.4, path_effects=halo)
                    J, I = np.nonzero(~ok_an & ok_emp)
                    ax.plot(xs[I], ys[J], "o", mfc="k", mec="w", ms=3.2, mew=0.6)
                else:  # a fine grid: hatch the disagreeing regions
                    ax.pcolor(
                        _edges(xs),
                        _edges(ys),
                        np.ma.masked_where(~(ok_an & ~ok_emp), succ),
                        hatch="xxxx",
                        facecolor="none",
                        edgecolor="#D55E00",
                        lw=0,
                    )
                    ax.pcolor(
                        _edges(xs),
                        _edges(ys),
                        np.ma.masked_where(~(~ok_an & ok_emp), succ),
                        hatch="....",
                        facecolor="none",
                        edgecolor="k",
                        lw=0,
                    )
                ax.set_title(rf"$k_\rho = {kr:g}$ 1/s")
                ax.set_xlabel(_label("gains.k_alpha"))
                ax.set_xlim(_edges(xs)[[0, -1]])
                ax.set_ylim(_edges(ys)[[0, -1]])
                panels.append(_Panel(0, c, rf"$k_\rho = {kr:g}$ 1/s", res, cls, mask))
                idx = np.concatenate([i for row in cells for i in row])
                rows_tab.append(
                    {
                        "variant": name or "-",
                        "k_rho": float(kr),
                        "cells": int(succ.size),
                        **class_rates(res, cls, idx),
                        "median_final_pos_err_m": _median_err(res, idx),
                        "median_final_ori_err_deg": _median_ori_deg(res, idx),
                        "cells_ok_empirical": int(ok_emp.sum()),
                        "cells_ok_printed": int((prc > 0).sum()),
                        "cells_ok_corrected": int((coc > 0).sum()),
                        "printed_optimistic": counts["printed"][0],
                        "printed_conservative": counts["printed"][1],
                        "corrected_optimistic": counts["corrected"][0],
                        "corrected_conservative": counts["corrected"][1],
                    }
                )
            axs[0].set_ylabel(_label("gains.k_phi"))
            fig.colorbar(mesh, ax=axs, label="success rate", shrink=0.9)
            handles = [
                Line2D([], [], color="k", lw=1.1, label="(19), (20), (25), (26) as printed hold inside"),
                Line2D([], [], color="#D55E00", lw=1.1, ls="--", label="corrected conditions hold inside"),
            ]
            if succ.size <= 400:
                handles += [
                    Line2D(
                        [], [], ls="none", marker="x", color="#D55E00", mew=1.4, label="corrected hold, map fails (optimistic)"
                    ),
                    Line2D([], [], ls="none", marker="o", mfc="k", mec="w", label="corrected fail, map succeeds (conservative)"),
                ]
            else:
                handles += [
                    Patch(facecolor="w", edgecolor="#D55E00", hatch="xxxx", label="corrected hold, map fails (optimistic)"),
                    Patch(facecolor="w", edgecolor="k", hatch="....", label="corrected fail, map succeeds (conservative)"),
                ]
            fig.legend(handles=handles, loc="outside lower center", ncols=2)
        suffix = f"_{name}" if name else ""
        figs.append((fig, "gains" + suffix))
        more, m = _companions("gains" + suffix, panels, (1, len(krs)), "gains.k_alpha", "gains.k_phi", cfg, panel_in=(2.6, 2.4))
        figs += more
        maps += m
    return figs, rows_tab, maps


def _image_size_px(cfg, focal):
    """sqrt of the area (px²) of the object's top face in the image at the target pose, for a focal length."""
    cam = camera_from_config(cfg, dtype=None, focal_px=float(focal))
    size = np.asarray(cfg.object.size, float)
    corners = object_vertices(size, cfg.object.polygon)  # the top face's corners at the target pose (0, 0, 0)
    uv, _ = project(cam, jnp.asarray(np.c_[corners, np.full(len(corners), size[2])]))
    uv = np.asarray(uv, float)
    x, y = uv[:, 0], uv[:, 1]
    area = 0.5 * abs(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1)))
    return math.sqrt(area)


def _stack_figure(name, stacks, shape, xlabel, legacy: bool):
    """Class fractions (stacked) against a swept value, one panel per entry of ``stacks``
    ({"row", "col", "title", "xs", "fractions", "strict"}); returns ((figure, name), class data)."""
    nrows, ncols = shape
    with style():
        fig = Figure(figsize=(1.9 * ncols + 0.3, 1.7 * nrows + 0.7), layout="constrained")
        axs = fig.subplots(nrows, ncols, squeeze=False, sharex=True, sharey=True)
        seen = set()
        used = {(st["row"], st["col"]) for st in stacks}
        for st in stacks:
            ax = axs[st["row"], st["col"]]
            _stack(ax, st["xs"], st["fractions"], st["strict"])
            seen |= {k for k in range(len(CLASS_NAMES)) if np.nan_to_num(st["fractions"][..., k]).max() > 0}
            ax.set_title(st["title"])
        for r in range(nrows):
            for c in range(ncols):
                if (r, c) not in used:
                    axs[r, c].set_visible(False)
                    continue
                if r == nrows - 1 or (r + 1, c) not in used:
                    axs[r, c].set_xlabel(xlabel)
                if c == 0:
                    axs[r, c].set_ylabel("share of rollouts")
        handles = _class_handles(seen, legacy)
        if any(st["strict"] is not None for st in stacks):
            handles.append(_strict_handle())
        fig.legend(handles=handles, loc="outside lower center", ncols=min(3, len(handles)))
    data = [{"figure": name, "title": st["title"], "x": xlabel, "xs": np.asarray(st["xs"], float),
             "fractions": np.asarray(st["fractions"], float)} for st in stacks]  # fmt: skip
    return (fig, name), data


def _level_stats(res, cls, idx):
    """(table rates, class fractions, median final position error, median final orientation error [deg])."""
    return class_rates(res, cls, idx), class_fractions(cls[idx]), _median_err(res, idx), _median_ori_deg(res, idx)


def _error_axes(ax_pos, ax_ori, cfg):
    """Logarithmic error axes (ticks at 1, 2, 5 per decade, plain numbers), the user's tolerance dotted."""
    ax_pos.set_ylabel("median final\nposition error [m]")
    ax_ori.set_ylabel("median final\norientation error [deg]")
    for ax, tol in ((ax_pos, cfg.convergence.pos_tol_m), (ax_ori, cfg.convergence.ori_tol_deg)):
        ax.set_yscale("log")
        ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.axhline(tol, color="0.45", linewidth=0.7, linestyle=(0, (1.0, 1.5)), zorder=1)


def _tolerance_handle():
    return Line2D([], [], color="0.45", linewidth=0.7, linestyle=(0, (1.0, 1.5)), label="the user's tolerance")


def _strict_line_handle():
    return Line2D([], [], color="0.2", linewidth=0.6, marker="x", ms=2.5, label="thin, ×: success, strict grade")


def _rectifier(studies, cfg):
    first = next(iter(studies.values()))
    _need(first, "camera.noise_px")
    rows_tab, stacks = [], []
    with style():
        fig = Figure(figsize=(3 * COLUMN_WIDTH_IN * 0.75, 2.6), layout="constrained")
        ax0, ax1, ax2 = fig.subplots(1, 3)
        handles = []
        for v, (name, res) in enumerate(studies.items()):
            cls = rollout_classes(res)
            focals = _levels(res["camera.focal_px"]) if "camera.focal_px" in res else np.array([cfg.camera.focal_px])
            for s, f in enumerate(focals):
                size = _image_size_px(cfg, f)
                mask = np.isclose(res["camera.focal_px"], f) if "camera.focal_px" in res else np.ones(len(res["converged"]), bool)
                sig = _levels(res["camera.noise_px"][mask])
                stats = []
                for sg in sig:
                    idx = np.flatnonzero(mask & np.isclose(res["camera.noise_px"], sg))
                    stats.append(_level_stats(res, cls, idx))
                    dom, share = _dominant_failure(res, idx)
                    rows_tab.append(
                        {
                            "mode": name or cfg.rectifier.mode,
                            "image_size_px": round(size, 1),
                            "noise_px": float(sg),
                            "rollouts": len(idx),
                            **stats[-1][0],
                            "median_final_pos_err_m": stats[-1][2],
                            "median_final_ori_err_deg": stats[-1][3],
                            "dominant_failure": dom,
                            "dominant_share": share,
                        }
                    )
                kw = {
                    "color": COLOURS[v % len(COLOURS)],
                    "ls": LINE_STYLES[s % len(LINE_STYLES)],
                    "lw": 1.0,
                    "marker": ".",
                    "ms": 3,
                }
                strict = [st[0].get("strict_success_rate", np.nan) for st in stats] if "strict_converged" in res else None
                ax0.plot(sig, [st[0]["success_rate"] for st in stats], **kw)
                if strict is not None:
                    ax0.plot(sig, strict, **{**kw, "lw": 0.6, "marker": "x", "ms": 2.5})
                ax1.plot(sig, [st[2] for st in stats], **kw)
                ax2.plot(sig, [st[3] for st in stats], **kw)
                label = f"{name or cfg.rectifier.mode}, object {size:.0f} px"
                handles.append(Line2D([], [], label=label, **kw))
                stacks.append({"row": v, "col": s, "title": label, "xs": sig, "fractions": np.array([st[1] for st in stats]),
                               "strict": strict})  # fmt: skip
        ax0.set_ylim(-0.03, 1.03)
        ax0.set_ylabel("success rate (within tolerance)")
        _error_axes(ax1, ax2, cfg)
        for ax in (ax0, ax1, ax2):
            ax.set_xlabel(_label("camera.noise_px"))
        handles += [_tolerance_handle()] + ([_strict_line_handle()] if any(st["strict"] is not None for st in stacks) else [])
        fig.legend(handles=handles, loc="outside right upper", fontsize=6)
    shape = (max(st["row"] for st in stacks) + 1, max(st["col"] for st in stacks) + 1)
    legacy = any(not has_outcome(r) for r in studies.values())
    classes, maps = _stack_figure("rectifier_classes", stacks, shape, _label("camera.noise_px"), legacy)
    return [(fig, "rectifier"), classes], rows_tab, maps


def _noise(studies, cfg):
    figs, rows_tab, maps = [], [], []
    for name, res in studies.items():
        _need(res, "camera.noise_px")
        cases = _case_names(res)
        cls = rollout_classes(res)
        stacks = []
        with style():
            fig = Figure(figsize=(3 * COLUMN_WIDTH_IN * 0.75, 2.5), layout="constrained")
            ax0, ax1, ax2 = fig.subplots(1, 3)
            for c, cname in enumerate(cases):
                mask = res["case"] == c
                sig = _levels(res["camera.noise_px"][mask])
                rate, lo, hi, med, q1, q3, ori, fr, strict = ([] for _ in range(9))
                for sg in sig:
                    idx = np.flatnonzero(mask & np.isclose(res["camera.noise_px"], sg))
                    rates, frac, _, o = _level_stats(res, cls, idx)
                    k, n = int(res["converged"][idx].sum()), len(idx)
                    a, b = _wilson(k, n)
                    rate.append(k / n), lo.append(a), hi.append(b), ori.append(o), fr.append(frac)
                    strict.append(rates.get("strict_success_rate", np.nan))
                    e = np.asarray(res["final_pos_err"][idx], float)
                    e = e[np.isfinite(e)]
                    med.append(np.median(e) if len(e) else np.nan)
                    q1.append(np.percentile(e, 25) if len(e) else np.nan)
                    q3.append(np.percentile(e, 75) if len(e) else np.nan)
                    dom, share = _dominant_failure(res, idx)
                    rows_tab.append(
                        {
                            "variant": name or "-",
                            "case": cname,
                            "noise_px": float(sg),
                            "rollouts": n,
                            **rates,
                            "ci95": f"[{a:.2f}, {b:.2f}]",
                            "median_final_pos_err_m": med[-1],
                            "median_final_ori_err_deg": o,
                            "dominant_failure": dom,
                            "dominant_share": share,
                        }
                    )
                col, ls = COLOURS[c % len(COLOURS)], LINE_STYLES[c % len(LINE_STYLES)]
                has_strict = "strict_converged" in res
                ax0.plot(sig, rate, color=col, ls=ls, lw=1.0, label=cname)
                ax0.fill_between(sig, lo, hi, color=col, alpha=0.15, lw=0)
                if has_strict:
                    ax0.plot(sig, strict, color=col, ls=ls, lw=0.6, marker="x", ms=2.5)
                ax1.plot(sig, med, color=col, ls=ls, lw=1.0, label=cname)
                ax1.fill_between(sig, q1, q3, color=col, alpha=0.15, lw=0)
                ax2.plot(sig, ori, color=col, ls=ls, lw=1.0, label=cname)
                stacks.append({"row": 0, "col": c, "title": cname, "xs": sig, "fractions": np.array(fr),
                               "strict": strict if has_strict else None})  # fmt: skip
            ax0.set_ylim(-0.03, 1.03)
            ax0.set_ylabel("success rate (95 % CI)")
            _error_axes(ax1, ax2, cfg)
            ax1.set_ylabel("final position error [m]\n(median, quartiles)")
            for ax in (ax0, ax1, ax2):
                ax.set_xlabel(_label("camera.noise_px"))
            extra = [_tolerance_handle()] + ([_strict_line_handle()] if "strict_converged" in res else [])
            handles = [*ax0.get_legend_handles_labels()[0], *extra]  # below the panels: inside, it hid the curves
            fig.legend(handles=handles, loc="outside lower center", ncols=min(5, len(handles)))
        suffix = f"_{name}" if name else ""
        figs.append((fig, "noise" + suffix))
        classes, m = _stack_figure(
            "noise_classes" + suffix, stacks, (1, len(cases)), _label("camera.noise_px"), not has_outcome(res)
        )
        figs.append(classes)
        maps += m
    return figs, rows_tab, maps


def _auto_levels(x):
    """(group of each rollout, the groups' x positions, whether binned): a distribution axis of more than
    12 values in 10 quantile bins, else its values."""
    lv = _levels(x)
    if len(lv) > 12:
        edges = np.quantile(x, np.linspace(0, 1, 11))
        b = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, 9)
        return b, np.array([(edges[i] + edges[i + 1]) / 2 for i in range(10)]), True
    return np.searchsorted(lv, x), lv, False


def _auto(studies, cfg):
    figs, rows_tab, maps = [], [], []
    for name, res in studies.items():
        keys = list(res.manifest["axes"]) or ["case"]
        cls = rollout_classes(res)
        has_strict = "strict_converged" in res
        stacks = []
        with style():
            fig = Figure(figsize=(COLUMN_WIDTH_IN * 0.8 * len(keys) + 0.5, 5.8), layout="constrained")
            axs = fig.subplots(4, len(keys), squeeze=False, sharex="col", sharey="row")
            for c, key in enumerate(keys):
                x = np.asarray(res[key], float)
                group, pos, binned = _auto_levels(x)
                stats = [_level_stats(res, cls, np.flatnonzero(group == g)) for g in range(len(pos))]
                rate = [st[0]["success_rate"] for st in stats]
                strict = [st[0].get("strict_success_rate", np.nan) for st in stats] if has_strict else None
                axs[0, c].plot(pos, rate, "o-", color=COLOURS[0], lw=1.0, ms=3)
                if strict is not None:
                    axs[0, c].plot(pos, strict, color="k", ls=(0, (4.0, 1.5)), lw=0.9, marker="x", ms=2.5)
                _stack(axs[1, c], pos, np.array([st[1] for st in stats]))
                axs[2, c].plot(pos, [st[2] for st in stats], "o-", color=COLOURS[1], lw=1.0, ms=3)
                axs[3, c].plot(pos, [st[3] for st in stats], "o-", color=COLOURS[1], lw=1.0, ms=3)
                stacks.append({"row": 1, "col": c, "title": key, "xs": pos, "fractions": np.array([st[1] for st in stats]),
                               "strict": strict})  # fmt: skip
                if not binned:
                    for v, st in zip(pos, stats, strict=True):
                        rows_tab.append({"variant": name or "-", "axis": key, "value": float(v), "rollouts": int(np.sum(np.isclose(x, v))),
                                         **st[0], "median_final_pos_err_m": st[2], "median_final_ori_err_deg": st[3]})  # fmt: skip
                axs[3, c].set_xlabel(_label(key))
                axs[0, c].set_ylim(-0.03, 1.03)
            axs[0, 0].set_ylabel("success rate")
            axs[1, 0].set_ylabel("share of rollouts")
            _error_axes(axs[2, 0], axs[3, 0], cfg)
            for c in range(1, len(keys)):
                for r, tol in ((2, cfg.convergence.pos_tol_m), (3, cfg.convergence.ori_tol_deg)):
                    axs[r, c].axhline(tol, color="0.45", linewidth=0.7, linestyle=(0, (1.0, 1.5)), zorder=1)
            handles = [Line2D([], [], color=COLOURS[0], marker="o", ms=3, lw=1.0, label="success (within tolerance)")]
            handles += [_strict_handle()] if has_strict else []
            handles += _class_handles({k for st in stacks for k in range(len(CLASS_NAMES)) if st["fractions"][:, k].max() > 0},
                                      not has_outcome(res))  # fmt: skip
            handles.append(_tolerance_handle())
            fig.legend(handles=handles, loc="outside lower center", ncols=min(3, len(handles)))
        suffix = f"_{name}" if name else ""
        figs.append((fig, "success" + suffix))
        maps += [{"figure": "success" + suffix, "title": st["title"], "x": st["title"], "xs": st["xs"],
                  "fractions": st["fractions"]} for st in stacks]  # fmt: skip
    return figs, rows_tab, maps


_KINDS = {
    "pose_region": _pose_region,
    "camera": _camera,
    "friction": _friction,
    "gains": _gains,
    "rectifier": _rectifier,
    "noise": _noise,
    "auto": _auto,
}
assert set(_KINDS) == set(FIGURE_KINDS)  # the config's sweep.figures options, each drawn here


# --------------------------------------------------------------------------- entry point


def _markdown(rows) -> str:
    if not rows:
        return "(no rows)\n"
    cols = list(rows[0])
    for r in rows[1:]:
        cols += [c for c in r if c not in cols]
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        out.append("| " + " | ".join(_fmt(r.get(c)) for c in cols) + " |")
    return "\n".join(out) + "\n"


def _json_safe(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, (np.floating,)):
        return _json_safe(float(v))
    if isinstance(v, (np.integer,)):
        return int(v)
    return v


def _headline(kind: str, studies) -> tuple[str, dict]:
    """The summary's first lines (the classes' shares of all rollouts, the strict grade's success) and its counts."""
    every = list(studies.values())
    n = sum(len(r["converged"]) for r in every)
    counts = np.sum([np.bincount(rollout_classes(r), minlength=len(CLASS_NAMES)) for r in every], axis=0)
    ok = sum(int(np.sum(r["converged"])) for r in every)
    pct = lambda k: f"{k / max(n, 1):.1%}"
    doc: dict = {"rollouts": n, "converged": ok, "classes": dict(zip(CLASS_NAMES, map(int, counts), strict=True))}
    if not all(has_outcome(r) for r in every):
        doc["format"] = "legacy"
        return f"# {kind}: {n} rollouts, {pct(ok)} converged\n\nNote: {LEGACY_NOTE}.\n\n", doc
    doc["format"] = "outcome"
    head = (
        f"# {kind}: {n} rollouts: {pct(counts[0])} converged, {pct(counts[1])} stopped outside tolerance, "
        f"{pct(counts[2] + counts[3] + counts[4])} failed ({pct(counts[2])} early, {pct(counts[3])} in the endgame)\n\n"
    )
    if all("strict_converged" in r for r in every):
        doc["strict_converged"] = strict = sum(int(np.sum(r["strict_converged"])) for r in every)
        head += f"The strict grade (the earlier evaluation) counts {pct(strict)} converged.\n\n"
    return head, doc


_RATES_NOTE = (
    "Rates per row: success = converged (the true final pose within convergence.pos_tol_m and ori_tol_deg); "
    "stopped = the controller stopped itself outside that tolerance; failed = every other end, early or in the "
    "endgame (within convergence.endgame_m of the target); strict = success as the earlier, strict evaluation "
    "graded it. Final errors are medians over all the row's rollouts.\n\n"
)


def plot_results(studies: dict, cfg, fig_dir, kind: str | None = None, log=print, source: str = "") -> dict:
    """Draw the figures and summary table of loaded results ({variant: Results}, as ``load_study`` gives).

    Results without the outcome classes (written by older versions) are drawn from ``converged`` and
    ``failure`` alone, and the summary says so.  Returns {"figures": [paths], "rows": [...], "kind", "dir",
    "classes": [class data per panel: {"figure", "title", "xs", ("ys",) "fractions"}]}; the fractions sum to 1
    over the classes in each cell or level that holds rollouts (NaN where none does).
    """
    kind = kind or cfg.sweep.figures
    if kind not in _KINDS:
        raise ValueError(f"unknown figure kind {kind!r} (known: {', '.join(_KINDS)})")
    t0 = time.perf_counter()
    with on_host():  # the figures' few eager JAX calls (the pushing points and margins of (23)-(26), a projection)
        figs, rows, maps = _KINDS[kind](studies, cfg)
    fig_dir = Path(fig_dir)
    t1 = time.perf_counter()
    paths = save_all(figs, fig_dir)
    t2 = time.perf_counter()
    rows = [{k: _json_safe(v) for k, v in r.items()} for r in rows]
    head, doc = _headline(kind, studies)
    made = f"Made by `pushvs plot {source}` from the saved results.\n\n" if source else ""
    (fig_dir / "summary.md").write_text(head + made + _RATES_NOTE + _markdown(rows))
    (fig_dir / "summary.json").write_text(json.dumps({"kind": kind, **doc, "rows": rows}, indent=2))
    table = _markdown(rows).rstrip().splitlines()
    if len(table) > 32:  # the whole table is in summary.md
        table = [*table[:32], f"... {len(table) - 32} more rows in {fig_dir / 'summary.md'}"]
    log("\n".join(table))
    if doc["format"] == "legacy":
        log(f"note: {LEGACY_NOTE}")
    log(
        f"figures: {', '.join(sorted({str(Path(p).with_suffix('')) for p in paths}))} (.png, .pdf); table: {fig_dir / 'summary.md'}"
        f" (drawn in {t1 - t0:.1f} s, written in {t2 - t1:.1f} s)"
    )
    return {"figures": paths, "rows": rows, "kind": kind, "dir": str(fig_dir), "classes": maps}


def plot_study(
    out_dir, fig_dir=None, kind: str | None = None, log=print, partial: bool = False, studies: dict | None = None
) -> dict:
    """Redraw the figures and summary table of a saved sweep; returns ``plot_results``'s dict.

    kind: override the run's ``sweep.figures``.  Raises FileNotFoundError /
    ValueError (from ``load_results``) for a directory without a finished run,
    and ValueError naming the missing axes when the kind does not fit the run.
    partial: a study some of whose variants have not run (``pushvs run
    --variant``): draw the finished ones, naming the others in the log
    (FileNotFoundError when none has finished).
    studies: the run's results as ``load_study(out_dir)`` gave them, where the caller has loaded them already
    (``pushvs run``, which prints their summary first); loaded here otherwise.
    """
    out = Path(out_dir)
    if studies is None:
        studies = load_study(out, partial=partial, log=log)
    first = next(iter(studies.values()))
    if (out / STUDY).exists():
        cfg_dict = json.loads((out / STUDY).read_text())["config"]
    else:
        cfg_dict = first.manifest["config"]
    cfg = config_from_dict(cfg_dict, str(out / "manifest.json"))
    kind = kind or cfg.sweep.figures
    if kind not in _KINDS:
        raise ValueError(f"unknown figure kind {kind!r} (known: {', '.join(_KINDS)})")
    try:
        return plot_results(studies, cfg, Path(fig_dir) if fig_dir is not None else out / "figures", kind, log, str(out))
    except _Need as e:
        raise ValueError(f"{out}: figures {kind!r} {e}") from None
