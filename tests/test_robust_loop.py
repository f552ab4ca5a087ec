"""The robust front-end inside the loop (docs/robust.md): presets, feature layouts, the endgame, a faulty detector.

The filter and the robust homography are tested on their own in test_filter.py and test_robust.py; that every
default result is unchanged with them off is the golden tests' job (tests/test_golden.py).
"""

from __future__ import annotations

import importlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from pushvs_jax.failures import Failure
from pushvs_jax.loop import LoopSettings
from pushvs_jax.sim.scene import box_features, texture_fractions
from pushvs_jax.study.build import params_from_config, settings_from_config
from pushvs_jax.study.config import ROBUST_PRESET, load_config
from pushvs_jax.study.config.load import variant_configs
from pushvs_jax.vision import filter_init, image_state, state_from_pose

rollout_mod = importlib.import_module("pushvs_jax.loop.rollout")


def test_the_robust_preset_sets_its_keys_and_an_explicit_key_wins():
    cfg = load_config(None, ["control.preset=robust"])
    assert cfg.vision.filter == "ekf" and cfg.vision.homography == "hypotheses" and cfg.vision.still_frames == 30
    assert cfg.rectifier.mode == "held" and cfg.rectifier.calibration_views == 32 and cfg.vision.filter_process == 1.0
    assert cfg.control.endgame == "hold_bearing" and cfg.control.direction_set == "any"  # the paper's law
    cfg = load_config(None, ["control.preset=robust", "vision.filter=none"])
    assert cfg.vision.filter == "none" and cfg.vision.homography == "hypotheses"
    both = load_config(None, ["control.preset=sticking+robust"])
    assert both.vision.filter == "ekf" and both.control.direction_set == "face_normals"
    assert set(ROBUST_PRESET) == {"vision", "rectifier", "control"}
    assert load_config(None, ["control.preset=robust", "rectifier.mode=fused"]).rectifier.mode == "fused"


def test_a_variant_naming_a_preset_gets_its_keys(tmp_path):
    f = tmp_path / "v.toml"
    f.write_text(
        '[sweep.variants.plain]\n[sweep.variants.robust]\n"control.preset" = "robust"\n'
        '[sweep.variants.robust_no_filter]\n"control.preset" = "robust"\n"vision.filter" = "none"\n'
    )
    got = dict(variant_configs(load_config(f, [])))
    assert got["plain"].vision.filter == "none" and got["plain"].control.endgame == "paper"
    assert got["robust"].vision.filter == "ekf" and got["robust"].control.endgame == "hold_bearing"
    assert got["robust_no_filter"].vision.filter == "none" and got["robust_no_filter"].vision.homography == "hypotheses"


def test_a_detector_without_faults_leaves_them_out_of_the_program():
    p = params_from_config(load_config(None, []))
    assert p.dropout is None and p.outlier_prob is None and p.outlier_px is None
    p = params_from_config(load_config(None, ["camera.dropout=0.1"]))
    assert p.dropout is not None and float(p.dropout[0]) == pytest.approx(0.1)


@pytest.mark.parametrize("count", [4, 5, 8, 16, 64])
def test_texture_features_are_the_corners_then_points_inside(count):
    size = jnp.asarray([1.0, 0.8, 0.5])
    f = np.asarray(box_features(size, "texture", count))
    assert f.shape == (count, 2)
    np.testing.assert_allclose(f[:4], np.asarray(box_features(size, "corners")))
    inside = f[4:]
    assert np.all(np.abs(inside[:, 0]) < 0.5 * 0.8 + 1e-9) and np.all(np.abs(inside[:, 1]) < 0.4 * 0.8 + 1e-9)
    assert len(np.unique(np.round(inside, 9), axis=0)) == count - 4  # distinct
    np.testing.assert_allclose(
        texture_fractions(count)[: max(count - 8, 0)], texture_fractions(max(count - 4, 4))[: max(count - 8, 0)]
    )
    with pytest.raises(ValueError, match="4 to 64"):
        box_features(size, "texture", 3)


def test_the_outline_fixes_the_frame_and_inner_points_only_add_information():
    """Noise-free, fronto-parallel: the state from 8 texture features (outline = the 4 corners) is the corners'."""
    f = np.asarray(box_features(jnp.asarray([1.0, 0.8, 0.5], jnp.float64), "texture", 8), np.float64)
    th, t = 0.4, np.array([1.5, -2.0])
    rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    cur = f @ rot.T + t
    T = jnp.eye(3, dtype=jnp.float64)
    got = image_state(jnp.asarray(f), jnp.asarray(cur), T, 0.3, outline=4)
    ref = image_state(jnp.asarray(f[:4]), jnp.asarray(cur[:4]), T, 0.3)
    for a, b in zip(got, ref, strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-12)
    # Without the outline the non-symmetric inner points would move the origin off G: a different state.
    off = image_state(jnp.asarray(f), jnp.asarray(cur), T, 0.3)
    assert float(jnp.abs(off.rho_bar - ref.rho_bar)) > 1e-3


