"""pushvs sensitivity: the camera Jacobian against central finite differences, the command's table and figure.

CPU-sized: one rollout of 3 s on the ideal plant in float64 (conftest enables x64), held rectifier, noisy pixels.
The compiled Jacobian is shared by the tests (module fixture, and the module's cache of compiled functions).
"""

import contextlib
import json

import jax.numpy as jnp
import numpy as np
import pytest

from pushvs_jax.study import optimize as O
from pushvs_jax.study import sensitivity as S
from pushvs_jax.study.config import loads_config

# One worker runs the module (pytest --dist loadgroup): its module fixtures and compiled
# functions are built once instead of once per worker.
pytestmark = pytest.mark.xdist_group("sensitivity")

TINY = """
[run]
horizon_s = 3.0
plant_hz = 50.0
camera_hz = 10.0
record_hz = 2.0
dtype = "float64"
[camera]
noise_px = 0.2
[rectifier]
mode = "held"
calibration_views = 6
[sweep.axes]
"start.x" = { uniform = [-2.0, 2.0] }
"start.y" = { uniform = [-6.0, -4.0] }
"start.theta_deg" = { uniform = [-20.0, 20.0] }
[optimize]
batch = 1
[[cases]]
start = [1.0, -5.0, 0.0]
"""

# Central-difference steps per parameter: h (m), tilt (deg), f, cx, cy (px).
STEPS = np.array([1e-4, 1e-4, 1e-3, 1e-3, 1e-3])


@pytest.fixture(scope="module")
def tiny():
    cfg = loads_config(TINY)
    pb = O.build_problem(cfg, check_distinct=False)
    return cfg, pb, S.nominal_placement(cfg)


def test_placement_reproduces_the_config_camera(tiny):
    from pushvs_jax.study.experiment import camera_from_config

    cfg, _, th0 = tiny
    np.testing.assert_allclose(th0[:3], [10.0, np.degrees(np.arctan2(10.0, np.hypot(6.0, 14.0))), 1000.0])
    a, b = S.camera_from_placement(jnp.asarray(th0), cfg), camera_from_config(cfg, jnp.float64)
    for name in ("fx", "fy", "cx", "cy", "R", "t"):
        np.testing.assert_allclose(np.asarray(getattr(a, name)), np.asarray(getattr(b, name)), rtol=1e-12, atol=1e-9)


@pytest.mark.timeout(1200)  # among the heaviest tests (see tests/README.md)
def test_reverse_mode_camera_jacobian_matches_central_differences(tiny):
    cfg, pb, th0 = tiny
    m, J, _ = S.jacobian_fn(pb, "reverse")(jnp.asarray(th0), pb.train)
    J = np.asarray(J)
    assert J.shape == (2, 5) and np.all(np.isfinite(J))
    f = S.measures_fn(pb)
    fd = np.zeros((2, 5))
    for i in range(5):
        e = np.zeros(5)
        e[i] = STEPS[i]
        fd[:, i] = (np.asarray(f(jnp.asarray(th0 + e), pb.train)[0]) - np.asarray(f(jnp.asarray(th0 - e), pb.train)[0])) / (2 * STEPS[i])
    np.testing.assert_allclose(np.asarray(f(jnp.asarray(th0), pb.train)[0]), np.asarray(m), rtol=1e-12)
    err = np.max(np.abs(J - fd), axis=1) / np.max(np.abs(fd), axis=1)
    print("camera Jacobian\n", J, "\ncentral differences\n", fd, "\nrelative error per measure", err)
    assert np.all(err < 1e-4), (J, fd, err)
    # Not vacuous: the outcome does depend on the height, the tilt and (through the pixel noise) the focal length.
    assert np.all(np.abs(fd[1, :3]) > 1e-7), fd
    # The uncalibrated method is blind to the principal point: shifting every pixel (and the fixed-size noise
    # with it) is absorbed by the image normalisation.  Both routes agree that the derivative is zero: the
    # gradient to 1e-10 of the others, the central difference to its rounding floor, a few hundred ulps of the
    # measure over the step (the shifted loops round differently: by 16 ulps when compiled at XLA's lowest
    # optimisation level, by none at its default), itself at least 10^3 below each measure's largest derivative.
    assert np.max(np.abs(J[:, 3:])) < 1e-10 * np.max(np.abs(J))
    floor = 256 * np.finfo(np.float64).eps * np.abs(np.asarray(m)) / STEPS[3:].min()
    assert np.all(np.max(np.abs(fd[:, 3:]), axis=1) <= floor), (fd, floor)
    assert np.all(floor < 1e-3 * np.max(np.abs(fd[:, :3]), axis=1)), (fd, floor)  # the floor is no blindfold


