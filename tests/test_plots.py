"""Paper-style figures (pushvs_jax.viz.paper) on a small synthetic rollout set."""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")

import matplotlib.image as mpimg
import numpy as np
import pytest
from pushvs_jax.viz import paper as plots
from pushvs_jax.viz import style

BOX = np.array([1.0, 0.8, 0.5])
L = float(np.sqrt(BOX[0] * BOX[1]))
IMAGE = (1280, 960)
STARTS = [(4.0, -6.0, math.radians(-50.0)), (2.0, -11.0, 0.0), (-3.0, -8.0, math.radians(40.0))]
FAILURE_NAMES = ["none", "vision degenerate", "contact lost", "timeout"]


def _camera(eye=(2.0, -17.0, 10.0), target=(0.5, -5.0, 0.0), focal=1000.0):
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    f = target - eye
    f /= np.linalg.norm(f)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    d = np.cross(f, r)
    R = np.stack([r, d, f])

    def project(X):
        Xc = (np.asarray(X, float) - eye) @ R.T
        return np.stack([focal * Xc[..., 0] / Xc[..., 2] + IMAGE[0] / 2,
                         focal * Xc[..., 1] / Xc[..., 2] + IMAGE[1] / 2], axis=-1)

    return project


def _to_world(pose, body_xy):
    x, y, th = pose
    c, s = np.cos(th), np.sin(th)
    return np.asarray(body_xy) @ np.array([[c, -s], [s, c]]).T + [x, y]


def make_traj(starts=STARTS, T=200, dt=0.5, failed=(1,), scale_error=1.08, with_optional=True):
    """Plausible spirals to the origin: the unicycle law (17)-(18) on the kinematics (15)."""
    k_rho, k_alpha, k_phi = 0.04, 0.3, 0.06
    a_push, back = 0.3, 0.5 * BOX[1] + 0.15
    project = _camera()
    C = len(starts)
    t = np.arange(T) * dt
    obj = np.zeros((C, T, 3))
    rob = np.zeros((C, T, 2, 3))
    est = np.zeros((C, T, 3))
    tru = np.zeros((C, T, 3))
    cmd = np.zeros((C, T, 2))
    rcmd = np.zeros((C, T, 2, 2))
    contact = np.ones((C, T, 2), bool)
    valid = np.ones((C, T), bool)
    failure = np.zeros(C, int)
    feats = np.zeros((C, T, 4, 2))
    markers = np.zeros((C, T, 2, 2, 2))
    corners = np.array([[-0.5, -0.4], [0.5, -0.4], [0.5, 0.4], [-0.5, 0.4]]) * (BOX[:2] / [1.0, 0.8])
    for c, p0 in enumerate(starts):
        p = np.array(p0, float)
        for i in range(T):
            rho = math.hypot(p[0], p[1])
            beta = math.atan2(p[0], -p[1])
            alpha = (p[2] - beta + math.pi) % (2 * math.pi) - math.pi
            phi = p[2]
            rho_bar = scale_error * rho / L
            v = k_rho * rho_bar * math.cos(alpha)
            w = k_phi * phi - k_alpha * alpha
            obj[c, i], tru[c, i], est[c, i], cmd[c, i] = p, (rho, alpha, phi), (rho_bar, alpha, phi), (v, w)
            for r, sx in enumerate((-a_push, a_push)):
                rob[c, i, r, :2] = _to_world(p, [sx, -back])
                rob[c, i, r, 2] = p[2]
                rcmd[c, i, r] = (v + w * sx, w)
                markers[c, i, r] = project(np.c_[_to_world(p, [[sx, -back - 0.1], [sx, -back + 0.1]]),
                                                 np.full(2, 0.3)])
            feats[c, i] = project(np.c_[_to_world(p, corners), np.full(4, BOX[2])])
            p = p + dt * np.array([-v * math.sin(p[2]), v * math.cos(p[2]), w])
        if c in failed:
            half = T // 2
            valid[c, half:] = False
            contact[c, half - 1:, 0] = False
            failure[c] = 2
    traj = dict(t=t, object_pose=obj, robot_pose=rob, est_state=est, true_state=tru, cmd=cmd,
                robot_cmd=rcmd, contact=contact, failure=failure)
    if with_optional:
        traj.update(valid=valid, features_px=feats, target_px=project(np.c_[corners, np.full(4, BOX[2])]),
                    marker_px=markers)
    meta = dict(box_size=BOX, case_names=[f"case{c}" for c in range(C)], failure_names=FAILURE_NAMES,
                image_size=IMAGE)
    return traj, meta


