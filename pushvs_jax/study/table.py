"""A sweep's results as a labelled table: ``pushvs_jax.load_results(DIR).to_dataframe()`` (docs/results.md).

One row per rollout, in design order; the columns are the swept axes by key (``"object.mu_c"``), ``case``
(the case's index) and ``case_name``, ``row``, every Summary field, with the code columns by name
(``outcome``: "converged" | "stopped_outside_tolerance" | "failed"; ``failure``: "none" unless failed;
``failure_phase``: "none" | "early" | "endgame"; ``ended_by``, ``strict_failure``: ``CODE_NAMES``) and their
integer codes beside them (``outcome_code``, ``failure_code``, ...; ``failure_name`` repeats ``failure``), and
``final_ori_err_deg``.  ``load_results(DIR)`` itself holds the codes, as the chunks store them.  Units go in ``df.attrs["units"]`` (column -> unit, "" if dimensionless).
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Mapping

import numpy as np

from ..failures import FAILURE_NAMES, OUTCOME_NAMES, PHASE_NAMES
from .config import Config

__all__ = ["CODE_NAMES", "SUMMARY_UNITS", "axis_unit", "to_dataframe"]

# The Summary's fields (loop/settings.py) and their units, as the chunks store them.
SUMMARY_UNITS = {
    "converged": "",
    "t_converge": "s",
    "final_pos_err": "m",
    "final_ori_err": "rad",
    "min_push_speed": "m/s",
    "max_abs_alpha": "rad",
    "max_drift": "m",
    "n_viol_21": "camera frames",
    "n_viol_23": "camera frames",
    "n_affine": "camera frames",
    "n_pull": "camera frames",
    "failure": "code",
    "t_failure": "s",
    "delta": "rad",
    "rho0": "m",
    "outcome": "code",
    "t_stop": "s",
    "failure_phase": "code",
    "ended_by": "code",
    "t_viol_21": "s",
    "strict_converged": "",
    "t_strict_converge": "s",
    "strict_failure": "code",
    "t_strict_failure": "s",
}
# The code columns the table gives by name (the integer code as "<column>_code"): column -> code -> name.
CODE_NAMES = {
    "outcome": OUTCOME_NAMES,
    "failure": FAILURE_NAMES,
    "failure_phase": PHASE_NAMES,
    "ended_by": FAILURE_NAMES,
    "strict_failure": FAILURE_NAMES,
}
_START_UNITS = {"start.x": "m", "start.y": "m", "start.theta_deg": "deg"}


def axis_unit(key: str) -> str:
    """The unit of a sweep axis (``"object.mu_c"``, ``"camera.eye.z"``, ``"start.x"``) from the config schema."""
    if key in _START_UNITS:
        return _START_UNITS[key]
    section, _, name = key.partition(".")
    name = name.split(".")[0]  # camera.eye.z -> eye
    hints = typing.get_type_hints(Config)
    cls = hints.get(section)
    if cls is None or not dataclasses.is_dataclass(cls):
        return ""
    for f in dataclasses.fields(cls):
        if f.name == name:
            return str(f.metadata.get("unit", ""))
    return ""


def to_dataframe(results: Mapping[str, np.ndarray], manifest: Mapping | None = None):
    """The per-rollout arrays of a ``Results`` as a pandas DataFrame (module docstring).

    Args:
      results: the arrays (axis 0 = rollout), e.g. ``load_results(DIR)``.
      manifest: the run's manifest (for the case names); None: names ``case0``, ``case1``, ...

    Returns:
      A ``pandas.DataFrame`` with ``attrs["units"]`` and ``attrs["failure_names"]`` (code -> name).
    """
    import pandas as pd  # lazy: only this export needs pandas at import time

    n = len(next(iter(results.values())))
    axes = [k for k in results if "." in k]
    cols: dict[str, np.ndarray] = {}
    units: dict[str, str] = {}
    for k in axes:
        cols[k] = np.asarray(results[k])
        units[k] = axis_unit(k)
    case = np.asarray(results["case"]).astype(int) if "case" in results else np.zeros(n, int)
    names = _case_names(manifest, int(case.max()) + 1 if n else 0)
    cols["case"] = case
    cols["case_name"] = np.asarray([names[c] for c in case], dtype=object)
    units["case"] = units["case_name"] = ""
    cols["row"] = np.asarray(results["row"]) if "row" in results else np.arange(n)
    units["row"] = ""
    for k, v in results.items():
        if k in cols or k in axes:
            continue
        cols[k] = np.asarray(v)
        units[k] = SUMMARY_UNITS.get(k, "")
    for col, names in CODE_NAMES.items():
        if col in cols:
            cols[f"{col}_code"] = codes = np.asarray(cols[col]).astype(int)
            cols[col] = np.asarray([names[c] for c in codes], dtype=object)
            units[f"{col}_code"], units[col] = "code", ""
    if "failure" in cols:
        cols["failure_name"] = cols["failure"]  # the name this column had before the codes became names
        units["failure_name"] = ""
    if "final_ori_err" in cols:
        cols["final_ori_err_deg"] = np.degrees(np.asarray(cols["final_ori_err"], float))
        units["final_ori_err_deg"] = "deg"
    df = pd.DataFrame(cols)
    df.attrs["units"] = units
    df.attrs["failure_names"] = dict(enumerate(FAILURE_NAMES))
    df.attrs["outcome_names"] = dict(enumerate(OUTCOME_NAMES))
    df.attrs["phase_names"] = dict(enumerate(PHASE_NAMES))
    return df


def _case_names(manifest: Mapping | None, n: int) -> list[str]:
    cases = ((manifest or {}).get("config") or {}).get("cases") or []
    names = [str(c.get("name") or f"case{i}") if isinstance(c, Mapping) else f"case{i}" for i, c in enumerate(cases)]
    return names + [f"case{i}" for i in range(len(names), n)]