def test_noise_free_loop_does_not_depend_on_the_camera(tiny):
    """Without pixel noise the whole Jacobian vanishes: the similarity plane's scale is the object's extent, so the
    noise-free closed loop is the same from every placement; every sensitivity is the placement's effect on the noise."""
    cfg, pb, th0 = tiny
    fj = S.jacobian_fn(pb, "reverse")  # noise_px is a rollout parameter: the same compiled function
    _, J_noisy, _ = fj(jnp.asarray(th0), pb.train)
    m0, J0, _ = fj(jnp.asarray(th0), pb.train._replace(noise_px=jnp.zeros_like(pb.train.noise_px)))
    assert np.max(np.abs(np.asarray(J0))) < 1e-10 * np.max(np.abs(np.asarray(J_noisy))), np.asarray(J0)
    f = S.measures_fn(pb)
    p0 = pb.train._replace(noise_px=jnp.zeros_like(pb.train.noise_px))
    other = np.asarray(f(jnp.asarray(th0 + np.array([2.0, 8.0, 200.0, 30.0, -20.0])), p0)[0])
    np.testing.assert_allclose(other, np.asarray(m0), rtol=1e-9)  # not only locally: 2 m, 8 deg, 200 px away


def test_command_prints_the_table_and_draws_the_figure(tiny, tmp_path, capsys):
    from pushvs_jax.cli import main

    cfg_path = tmp_path / "c.toml"
    cfg_path.write_text(TINY)
    out = tmp_path / "sens"
    assert main(["sensitivity", str(cfg_path), "--out", str(out), "--heights", "9", "11", "--tilts", "30", "36"]) == 0
    printed = capsys.readouterr().out
    assert "dT/dh" in printed and "fragility" in printed and "most fragile placement" in printed
    doc = json.loads((out / "sensitivity.json").read_text())
    assert [r["theta"][:2] for r in doc["rows"]] == [[9, 30], [9, 36], [11, 30], [11, 36]]
    assert all(r["finite"] for r in doc["rows"]) and doc["route"] == "reverse"
    table = (out / "table.txt").read_text().splitlines()
    assert len(table) == 3 + 4
    for ext in ("png", "pdf"):
        assert (out / "figures" / f"sensitivity.{ext}").stat().st_size > 1000


@pytest.mark.parametrize("args,culprit", [(["--tilts", "95"], "camera.eye"), (["--heights", "-1"], "--heights")])
def test_bad_placements_exit_2(args, culprit, tmp_path, capsys):
    """A placement the camera cannot take exits 2 naming the culprit: the camera for a tilt it cannot see the
    object from, the option itself for a height that is not a height (refused while the arguments are read)."""
    from pushvs_jax.cli import main

    cfg_path = tmp_path / "c.toml"
    cfg_path.write_text(TINY)
    with pytest.raises(SystemExit) if culprit.startswith("--") else contextlib.nullcontext() as e:
        rc = main(["sensitivity", str(cfg_path), "--out", str(tmp_path / "o"), *args])
    assert (e.value.code if culprit.startswith("--") else rc) == 2
    err = capsys.readouterr().err
    assert culprit in err and "Traceback" not in err


def test_unknown_key_exit_2(tmp_path, capsys):
    from pushvs_jax.cli import main

    cfg_path = tmp_path / "c.toml"
    cfg_path.write_text(TINY.replace("batch = 1", "batch = 1\nbatchh = 2"))
    assert main(["sensitivity", str(cfg_path), "--out", str(tmp_path / "o")]) == 2
    assert "optimize.batchh" in capsys.readouterr().err