FUNCS = [
    (plots.plot_paths, "fig6_paths"),
    (plots.plot_speeds, "fig7_speeds"),
    (plots.plot_states, "fig8_states"),
    (plots.plot_camera_view, "camera_view"),
]


def _check_files(fig, out, name):
    png, pdf = out / f"{name}.png", out / f"{name}.pdf"
    assert png.is_file() and pdf.is_file()
    assert png.stat().st_size > 10_000
    assert pdf.stat().st_size > 5_000
    assert pdf.read_bytes()[:5] == b"%PDF-"
    img = mpimg.imread(png)
    w_in, h_in = fig.get_size_inches()
    assert abs(img.shape[0] - h_in * style.PNG_DPI) <= 1 and abs(img.shape[1] - w_in * style.PNG_DPI) <= 1
    assert img.shape[0] / img.shape[1] == pytest.approx(h_in / w_in, rel=0.01)
    # Not blank: there is ink on the page.
    assert (img[..., :3] < 0.5).mean() > 0.005


@pytest.fixture(scope="module")
def data():
    return make_traj()


@pytest.mark.parametrize("fn,name", FUNCS, ids=[n for _, n in FUNCS])
def test_figure_files(tmp_path, data, fn, name):
    traj, meta = data
    fig = fn(traj, meta, out_dir=tmp_path)
    _check_files(fig, tmp_path, name)


def test_paths_figure_is_single_column_and_tall(tmp_path, data):
    fig = plots.plot_paths(*data, out_dir=tmp_path)
    w, h = fig.get_size_inches()
    assert w == pytest.approx(style.COLUMN_WIDTH_IN)
    assert h > w  # the paper's paths span more y than x
    ax = fig.axes[0]
    assert ax.get_aspect() == 1.0
    assert "m" in ax.get_xlabel() and "m" in ax.get_ylabel()
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any(l.startswith("case0 [4, \u22126, \u221250\u00b0]: converged") for l in labels)
    assert any("case1" in l and "contact lost" in l for l in labels)


