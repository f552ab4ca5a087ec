"""Honest summaries and the ecosystem's conventions: --version, -q / -v, --no-plots that says so, the results
as a labelled table, and the study tools' warnings when their objective is saturated or disagrees with the
event-driven outcomes instead of naming a winner.

CPU-sized: each test reuses the small configs (and, through their xdist groups, the compiled programs) of
tests/test_sweep.py, tests/test_sensitivity.py, tests/test_optimize.py and tests/test_cli.py.
"""

import json

import numpy as np
import pytest

from pushvs_jax import load_results
from pushvs_jax._version import __version__
from pushvs_jax.cli import main
from pushvs_jax.failures import FAILURE_NAMES
from pushvs_jax.study.config import loads_config


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"pushvs_jax {__version__}"


# ------------------------------------------------------------------ sensitivity: saturated, -q / -v, --no-plots


def _sensitivity(tmp_path, capsys, *flags, name="s"):
    from test_sensitivity import TINY

    cfg = tmp_path / "c.toml"
    cfg.write_text(TINY)
    out = tmp_path / name
    args = [*flags, "sensitivity", str(cfg), "--out", str(out), "--heights", "9", "11", "--tilts", "30", "36", "--no-plots"]
    assert main(args) == 0
    cap = capsys.readouterr()
    return out, cap.out, cap.err


@pytest.mark.xdist_group("sensitivity")
def test_sensitivity_says_saturated_instead_of_naming_a_placement(tmp_path, capsys):
    """TINY's 3 s horizon: no rollout converges at any placement, the soft time is the horizon and every
    gradient ~0 (fragility 3e-7 s).  The command used to name a 'most fragile placement (0.000 s)'."""
    out, stdout, stderr = _sensitivity(tmp_path, capsys)
    doc = json.loads((out / "sensitivity.json").read_text())
    assert doc["saturated"] is True and all(r["saturated"] for r in doc["rows"])
    assert doc["warnings"] and "saturated" in doc["warnings"][0]
    assert doc["most_fragile"] == []
    assert "warning: the objective is saturated" in stderr
    assert "most fragile placement: none" in stdout and "most fragile placement: h" not in stdout
    # --no-plots says so and writes no figure
    assert "figures skipped (--no-plots)" in stdout and not (out / "figures").exists()
    # diagnostics on stderr at the default level, the table on stdout
    assert "pushvs sensitivity:" in stderr and "compiled in" in stderr and "dT/dh" in stdout


@pytest.mark.xdist_group("sensitivity")
def test_quiet_silences_diagnostics_and_verbose_adds_them(tmp_path, capsys):
    _, out_q, err_q = _sensitivity(tmp_path, capsys, "-q", name="q")
    assert "pushvs sensitivity:" not in err_q and "compiled in" not in err_q
    assert "warning: the objective is saturated" in err_q  # warnings stay
    assert "dT/dh" in out_q  # results stay
    _, out_v, err_v = _sensitivity(tmp_path, capsys, "-v", name="v")
    assert "pushvs sensitivity:" in err_v and "Jacobian (soft time; final error)" in err_v
    _, _, err_d = _sensitivity(tmp_path, capsys, name="d")
    assert "Jacobian (soft time; final error)" not in err_d
    with pytest.raises(SystemExit) as e:
        main(["-q", "-v", "sensitivity", "x.toml"])
    assert e.value.code == 2
    capsys.readouterr()


def test_sensitivity_ranks_only_unsaturated_placements():
    from pushvs_jax.study.sensitivity import saturation

    rows = [
        {"soft_time": 3.0, "converged_smooth": 0.0},
        {"soft_time": 1.2, "converged_smooth": 0.8},
    ]
    sat, warnings = saturation(rows, 3.0)
    assert not sat and [r["saturated"] for r in rows] == [True, False]
    assert "1 of 2 placements are saturated" in warnings[0]


# ------------------------------------------------------------------ optimize: saturated, objective vs outcomes


