"""The house style of every figure: paper rc settings, palette, line styles, saving as PNG and PDF.

All figure modules (``viz.paper``, ``viz.sweeps``, ``viz.optimize``) draw
inside :func:`style` and write with :func:`save`; they pick colours from
:data:`COLOURS` and line styles from :data:`LINE_STYLES`.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import matplotlib as mpl
import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

from ..geometry import box_corners, centred_polygon
from .figure_files import PNG_DPI, write_figure, write_figures

__all__ = [
    "COLOURS",
    "COLUMN_WIDTH_IN",
    "LINE_STYLES",
    "PAPER_RC",
    "PNG_DPI",
    "TARGET_LINE",
    "box_outline",
    "object_vertices",
    "polygon_outline",
    "save",
    "save_all",
    "style",
    "target_patch",
]

# One column of a two-column paper (IEEE: 3.5 in).
COLUMN_WIDTH_IN = 3.5

PAPER_RC: dict[str, Any] = {
    "font.family": "serif",
    "font.serif": ["STIXGeneral", "DejaVu Serif", "Times New Roman", "Times"],
    "mathtext.fontset": "stix",
    "font.size": 8.0,
    "axes.labelsize": 8.0,
    "axes.titlesize": 8.0,
    "legend.fontsize": 7.0,
    "xtick.labelsize": 7.0,
    "ytick.labelsize": 7.0,
    "axes.linewidth": 0.6,
    "xtick.major.width": 0.6,
    "ytick.major.width": 0.6,
    "xtick.minor.width": 0.4,
    "ytick.minor.width": 0.4,
    "xtick.major.size": 3.0,
    "ytick.major.size": 3.0,
    "xtick.direction": "in",
    "ytick.direction": "in",
    "xtick.top": True,
    "ytick.right": True,
    "axes.unicode_minus": True,
    "legend.frameon": True,
    "legend.framealpha": 0.9,
    "legend.edgecolor": "0.8",
    "legend.fancybox": False,
    "legend.handlelength": 2.6,
    "legend.borderaxespad": 0.4,
    "lines.solid_capstyle": "round",
    "lines.dash_capstyle": "butt",
    "pdf.fonttype": 42,
    "ps.fonttype": 42,
    "svg.fonttype": "none",
    "savefig.dpi": PNG_DPI,
    "figure.dpi": 100,
    "hatch.linewidth": 0.5,
}

# Okabe-Ito, colour-blind safe (yellow left out: too light on white).
COLOURS = ["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000"]
# One line style per case (Fig. 6: "each type of line represents a different
# simulation"); pure dotted is kept for nothing so thin overlays stay distinct.
LINE_STYLES: list = [
    "-",
    (0, (5.0, 2.0)),
    (0, (6.0, 1.8, 1.2, 1.8)),
    (0, (1.2, 1.4)),
    (0, (8.0, 1.5, 1.2, 1.5, 1.2, 1.5)),
    (0, (3.0, 1.0)),
]


@contextmanager
def style() -> Iterator[None]:
    """The paper's rc settings (:data:`PAPER_RC`) for the figures built inside the context."""
    with mpl.rc_context(PAPER_RC):  # type: ignore[arg-type]  # matplotlib spells the keys as literals
        yield


def save(fig: Figure, out_dir, name: str) -> list[str]:
    """Write ``fig`` as ``<out_dir>/<name>.png`` (:data:`PNG_DPI`) and ``.pdf`` (vector, fonts embedded).

    Args:
        fig: the figure.
        out_dir: the folder (made if missing); None writes nothing.
        name: the file name without extension.

    Returns:
        The written paths (PNG, then PDF); empty when ``out_dir`` is None.
    """
    return write_figure(fig, out_dir, name)


def save_all(figs: list[tuple[Figure, str]], out_dir) -> list[str]:
    """``save`` for every ``(figure, name)``, the large ones written side by side by worker processes
    (``viz.figure_files.write_figures``; ``$PUSHVS_FIGURE_WORKERS=1`` writes them one by one here)."""
    return write_figures(figs, out_dir)


def object_vertices(size, polygon=None) -> np.ndarray:
    """The object's body-frame top face (N, 2) m, counter-clockwise: ``polygon`` (object.polygon, centred at its
    area centroid here) where given, else the corners of the box of ``size``."""
    if polygon is not None and len(polygon):
        return np.asarray(centred_polygon(polygon), dtype=float)
    return np.asarray(box_corners(np.asarray(size, dtype=float)), dtype=float)


def box_outline(pose, size) -> np.ndarray:
    """The box's footprint at ``pose`` = (x, y, θ) as a closed (5, 2) polygon in world metres.

    ``size`` = (x extent, y extent[, height]): the body x axis is the box's
    width direction, body y its forward direction; body → world is the CCW
    rotation by θ.  Corners run CCW from the rear-left one; the first corner
    is repeated at the end.  A NaN pose gives NaN corners.
    """
    return polygon_outline(pose, np.asarray(box_corners(np.asarray(size, dtype=float)), dtype=float))


def polygon_outline(pose, vertices) -> np.ndarray:
    """A body-frame polygon ``vertices`` (N, 2) m placed at ``pose`` = (x, y, θ): the closed (N + 1, 2) outline
    in world metres (body → world the CCW rotation by θ; the first vertex repeated at the end)."""
    x, y, th = (float(v) for v in np.asarray(pose, dtype=float).reshape(-1)[:3])
    body = np.asarray(vertices, dtype=float)
    body = np.concatenate([body, body[:1]])
    c, s = math.cos(th), math.sin(th)
    rot = np.array([[c, -s], [s, c]])
    return body @ rot.T + np.array([x, y])


# The target's outline (the object at the target pose, on the floor or in the target image): dashed, hatched.
TARGET_LINE: dict[str, Any] = {"linestyle": (0, (3.0, 1.5)), "linewidth": 0.9, "hatch": "////"}


def target_patch(vertices, edgecolor: str = "0.15") -> Polygon:
    """The target's outline through ``vertices`` (N, 2) as an unfilled patch in the :data:`TARGET_LINE` style."""
    return Polygon(np.asarray(vertices, dtype=float), closed=True, facecolor="none", edgecolor=edgecolor, zorder=2, **TARGET_LINE)