def test_invalid_samples_are_not_drawn(data):
    traj, meta = data
    fig = plots.plot_speeds(traj, meta)
    ax = fig.axes[0]
    line = [l for l in ax.get_lines() if l.get_label().startswith("case1")][0]
    y = np.asarray(line.get_ydata(), float)
    assert np.isnan(y[len(y) // 2:]).all() and np.isfinite(y[: len(y) // 2]).all()


def test_named_units_and_labels(data):
    traj, meta = data
    f7 = plots.plot_speeds(traj, meta)
    assert "m/s" in f7.axes[0].get_ylabel() and "rad/s" in f7.axes[1].get_ylabel()
    assert "(s)" in f7.axes[-1].get_xlabel()
    f8 = plots.plot_states(traj, meta)
    assert "deg" in f8.axes[1].get_ylabel()
    # Ground truth rho / L drawn thin under the estimate (scale error 8 %).
    thin = [l for l in f8.axes[0].get_lines() if (l.get_gid() or "").startswith("truth")]
    assert len(thin) == 3
    est = [l for l in f8.axes[0].get_lines() if l.get_label().startswith("case0")][0]
    np.testing.assert_allclose(np.asarray(est.get_ydata())[0] / np.asarray(thin[0].get_ydata())[0], 1.08)
    f8b = plots.plot_states(traj, meta, truth="initial")
    thin = [l for l in f8b.axes[0].get_lines() if (l.get_gid() or "").startswith("truth")]
    np.testing.assert_allclose(np.asarray(thin[0].get_ydata())[0], np.asarray(est.get_ydata())[0])


def test_missing_optional_keys(tmp_path):
    traj, meta = make_traj(with_optional=False)
    for fn, name in FUNCS:
        fig = fn(traj, meta, out_dir=tmp_path)
        assert (tmp_path / f"{name}.png").is_file() and (tmp_path / f"{name}.pdf").is_file()
    cam = plots.plot_camera_view(traj, meta)
    assert any("no image features" in t.get_text() for t in cam.axes[0].texts)
    assert cam.axes[0].yaxis_inverted()
    # No target_px / marker_px but features present.
    traj2, meta2 = make_traj()
    del traj2["target_px"], traj2["marker_px"]
    plots.plot_camera_view(traj2, meta2, out_dir=tmp_path, name="cam2")
    assert (tmp_path / "cam2.png").stat().st_size > 10_000


def test_nan_and_empty_cases_never_raise(tmp_path):
    traj, meta = make_traj()
    for k in ("object_pose", "robot_pose", "est_state", "true_state", "cmd", "features_px", "marker_px"):
        traj[k] = np.array(traj[k], float)
        traj[k][0, 10:15] = np.nan
        traj[k][0, 0] = np.nan  # even the first sample
    traj["valid"][2] = False  # a case with no valid sample at all
    traj["failure"][2] = 99  # a code without a name
    paths = plots.plot_all(traj, meta, tmp_path)
    assert len(paths) == 8 and all(p.endswith((".png", ".pdf")) for p in paths)
    for p in paths:
        assert (tmp_path / p).stat().st_size > 5_000
    labels = [t.get_text() for t in plots.plot_paths(traj, meta).legends[0].get_texts()]
    assert any("failure 99" in l for l in labels)


def test_many_cases_stay_readable(tmp_path):
    rng = np.random.default_rng(0)
    starts = [(rng.uniform(-5, 5), rng.uniform(-12, -5), rng.uniform(-0.7, 0.7)) for _ in range(14)]
    traj, meta = make_traj(starts=starts, T=60, failed=(3, 7))
    fig = plots.plot_paths(traj, meta, out_dir=tmp_path)
    assert not fig.legends  # no legend of 14 cases; the key stays inside the axes
    assert fig.axes[0].get_legend() is not None
    _check_files(fig, tmp_path, "fig6_paths")


def test_no_pyplot_figures_leak(data, tmp_path):
    import matplotlib.pyplot as plt

    before = set(plt.get_fignums())
    plots.plot_all(*data, tmp_path)
    assert set(plt.get_fignums()) == before


def test_box_outline():
    P = style.box_outline((1.0, 2.0, 0.0), BOX)
    assert P.shape == (5, 2)
    np.testing.assert_allclose(P[0], P[-1])
    x, y = P[:-1, 0], P[:-1, 1]
    area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    assert area == pytest.approx(BOX[0] * BOX[1])
    np.testing.assert_allclose(P[:-1].mean(axis=0), [1.0, 2.0])
    # θ = 90°: body y (forward) points to world −x, body x (width) to world +y.
    Q = style.box_outline((0.0, 0.0, math.pi / 2), BOX)
    np.testing.assert_allclose(np.ptp(Q[:, 0]), BOX[1], atol=1e-12)
    np.testing.assert_allclose(np.ptp(Q[:, 1]), BOX[0], atol=1e-12)
    front = 0.5 * (Q[2] + Q[3])  # corners 2, 3: the front edge
    np.testing.assert_allclose(front, [-BOX[1] / 2, 0.0], atol=1e-12)


def test_optimisation_and_sensitivity_figures(tmp_path):
    """The figures of pushvs optimize and pushvs sensitivity, from synthetic documents of their shape."""
    from types import SimpleNamespace

    from pushvs_jax.viz.optimize import plot_optimisation, plot_sensitivity

    T = 40
    history = [{"objective": 10.0 / (i + 1), "gains": [0.1, 0.5, 0.3, 0.2 + 0.01 * i]} for i in range(5)]
    summary = {"n_train": 4, "heldout_objective_initial": 8.0, "heldout_objective_final": 3.0}
    search = {"history": [9.0, 8.0, 8.5, 7.0, 6.0]}
    t = np.arange(T) * 0.1
    pose = np.stack([np.c_[1.0 - t / 8, -3.0 + t / 2, 0.1 * t] for _ in range(2)])
    tr = {"object_pose": pose, "valid": np.ones((2, T), bool), "t": np.stack([t, t]),
          "true_state": np.abs(pose) + 0.1}
    cfg = SimpleNamespace(object=SimpleNamespace(size=tuple(BOX)))
    paths = plot_optimisation(tmp_path, history, summary, search, [(None, tr)] * 3, cfg)
    assert [p.rsplit("/", 1)[-1] for p in paths] == ["before_after.png", "gains.png", "loss.png"]
    for name in ("loss", "gains", "before_after"):
        assert (tmp_path / "figures" / f"{name}.pdf").read_bytes()[:5] == b"%PDF-"
    heights, tilts = [2.0, 3.0], [30.0, 45.0, 60.0]
    rows = [{"theta": [h, a, 800.0, 320.0, 240.0], "jacobian": [[0.1, -0.2, 1e-3, 2e-3, -1e-3], [0.0] * 5],
             "fragility": 0.3} for h in heights for a in tilts]
    doc = {"heights": heights, "tilts": tilts, "rows": rows,
           "scales": {"height": 0.5, "tilt_deg": 2.0, "focal_frac": 0.05, "cx": 20.0, "cy": 20.0}}
    fig = plot_sensitivity(doc, tmp_path / "figures")
    assert len(fig.axes) == 12  # six maps and their colour bars
    _check_files(fig, tmp_path / "figures", "sensitivity")


def _with_outcomes(traj, t_stop=(30.0, np.nan, 45.0)):
    """The trajectories as written since the outcome classes: the object's actual speeds (the commands slowed by
    a tenth, so they differ), each case's outcome and stop time."""
    traj = dict(traj)
    traj["object_vel"] = 0.9 * np.asarray(traj["cmd"], float)
    traj["outcome"] = np.array([0, 2, 1])  # converged, failed (contact lost), stopped outside tolerance
    traj["t_stop"] = np.array(t_stop, float)
    return traj


def test_fig7_plots_the_objects_actual_speeds_beside_the_commands(tmp_path, data):
    traj, meta = data
    traj = _with_outcomes(traj)
    fig = plots.plot_speeds(traj, meta, out_dir=tmp_path)
    _check_files(fig, tmp_path, "fig7_speeds")
    for a in (0, 1):
        actual = {l.get_gid(): l for l in fig.axes[a].get_lines() if (l.get_gid() or "").startswith("actual")}
        assert set(actual) == {"actual-0", "actual-1", "actual-2"}
        y = np.asarray(actual["actual-0"].get_ydata(), float)
        np.testing.assert_allclose(y, traj["object_vel"][0, :, a])
        cmd = [l for l in fig.axes[a].get_lines() if l.get_label().startswith("case0")][0]
        assert not np.allclose(np.asarray(cmd.get_ydata(), float), y)  # the commands, drawn apart
        # the failed case's actual speeds stop with its valid samples
        y1 = np.asarray(actual["actual-1"].get_ydata(), float)
        assert np.isnan(y1[len(y1) // 2:]).all()
    keys = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "the object's actual (plant)" in keys and "controller stopped" in keys


def test_fig7_without_object_vel_draws_the_commands_alone(data):
    traj, meta = data
    assert "object_vel" not in traj
    fig = plots.plot_speeds(traj, meta)
    assert not [l for ax in fig.axes for l in ax.get_lines() if (l.get_gid() or "").startswith("actual")]
    assert len([l for l in fig.axes[0].get_lines() if l.get_label().startswith("case")]) == 3


def test_stop_times_are_marked_on_the_state_and_speed_figures(data):
    traj, meta = data
    traj = _with_outcomes(traj)
    for fn in (plots.plot_speeds, plots.plot_states):
        fig = fn(traj, meta)
        for ax in fig.axes:
            stops = {l.get_gid(): l.get_xdata()[0] for l in ax.get_lines() if (l.get_gid() or "").startswith("stop")}
            assert stops == {"stop-0": 30.0, "stop-2": 45.0}  # case1 never stopped (NaN)
    # from meta too (a run's summary), and nothing without either
    plain, meta2 = make_traj()
    meta2 = {**meta2, "t_stop": [np.nan, np.nan, 12.5]}
    fig = plots.plot_states(plain, meta2)
    assert [l.get_xdata()[0] for l in fig.axes[0].get_lines() if l.get_gid() == "stop-2"] == [12.5]
    fig = plots.plot_states(plain, make_traj()[1])
    assert not [l for l in fig.axes[0].get_lines() if (l.get_gid() or "").startswith("stop")]


def test_legends_name_the_outcome_classes(data):
    traj, meta = data
    traj = _with_outcomes(traj)
    labels = [t.get_text() for t in plots.plot_paths(traj, meta).legends[0].get_texts()]
    assert labels[0].endswith(": converged")
    assert labels[1].endswith(": contact lost")
    assert labels[2].endswith(": stopped outside tolerance")  # failure code NONE, yet not converged
    # an older file (no outcome): the failure code decides, as before
    plain = {k: v for k, v in traj.items() if k not in ("outcome", "t_stop")}
    labels = [t.get_text() for t in plots.plot_paths(plain, meta).legends[0].get_texts()]
    assert labels[2].endswith(": converged")