def _track(dtype=jnp.float64):
    carry_mod = importlib.import_module("pushvs_jax.loop.carry")
    from pushvs_jax.vision import heading_filter_init

    return carry_mod.TrackMemory(
        filter=filter_init(jnp.asarray(0.0, dtype), jnp.asarray(0.5, dtype), dtype),
        twist=jnp.zeros(2, dtype),
        headings=heading_filter_init(2, dtype),
        turn=jnp.zeros(2, dtype),
        holding=jnp.array(False),
        beta=jnp.zeros((), dtype),
    )


def test_hold_bearing_holds_the_bearing_below_the_threshold_and_never_pulls():
    settings = LoopSettings.paper(endgame_law="hold_bearing", endgame_rho=0.1)
    delta = jnp.asarray(0.2)
    flt = filter_init(jnp.asarray(0.0), jnp.asarray(0.5), jnp.float64)
    far = state_from_pose(jnp.asarray([0.0, -0.5]), jnp.asarray(0.05), delta, 1.0)
    law, holding, _ = rollout_mod.hold_bearing(far, _track(), delta, flt, jnp.array(True), settings)
    assert not bool(holding) and float(law.alpha_bar) == float(far.alpha_bar)
    near = state_from_pose(jnp.asarray([0.03, -0.05]), jnp.asarray(0.05), delta, 1.0)
    law, holding, beta = rollout_mod.hold_bearing(near, _track(), delta, flt, jnp.array(True), settings)
    theta = float(near.phi_bar + delta)
    assert bool(holding) and float(beta) == pytest.approx(float(np.angle(np.exp(1j * (theta - float(near.alpha_bar))))))
    # On entry the law's state is the measured one (the bearing held is the bearing seen).
    assert float(law.rho_bar) == pytest.approx(float(near.rho_bar)) and float(law.alpha_bar) == pytest.approx(
        float(near.alpha_bar)
    )
    # Past the target along the held bearing: the bearing seen now has flipped, the held one has not, and the
    # distance left along it is 0 (no pull); alpha_bar follows theta alone.
    track = _track()._replace(holding=holding, beta=beta)
    past = state_from_pose(jnp.asarray([-0.015, 0.025]), jnp.asarray(0.08), delta, 1.0)
    assert abs(float(past.alpha_bar)) > 1.0  # what the paper's law would turn on
    law, holding, beta2 = rollout_mod.hold_bearing(past, track, delta, flt, jnp.array(True), settings)
    assert bool(holding) and float(beta2) == float(beta)
    assert float(law.rho_bar) == 0.0
    np.testing.assert_allclose(float(law.alpha_bar), float(np.angle(np.exp(1j * (float(past.phi_bar + delta) - float(beta))))))
    assert abs(float(law.alpha_bar)) < 0.5
    # Pushed away beyond twice the threshold: it lets go.
    away = state_from_pose(jnp.asarray([0.0, -0.3]), jnp.asarray(0.0), delta, 1.0)
    law, holding, _ = rollout_mod.hold_bearing(away, track, delta, flt, jnp.array(True), settings)
    assert not bool(holding) and float(law.rho_bar) == float(away.rho_bar)


def test_a_faulty_detector_is_tracked_through():
    """20 % dropout and 5 % false matches on 8 features, 0.5 px: the robust front-end keeps a finite state in
    every frame (the filter predicts through frames without one) and the rollout is graded, not a NaN."""
    cfg = load_config(
        None,
        [
            "control.preset=robust",
            "object.features=texture",
            "object.feature_count=8",
            "camera.noise_px=0.5",
            "camera.dropout=0.2",
            "camera.outlier_prob=0.05",
            "run.horizon_s=12",
            "cases=[[2, -11, 0]]",
        ],
    )
    s = settings_from_config(cfg, record=True)
    out = jax.jit(rollout_mod.batched_rollout(s))(params_from_config(cfg))
    sm, tr = out.summary, out.trajectory
    assert int(sm.failure[0]) != Failure.NUMERICAL
    valid = np.asarray(tr.valid[0])
    assert valid[:20].all()  # it ran for 4 s at least
    est = np.asarray(tr.est_state[0])[valid]
    assert np.isfinite(est).all()
    # Most frames still give the vision a state of its own (OK): the filter is corrected, not only predicting.
    status = np.asarray(tr.vision_status[0])[valid]
    assert np.mean(status == 0) > 0.5
