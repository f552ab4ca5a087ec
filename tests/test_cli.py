"""The pushvs command line: bad input exits 2 with a message that names the culprit; reproduce-paper writes its files."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

ENV = dict(os.environ, JAX_PLATFORMS="cpu")


def pushvs(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "pushvs_jax.cli", *args], capture_output=True, text=True, env=ENV, cwd=cwd, timeout=600)


@pytest.mark.parametrize("args,needle", [
    (["--set", "camera.focal=900"], "camera.focal"),
    (["--set", "camera.focal_px=-5"], "camera.focal_px"),
    (["--set", "rectifier.mode=sideways"], "rectifier.mode"),
    (["--set", "camera.eye=[0,-4,60]", "--set", "camera.up=[0,1,0]", "--set", "camera.focal_px=20000"], "camera"),
])
def test_bad_input_exits_2_without_traceback(args, needle):
    r = pushvs("reproduce-paper", "--out", "unused", *args)
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("error: ") and needle in r.stderr
    assert "Traceback" not in r.stderr


def test_bad_config_file_names_file_and_key(tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[gains]\nk_rho = 'fast'\n")
    r = pushvs("reproduce-paper", "--config", str(cfg), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and str(cfg) in r.stderr and "gains.k_rho" in r.stderr


@pytest.mark.xdist_group("paper_60s")
def test_reproduce_paper_writes_its_files(tmp_path, capsys):
    """Run in this process (the command's main), on the worker of tests/test_loop.py's 60 s paper pushes (the
    same settings): the rollout compiled there is reused.  test_mjx_backend_writes_the_same_files runs the
    command in a process of its own (exit status, no x64), the ideal plant included (its reference run)."""
    from pushvs_jax.cli import main

    out = tmp_path / "paper"
    assert main(["reproduce-paper", "--out", str(out), "--set", "run.horizon_s=60"]) == 0
    stdout = capsys.readouterr().out
    assert "case0" in stdout and "converged" in stdout
    for name in ["fig6_paths", "fig7_speeds", "fig8_states", "camera_view"]:
        for ext in ("png", "pdf"):
            assert (out / f"{name}.{ext}").stat().st_size > 5000
    doc = json.loads((out / "summary.json").read_text())
    assert set(["cases", "gains", "margins", "version"]) <= set(doc)
    assert [c["converged"] for c in doc["cases"]] == [True, True, True]
    for c in doc["cases"]:
        assert {"start", "converged", "time_to_converge_s", "final_position_error_m", "final_orientation_error_deg",
                "failure", "min_pushing_speed_m_s"} <= set(c)
    assert doc["margins"]["eq19_printed"] > 0 and "ordering_corrected" in doc["margins"]
    z = np.load(out / "trajectories.npz")
    C, T = z["object_pose"].shape[:2]
    assert C == 3 and z["t"].shape == (T,)
    shapes = {"object_pose": (C, T, 3), "robot_pose": (C, T, 2, 3), "est_state": (C, T, 3), "true_state": (C, T, 3),
              "cmd": (C, T, 2), "robot_cmd": (C, T, 2, 2), "contact": (C, T, 2), "failure": (C,)}
    for k, s in shapes.items():
        assert z[k].shape == s, k


# The MJX command's run pushes a pentagon (object.polygon: the scene's convex mesh prism, docs/shapes.md); the
# MJX box is held to its golden runs by tests/test_golden.py, so one MJX compile here covers both the command's
# files and the prism's closed loop.
MJX_PENTAGON = "[[0.5, 0.0], [0.15, 0.48], [-0.4, 0.3], [-0.4, -0.3], [0.15, -0.48]]"


@pytest.mark.timeout(1200)  # among the heaviest tests (see tests/README.md)
def test_mjx_backend_writes_the_same_files(tmp_path):
    out = tmp_path / "mjx"
    r = pushvs(
        "reproduce-paper", "--backend", "mjx", "--out", str(out), "--set", "run.horizon_s=2",
        "--set", f"object.polygon={MJX_PENTAGON}",
    )
    assert r.returncode == 0, r.stderr
    doc = json.loads((out / "summary.json").read_text())
    assert doc["backend"] == "mjx" and len(doc["cases"]) == 3
    assert len(doc["config"]["object"]["polygon"]) == 5
    z = np.load(out / "trajectories.npz")
    assert z["object_pose"].shape[0] == 3 and z["robot_pose"].shape[2:] == (2, 3)
    # the prism was pushed: no NaN, no physics failure, and each object moved in the 2 s
    assert np.all(np.isfinite(z["object_pose"][z["valid"]])) and np.all(np.isfinite(z["robot_pose"][z["valid"]]))
    assert all(c["failure"] in ("none", "not_converged") for c in doc["cases"]), [c["failure"] for c in doc["cases"]]
    moved = [np.hypot(*(z["object_pose"][i][z["valid"][i]][-1, :2] - z["object_pose"][i, 0, :2])) for i in range(3)]
    assert min(moved) > 0.05, moved
    for name in ["fig6_paths", "fig7_speeds", "fig8_states", "camera_view"]:
        assert (out / f"{name}.png").exists()
    # without a preset named, the MJX reproduction uses the sticking-contact law, runs the same
    # cases on the ideal plant and keeps their paths for the overlay
    assert doc["config"]["control"]["preset"] == "sticking" and "control.preset" in r.stderr
    ref = doc["ideal_reference"]
    assert len(ref["cases"]) == 3 and len(ref["max_path_distance_m"]) == 3
    assert z["ideal_object_pose"].shape == z["object_pose"].shape and z["ideal_valid"].shape == z["valid"].shape

# The smallest sweep the CLI tests run (tests/test_runtime.py's, halved): one case, 1 s pushes, two chunks of two,
# so that the run prints its start, compile and first-chunk lines.  Its rollout program (the default settings, 1 s,
# chunks of 2) is the one tests/test_integrity.py's runs use: the test shares their worker (xdist group), so the
# program is compiled once for both.  The lines checked are printed whether or not the compile finds it cached.
TINY_SWEEP = """
[run]
horizon_s = 1.0
[sweep]
seed = 3
samples = 4
chunk = 2
[[cases]]
start = [4.0, -6.0, -50.0]
"""


@pytest.mark.xdist_group("integrity")
def test_run_verbosity_moves_diagnostics_not_results(tmp_path, capsys):
    """`pushvs run`'s progress lines are diagnostics on stderr (through logging): -q silences them, -v adds the
    debug lines; the results (the summary, where to load them from) are on stdout at every level.  In this process."""
    from pushvs_jax.cli import main

    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY_SWEEP)
    runs = {}
    for flags in ([], ["-q"], ["-v"]):  # each into a directory of its own: every run computes its chunks
        out = tmp_path / ("run" + "".join(flags))
        assert main([*flags, "run", str(cfg), "--out", str(out), "--no-plots", "--no-progress"]) == 0
        runs[" ".join(flags)] = r = capsys.readouterr()
        assert f"results: pushvs_jax.load_results({str(out)!r})" in r.out, (flags, r.out)
    for name, r in runs.items():
        assert "4 rollouts, " in r.out and "% converged" in r.out, (name, r.out)
        assert "pushvs run:" not in r.out and "compiling the rollout" not in r.out, (name, r.out)
    default, quiet, verbose = (runs[k].err.splitlines() for k in ("", "-q", "-v"))
    assert any(ln.startswith("pushvs run: 4 rollouts in 2 chunks") for ln in default), default
    assert any(ln.startswith("compiling the rollout") for ln in default), default
    assert any(ln.startswith("first chunk: ") for ln in default), default
    assert any(ln.startswith("figures skipped (--no-plots") for ln in default), default
    assert quiet == [], quiet  # no warning is due in this run: nothing at all
    assert len(verbose) > len(default), (default, verbose)
    assert any(ln.startswith("chunk 1 written (2 rollouts") for ln in verbose), verbose
    assert not any(ln.startswith("chunk 1 written") for ln in default), default
    # the default's lines are all in -v's, in the same order (the debug lines between them; times and paths differ)
    it = iter(verbose)
    assert all(any(v.split(" ")[:2] == d.split(" ")[:2] for v in it) for d in default), (default, verbose)


def test_full_size_keeps_an_explicit_sweep_set():
    """--full --set sweep.chunk=N runs chunks of N: the user's --set wins over [sweep.full] (it used to lose, so a
    chunk meant to be refused for its memory ran at the full table's size)."""
    from pushvs_jax.cli import full_sized
    from pushvs_jax.study.config import load_config

    sets = ["sweep.chunk=4000000"]
    cfg = full_sized(load_config("sweeps/million.toml", sets), sets)
    assert cfg.sweep.chunk == 4000000
    assert full_sized(load_config("sweeps/million.toml"), []).sweep.chunk == 262144  # the full table, unset
