"""The code computes what it computed when the golden outputs were recorded (tests/golden/, float64, 1e-9).

tests/golden/make_golden.py runs `pushvs reproduce-paper` on both plants and `pushvs run` on a small
sweep; this test runs it again, in a process of its own (x64 there only), and compares every number.
A change meant to alter results rewrites the golden files with `python tests/golden/make_golden.py --update`
and says so in its commit.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

GOLDEN = Path(__file__).resolve().parent / "golden"
RTOL, ATOL = 1e-9, 1e-12
# what may differ between two honest runs: the clock, the machine and the versions
VOLATILE = {"timing", "device", "jax_version", "version", "versions"}

# One xdist group: the module fixture runs the golden commands once, not once on each worker.
pytestmark = [pytest.mark.timeout(1200), pytest.mark.xdist_group("golden")]


def compare_json(new, old, where="$", atol=ATOL):
    """Every key of ``old`` is in ``new`` with an equal value (numbers to RTOL); ``new`` may add keys."""
    if isinstance(old, dict):
        assert isinstance(new, dict), where
        for k, v in old.items():
            if k in VOLATILE:
                continue
            assert k in new, f"{where}.{k} is gone"
            compare_json(new[k], v, f"{where}.{k}", atol)
    elif isinstance(old, list):
        assert isinstance(new, list) and len(new) == len(old), where
        for i, (a, b) in enumerate(zip(new, old)):
            compare_json(a, b, f"{where}[{i}]", atol)
    elif isinstance(old, float) and not isinstance(new, bool) and isinstance(new, (int, float)):
        assert math.isclose(new, old, rel_tol=RTOL, abs_tol=atol) or (math.isnan(new) and math.isnan(old)), \
            f"{where}: {new!r} != {old!r}"
    else:
        assert new == old, f"{where}: {new!r} != {old!r}"


def compare_npz(new_file, old_file, atol=ATOL):
    new, old = np.load(new_file), np.load(old_file)
    assert set(old.files) <= set(new.files), sorted(set(old.files) - set(new.files))
    for k in old.files:
        a, b = new[k], old[k]
        assert a.shape == b.shape and a.dtype == b.dtype, (k, a.shape, b.shape, a.dtype, b.dtype)
        if b.dtype.kind == "f":
            np.testing.assert_allclose(a, b, rtol=RTOL, atol=atol, equal_nan=True, err_msg=f"{old_file.name}: {k}")
        else:
            np.testing.assert_array_equal(a, b, err_msg=f"{old_file.name}: {k}")


@pytest.fixture(scope="module")
def fresh(tmp_path_factory):
    out = tmp_path_factory.mktemp("golden")
    # make_golden pins OpenBLAS's kernels itself; a user's XLA_FLAGS or OpenBLAS settings must not reach it
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS" and not k.startswith("OPENBLAS")}
    r = subprocess.run([sys.executable, str(GOLDEN / "make_golden.py"), str(out)], env=env,
                       capture_output=True, text=True, timeout=1100)
    assert r.returncode == 0, r.stderr[-4000:]
    return out


@pytest.mark.parametrize("plant", ["ideal", "mjx"])
def test_reproduce_paper_equals_the_golden_run(fresh, plant):
    new = json.loads((fresh / f"paper_{plant}.summary.json").read_text())
    old = json.loads((GOLDEN / f"paper_{plant}.summary.json").read_text())
    assert new["config"]["run"]["dtype"] == "float64"
    compare_json(new, old)
    compare_npz(fresh / f"paper_{plant}.trajectories.npz", GOLDEN / f"paper_{plant}.trajectories.npz")


def test_sweep_equals_the_golden_run(fresh):
    compare_npz(fresh / "sweep_results.npz", GOLDEN / "sweep_results.npz")
    new = json.loads((fresh / "sweep_manifest.json").read_text())
    old = json.loads((GOLDEN / "sweep_manifest.json").read_text())
    compare_json(new["config"], old["config"])
    assert new["config_hash"] == old["config_hash"], "the config hash changed: old run directories would not resume"


# The earlier semantics' grade is the new strict grade: (old key, its place in the new output).
LEGACY_CASE_KEYS = {
    "converged": ("strict", "converged"),
    "time_to_converge_s": ("strict", "time_to_converge_s"),
    "failure": ("strict", "failure"),
    "failure_time_s": ("strict", "failure_time_s"),
}
# The earlier outputs came from another program (the one without the new semantics' operations), which XLA
# rounds differently: the float64 runs agree to ~3e-12 in absolute terms, and values that are zero by symmetry
# (case1's straight push turns by 7.5e-10 deg) cannot agree relatively.  Measured when the semantics changed.
LEGACY_ATOL = 1e-9
LEGACY_ARRAYS = {"converged": "strict_converged", "t_converge": "t_strict_converge", "failure": "strict_failure",
                 "t_failure": "t_strict_failure"}


def as_legacy_summary(new: dict) -> dict:
    """A summary.json of the new code with the strict grade where the earlier code kept its one grade."""
    out = json.loads(json.dumps(new))
    for doc in [out] + ([out["ideal_reference"]] if "ideal_reference" in out else []):
        for row in doc["cases"]:
            for old, (sec, key) in LEGACY_CASE_KEYS.items():
                row[old] = row[sec][key]
    return out


def as_legacy_npz(new_file, arrays_map, out_file):
    new = dict(np.load(new_file))
    for old, key in arrays_map.items():
        if key in new:
            new[old] = new[key]
    np.savez(out_file, **new)
    return out_file


@pytest.mark.parametrize("plant", ["ideal"])
def test_the_earlier_semantics_are_two_keys_away(fresh, plant, tmp_path):
    """convergence.stop = "ground_truth" and control.contact_semantics = "strict" give what the code gave before
    the semantics changed (tests/golden/legacy/, recorded then), its grade now the strict grade."""
    new = as_legacy_summary(json.loads((fresh / f"legacy_paper_{plant}.summary.json").read_text()))
    old = json.loads((GOLDEN / "legacy" / f"paper_{plant}.summary.json").read_text())
    compare_json(new, old, atol=LEGACY_ATOL)
    npz = as_legacy_npz(fresh / f"legacy_paper_{plant}.trajectories.npz", {"failure": "strict_failure"}, tmp_path / "t.npz")
    compare_npz(npz, GOLDEN / "legacy" / f"paper_{plant}.trajectories.npz", atol=LEGACY_ATOL)


def test_the_earlier_sweep_is_two_keys_away(fresh, tmp_path):
    npz = as_legacy_npz(fresh / "legacy_sweep_results.npz", LEGACY_ARRAYS, tmp_path / "r.npz")
    compare_npz(npz, GOLDEN / "legacy" / "sweep_results.npz", atol=LEGACY_ATOL)
    new = json.loads((fresh / "legacy_sweep_manifest.json").read_text())
    old = json.loads((GOLDEN / "legacy" / "sweep_manifest.json").read_text())
    compare_json(new["config"], old["config"])  # the hash differs: the config has the new keys


def test_the_comparison_can_fail():
    """The checks above are not vacuous: a change in the 10th digit, a lost key or a flipped flag fails."""
    old = json.loads((GOLDEN / "legacy" / "paper_ideal.summary.json").read_text())
    new = json.loads(json.dumps(old))
    new["cases"][0]["final_position_error_m"] *= 1 + 1e-8
    with pytest.raises(AssertionError, match="final_position_error_m"):
        compare_json(new, old)
    new = json.loads(json.dumps(old))
    del new["margins"]
    with pytest.raises(AssertionError, match="margins"):
        compare_json(new, old)
    new = json.loads(json.dumps(old))
    new["cases"][1]["converged"] = False
    with pytest.raises(AssertionError, match="converged"):
        compare_json(new, old)
