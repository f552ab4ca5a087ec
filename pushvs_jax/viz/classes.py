"""The outcome classes that every sweep figure and summary table shows, from saved results only.

A rollout falls in one class (``CLASS_NAMES``, index = class code):

* ``converged``: the true final pose within the user's tolerance (``failures.Outcome.CONVERGED``);
* ``stopped_outside_tolerance``: the controller stopped itself from its image, outside the tolerance;
* ``failed_early`` / ``failed_endgame``: failed (``Outcome.FAILED``) farther than / within
  ``convergence.endgame_m`` of the target (``failures.Phase``);
* ``failed``: failed with no phase recorded: results written before the outcome classes (no ``outcome``
  field), whose ``converged`` and ``failure`` are the earlier evaluation's (the strict grade).

``has_outcome(res)`` tells the two formats apart; every function here takes either.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..failures import Outcome, Phase

__all__ = [
    "CLASS_COLOURS",
    "CLASS_LABELS",
    "CLASS_NAMES",
    "CONVERGED",
    "FAILED",
    "FAILED_EARLY",
    "FAILED_ENDGAME",
    "LEGACY_NOTE",
    "STOPPED",
    "STOPPED_KEY",
    "class_fractions",
    "class_rates",
    "has_outcome",
    "outcome_keys",
    "rollout_classes",
]

CLASS_NAMES = ("converged", "stopped_outside_tolerance", "failed_early", "failed_endgame", "failed")
CLASS_LABELS = (
    "converged (within tolerance)",
    "stopped outside tolerance",
    "failed early",
    "failed in the endgame",
    "failed (no phase recorded)",
)
# Colour-blind safe: the two "ended near the target" classes green, the failures warm, the unknown grey.
CLASS_COLOURS = ("#009E73", "#A6D96A", "#D55E00", "#CC79A7", "#777777")
CONVERGED, STOPPED, FAILED_EARLY, FAILED_ENDGAME, FAILED = range(len(CLASS_NAMES))

# The dominant-outcome maps colour a rollout by its failure code (0: converged); a rollout that stopped
# outside the tolerance (failure NONE) gets this key, one past the failure codes.
STOPPED_KEY = 12

LEGACY_NOTE = (
    "results written before the outcome classes (no `outcome` field): success is `converged` as they recorded it "
    "(the earlier, strict evaluation), failures have no phase and no run is counted as stopped outside tolerance"
)


def has_outcome(res: Mapping) -> bool:
    """Whether the results hold the outcome classes (written since ``Summary.outcome`` exists)."""
    return "outcome" in res


def rollout_classes(res: Mapping) -> np.ndarray:
    """Each rollout's class code (index into ``CLASS_NAMES``), int array over the rollouts."""
    if not has_outcome(res):
        return np.where(np.asarray(res["converged"], bool), CONVERGED, FAILED)
    out = np.asarray(res["outcome"]).astype(int)
    phase = np.asarray(res["failure_phase"]).astype(int) if "failure_phase" in res else np.zeros_like(out)
    cls = np.full(out.shape, FAILED)
    cls[out == Outcome.CONVERGED] = CONVERGED
    cls[out == Outcome.STOPPED_OUTSIDE_TOLERANCE] = STOPPED
    failed = out == Outcome.FAILED
    cls[failed & (phase == Phase.EARLY)] = FAILED_EARLY
    cls[failed & (phase == Phase.ENDGAME)] = FAILED_ENDGAME
    return cls


def class_fractions(cls: np.ndarray) -> np.ndarray:
    """(len(CLASS_NAMES),) fraction of the rollouts in each class (sums to 1); NaN for no rollout."""
    cls = np.asarray(cls, int).reshape(-1)
    if cls.size == 0:
        return np.full(len(CLASS_NAMES), np.nan)
    return np.bincount(cls, minlength=len(CLASS_NAMES))[: len(CLASS_NAMES)] / cls.size


def outcome_keys(res: Mapping) -> np.ndarray:
    """Each rollout's key in the dominant-outcome maps: its failure code, 0 when it converged,
    ``STOPPED_KEY`` when it stopped outside the tolerance (the failure code alone says NONE there)."""
    f = np.asarray(res["failure"]).astype(int)
    if not has_outcome(res):
        return f
    out = np.asarray(res["outcome"]).astype(int)
    return np.where(out == Outcome.STOPPED_OUTSIDE_TOLERANCE, STOPPED_KEY, np.where(out == Outcome.CONVERGED, 0, f))


def class_rates(res: Mapping, cls: np.ndarray, idx) -> dict:
    """A summary row's rates over the rollouts ``idx``: success (converged), stopped outside tolerance, failed
    (early, endgame) and the strict grade's success; the older format gives success and failed only."""
    idx = np.asarray(idx, int)
    fr = class_fractions(cls[idx])
    row = {"success_rate": float(fr[CONVERGED])}
    if has_outcome(res):
        row["stopped_rate"] = float(fr[STOPPED])
    row["failed_rate"] = float(fr[FAILED_EARLY] + fr[FAILED_ENDGAME] + fr[FAILED])
    if has_outcome(res):
        row["failed_early_rate"] = float(fr[FAILED_EARLY])
        row["failed_endgame_rate"] = float(fr[FAILED_ENDGAME])
    if "strict_converged" in res:
        row["strict_success_rate"] = float(np.mean(np.asarray(res["strict_converged"], bool)[idx])) if idx.size else np.nan
    return row
