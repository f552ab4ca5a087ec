"""Per-cell reductions of a map's rollouts, vectorised: the mean, median, most frequent key and class shares
of the rollouts in each cell of a grid over two swept axes.

``cells`` is the nested list that ``viz.sweeps`` builds, ``cells[j][i]`` the indices of the rollouts in the
cell at the j-th level of the y axis and the i-th of the x axis.  Each function makes one pass over all the
rollouts (a 10^6-rollout map has up to 10^6 cells; a reduction per cell in Python costs seconds there) and
returns what the per-cell numpy call would: ``np.mean``, ``np.median`` of the finite values,
``class_fractions``; NaN for an empty cell.
"""

from __future__ import annotations

import numpy as np

from .classes import CLASS_NAMES


def cell_members(cells):
    """(indices, cell numbers, cell count): every rollout of ``cells`` (the nested index lists of the module docstring) and the
    number of its cell, row-major over (y, x)."""
    sizes = np.fromiter((len(idx) for row in cells for idx in row), int)
    idx = np.concatenate([np.asarray(i, int) for row in cells for i in row]) if sizes.sum() else np.zeros(0, int)
    return idx, np.repeat(np.arange(len(sizes)), sizes), len(sizes)


def _grid(cells, flat) -> np.ndarray:
    return np.asarray(flat, float).reshape(len(cells), -1)


def cell_mean(values, cells) -> np.ndarray:
    """Mean of ``values`` per cell, NaN for an empty cell."""
    idx, cell, n = cell_members(cells)
    count = np.bincount(cell, minlength=n)
    total = np.bincount(cell, weights=np.asarray(values, float)[idx], minlength=n)
    return _grid(cells, np.where(count > 0, total / np.maximum(count, 1), np.nan))


def cell_median(values, cells) -> np.ndarray:
    """Median of the finite ``values`` per cell (as ``np.median``: the mean of the two middle values of an
    even count), NaN where a cell has none.  One sort over all the rollouts: a 10^6-rollout map has 10^4-10^6
    cells, and a median per cell in Python costs seconds."""
    idx, cell, n = cell_members(cells)
    v = np.asarray(values, float)[idx]
    ok = np.isfinite(v)
    v, cell = v[ok], cell[ok]
    order = np.lexsort((v, cell))
    v = v[order]
    count = np.bincount(cell, minlength=n)
    start = np.cumsum(count) - count
    out = np.full(n, np.nan)
    has = count > 0
    lo, hi = start[has] + (count[has] - 1) // 2, start[has] + count[has] // 2
    out[has] = (v[lo] + v[hi]) / 2
    return _grid(cells, out)


def cell_mode(keys, cells) -> np.ndarray:
    """The most frequent of the integer ``keys`` per cell (the smallest on a tie), NaN for an empty cell."""
    idx, cell, n = cell_members(cells)
    k = np.asarray(keys, int)[idx]
    codes, inv = np.unique(k, return_inverse=True)
    counts = np.zeros((n, max(len(codes), 1)), int)
    np.add.at(counts, (cell, inv.reshape(-1)), 1)
    out = np.where(counts.sum(axis=1) > 0, codes[np.argmax(counts, axis=1)] if len(codes) else np.nan, np.nan)
    return _grid(cells, out)


def cell_class_fractions(cls, cells) -> np.ndarray:
    """(len(ys), len(xs), len(CLASS_NAMES)): ``class_fractions`` of each cell, NaN for an empty cell."""
    idx, cell, n = cell_members(cells)
    k = len(CLASS_NAMES)
    counts = np.zeros((n, k), float)
    np.add.at(counts, (cell, np.asarray(cls, int)[idx]), 1.0)
    size = counts.sum(axis=1, keepdims=True)
    fr = np.where(size > 0, counts / np.maximum(size, 1.0), np.nan)
    return fr.reshape(len(cells), -1, k)