@pytest.mark.xdist_group("optimize_tiny")
@pytest.mark.timeout(1200)
def test_optimize_warns_when_the_objective_says_nothing(tmp_path, capsys):
    """TINY of tests/test_optimize.py: 6 s, poor initial gains.  The soft time is 6.00 s (the horizon) at every
    step and no rollout converges; the objective falls (63.1 -> 48.7) on the final error and the condition
    penalty alone, and the held-out success rate stays 0 % -> 0 % (one held-out rollout loses contact while the
    pulling penalty says 2.5e-12 m).  The command used to report the optimised gains as the result."""
    from test_optimize import TINY

    from pushvs_jax.study import optimize as O

    out = tmp_path / "opt"
    s = O.run_optimize(loads_config(TINY), out, search=False, plot=False)
    stdout = capsys.readouterr().out
    doc = json.loads((out / "summary.json").read_text())
    assert doc["saturated"] is True and s["saturated"] is True
    text = " ".join(doc["warnings"])
    assert "saturated" in text and "disagree" in text and "0 % -> 0 %" in text
    assert "not an improvement to trust" in stdout and "figures skipped (--no-plots)" in stdout


def test_optimize_checks_pulling_against_lost_contact():
    from pushvs_jax.study.optimize import check_outcomes

    hist = [{"terms": {"soft_time": 2.0, "converged_smooth_frac": 0.5}}]
    summary = {
        "objective_initial": 3.0,
        "objective_final": 2.0,
        "n_heldout": 4,
        "heldout_outcomes_initial": {"converged_frac": 0.25, "failures": {"none": 1, "contact_lost": 3}},
        "heldout_outcomes_final": {"converged_frac": 0.5, "failures": {"none": 2, "contact_lost": 2}},
        "heldout_terms_initial": {"pull": 1e-9},
        "heldout_terms_final": {"pull": 1e-9},
    }
    sat, warnings = check_outcomes(hist, summary, 10.0)
    assert not sat and len(warnings) == 1 and "3 of 4 held-out rollouts lost contact" in warnings[0]
    summary["heldout_outcomes_initial"]["failures"]["contact_lost"] = 2
    assert check_outcomes(hist, summary, 10.0) == (False, [])


# ------------------------------------------------------------------ reproduce-paper --no-plots


@pytest.mark.xdist_group("paper_60s")
@pytest.mark.timeout(1200)
def test_reproduce_paper_no_plots_says_what_it_wrote(tmp_path, capsys):
    out = tmp_path / "paper"
    assert main(["reproduce-paper", "--out", str(out), "--set", "run.horizon_s=60", "--no-plots"]) == 0
    stdout = capsys.readouterr().out
    line = [ln for ln in stdout.splitlines() if ln.startswith("wrote ")][-1]
    assert "fig6_paths" not in line and "summary.json, trajectories.npz" in line
    assert "figures skipped (--no-plots)" in line
    assert sorted(p.name for p in out.iterdir()) == ["summary.json", "trajectories.npz"]


# ------------------------------------------------------------------ the results as a table


@pytest.mark.xdist_group("sweep")
def test_results_to_dataframe(tmp_path):
    from test_sweep import SWEEP, N

    from pushvs_jax.study.sweep import run_sweep

    run_sweep(loads_config(SWEEP), tmp_path, progress=False, log=lambda *a: None)
    res = load_results(tmp_path)
    df = res.to_dataframe()
    assert len(df) == N
    axes = ["gains.k_alpha", "camera.noise_px", "object.mu_c"]
    assert list(df.columns[:3]) == axes and {"case", "case_name", "row", "failure_name"} <= set(df.columns)
    from pushvs_jax.study.table import CODE_NAMES

    for k in res:
        col = f"{k}_code" if k in CODE_NAMES else k  # code columns come by name, their codes beside them
        np.testing.assert_array_equal(df[col].to_numpy(), res[k], err_msg=k)
    for k, names in CODE_NAMES.items():
        assert df[k].tolist() == [names[int(c)] for c in res[k]], k
    assert set(df["outcome"]) <= {"converged", "stopped_outside_tolerance", "failed"}
    assert ((df["failure"] == "none") == (df["outcome"] != "failed")).all()
    assert df["row"].tolist() == list(range(N)) and df["case_name"].tolist() == ["case0"] * 4 + ["case1"] * 4
    assert df["failure_name"].tolist() == [FAILURE_NAMES[int(c)] for c in res["failure"]]
    units = df.attrs["units"]
    assert set(units) == set(df.columns)
    assert units["t_converge"] == "s" and units["final_pos_err"] == "m" and units["final_ori_err"] == "rad"
    assert units["camera.noise_px"] == "px" and units["gains.k_alpha"] == "1/s" and units["object.mu_c"] == ""
    assert df.attrs["failure_names"][6] == "contact_lost"
