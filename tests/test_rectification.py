"""Rectification (eqs. 3-9), the image state (eq. 16) and the rectifier modes, against ground truth."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import assume, given, strategies as st

import scenes as S
from pushvs_jax.vision import (
    RectifierLevel,
    affine_residuals,
    affine_rectifier,
    det_normalise,
    estimate_homography,
    fuse_rectifiers,
    image_state,
    normalise_points,
    normaliser,
    rectifier_anisotropy,
    rectify_frame,
    similarity_residuals,
)


@jax.jit
def analyse(target_px, current_px, delta):
    """One frame through the per-frame rectifier, with the residuals of eqs. (5) and (8)."""
    nrm = normaliser(target_px)
    tq, cq = normalise_points(nrm, target_px), normalise_points(nrm, current_px)
    H = det_normalise(estimate_homography(tq, cq).H)
    fr = rectify_frame(H, tq)
    H_A = affine_rectifier(fr.horizon)
    A = H_A @ H @ jnp.linalg.inv(H_A)
    A = A / A[2, 2]
    H_S = fr.T @ jnp.linalg.inv(H_A)
    return fr, image_state(tq, cq, fr.T, delta), affine_residuals(H, fr.horizon), similarity_residuals(H_S, A)


@jax.jit
def state_with(target_px, current_px, T, delta):
    nrm = normaliser(target_px)
    return image_state(normalise_points(nrm, target_px), normalise_points(nrm, current_px), T, delta)


@jax.jit
def frame_T(target_px, current_px):
    return analyse(target_px, current_px, 0.0)[0]


def camera_from(height, tilt_deg, yaw, focal, du, dv, dtype=jnp.float64):
    c = np.array([0.0, -4.0, 0.0])
    horiz = height / np.tan(np.deg2rad(tilt_deg))
    eye = c + np.array([-horiz * np.sin(yaw), -horiz * np.cos(yaw), height])
    return S.camera(eye, c, focal=focal, cx=640 + du, cy=480 + dv, dtype=dtype)


cameras = st.tuples(
    st.floats(3.0, 15.0),  # height (m)
    st.floats(25.0, 85.0),  # tilt below the horizon (deg)
    st.floats(-np.pi, np.pi),  # yaw
    st.floats(400.0, 2000.0),  # focal length (px)
    st.floats(-100.0, 100.0),  # principal point offsets (px)
    st.floats(-100.0, 100.0),
)
poses = st.tuples(st.floats(-4, 4), st.floats(-10, 2), st.floats(5.0, 175.0), st.sampled_from([-1.0, 1.0]))


def visible_pair(cam, pose, n=4, min_px=0.0):
    tgt, vt = S.observe_px(cam, (0.0, 0.0, 0.0), n)
    cur, vc = S.observe_px(cam, pose, n)
    ok = vt.all() and vc.all() and np.ptp(cur[:, 0]) >= min_px and np.ptp(tgt[:, 0]) >= min_px
    return tgt, cur, ok


@given(cameras, poses, st.floats(-1.0, 1.0))
def test_float64_exact(cam_p, pose_p, delta):
    cam = camera_from(*cam_p)
    pose = (pose_p[0], pose_p[1], np.deg2rad(pose_p[2]) * pose_p[3])
    tgt, cur, ok = visible_pair(cam, pose)
    assume(ok and np.hypot(pose[0], pose[1]) > 0.1)  # alpha is undefined at the target
    fr, s, r5, r8 = analyse(jnp.asarray(tgt), jnp.asarray(cur), delta)
    assert int(fr.level) == RectifierLevel.SIMILARITY
    assert np.max(np.abs(np.asarray(r5))) <= 1e-12
    assert np.max(np.abs(np.asarray(r8))) <= 1e-9
    rho, alpha, phi = S.true_state(pose, delta)
    assert abs(S.wrap(float(s.alpha_bar) - alpha)) <= 1e-8
    assert abs(S.wrap(float(s.phi_bar) - phi)) <= 1e-8
    assert abs(float(s.rho_bar) * S.L_WORLD / rho - 1.0) <= 1e-8


def test_never_mirrored():
    """sign(phi_bar) = sign(phi) over many cameras: the orientation rule picks H_S, not its mirror."""
    rng = np.random.default_rng(7)
    checked = 0
    while checked < 150:
        cam = S.random_camera(rng)
        th = rng.uniform(np.deg2rad(5), np.deg2rad(175)) * rng.choice([-1, 1])
        pose = (rng.uniform(-4, 4), rng.uniform(-10, 0), th)
        tgt, cur, ok = visible_pair(cam, pose)
        if not ok:
            continue
        s = analyse(jnp.asarray(tgt), jnp.asarray(cur), 0.0)[1]
        assert np.sign(float(s.phi_bar)) == np.sign(th)
        checked += 1


def float32_errors(s, pose, delta=0.0):
    rho, alpha, phi = S.true_state(pose, delta)
    return max(abs(S.wrap(float(s.alpha_bar) - alpha)), abs(S.wrap(float(s.phi_bar) - phi)))


def test_float32_per_frame():
    """|theta| in [30, 150] deg, object >= 20 px across: per-frame state within 1e-3 rad."""
    rng = np.random.default_rng(8)
    worst, n = 0.0, 0
    while n < 100:
        cam = S.random_camera(rng)
        th = rng.uniform(np.deg2rad(30), np.deg2rad(150)) * rng.choice([-1, 1])
        pose = (rng.uniform(-4, 4), rng.uniform(-10, 0), th)
        tgt, cur, ok = visible_pair(cam, pose, min_px=20)
        if not ok:
            continue
        fr, s, _, _ = analyse(jnp.asarray(tgt, jnp.float32), jnp.asarray(cur, jnp.float32), jnp.float32(0.0))
        assert s.alpha_bar.dtype == jnp.float32
        worst = max(worst, float32_errors(s, pose))
        n += 1
    assert worst <= 1e-3, worst


def test_float32_held_anywhere():
    """A rectifier held from one well-posed frame: 2e-3 rad on any frame, small or no rotation included."""
    rng = np.random.default_rng(9)
    worst, n = 0.0, 0
    while n < 30:
        cam = S.random_camera(rng)
        tgt, cur0, ok = visible_pair(cam, (1.0, -5.0, np.deg2rad(70)), min_px=20)
        if not ok:
            continue
        T = frame_T(jnp.asarray(tgt, jnp.float32), jnp.asarray(cur0, jnp.float32)).T
        for th in [0.0, 1e-3, -0.05, 0.4, -2.5, np.pi]:
            pose = (rng.uniform(-4, 4), rng.uniform(-10, 0), th)
            _, cur, ok2 = visible_pair(cam, pose)
            if not ok2:
                continue
            s = state_with(jnp.asarray(tgt, jnp.float32), jnp.asarray(cur, jnp.float32), T, jnp.float32(0.0))
            worst = max(worst, float32_errors(s, pose))
        n += 1
    assert worst <= 2e-3, worst


def test_held_rectifier_is_a_constant_of_the_camera():
    """float64: the rectifier from one frame gives every other frame's exact state."""
    rng = np.random.default_rng(10)
    cam = S.camera((3.0, -16.0, 9.0))
    tgt, cur0, ok = visible_pair(cam, (2.0, -6.0, 0.9))
    assert ok
    T = frame_T(jnp.asarray(tgt), jnp.asarray(cur0)).T
    for _ in range(20):
        pose = (rng.uniform(-4, 4), rng.uniform(-10, 0), rng.uniform(-np.pi, np.pi))
        _, cur, ok = visible_pair(cam, pose)
        if not ok:
            continue
        held = state_with(jnp.asarray(tgt), jnp.asarray(cur), T, 0.3)
        rho, alpha, phi = S.true_state(pose, 0.3)
        assert abs(S.wrap(float(held.alpha_bar) - alpha)) < 1e-8
        assert abs(S.wrap(float(held.phi_bar) - phi)) < 1e-8
        assert abs(float(held.rho_bar) * S.L_WORLD / rho - 1) < 1e-8


def test_two_cameras_same_state():
    cam_a = S.camera((0.0, -18.0, 10.0))
    cam_b = S.camera((-9.0, 2.0, 5.0), target=(0.0, -5.0, 0.0), focal=600.0, cx=600.0, cy=500.0)
    for pose in [(4.0, -6.0, np.deg2rad(-50)), (-3.0, -8.0, np.deg2rad(40)), (1.0, -3.0, 2.0)]:
        out = []
        for cam in (cam_a, cam_b):
            tgt, cur, ok = visible_pair(cam, pose)
            assert ok
            s = analyse(jnp.asarray(tgt), jnp.asarray(cur), 0.2)[1]
            out.append(np.array([s.rho_bar, s.alpha_bar, s.phi_bar]))
        np.testing.assert_allclose(out[0], out[1], atol=1e-9)


def test_fused_beats_per_frame_with_noise():
    """0.5 px noise, 8 points, object >= 40 px: fused median angle error < 1 deg and well below per-frame.

    The target image is the object at rest (averaged over many frames, so
    noise-free here); current images carry 0.5 px noise.  24 calibration
    frames with |theta| in [20, 160] deg are fused; 10 other frames per camera
    are evaluated.  The angle error is max(|alpha_bar - alpha|, |phi_bar - phi|).
    """
    rng = np.random.default_rng(3)
    per_frame, fused = [], []
    cams = 0
    while cams < 12:
        cam = camera_from(rng.uniform(6, 10), rng.uniform(30, 45), rng.uniform(-0.4, 0.4), 1000.0, 0.0, 0.0)
        tgt, _, ok = visible_pair(cam, (0.0, 0.0, 0.0), n=8, min_px=40)
        if not ok:
            continue

        def noisy_frame(th):
            pose = (rng.uniform(-3, 3), rng.uniform(-8, -1), th)
            cur, vis = S.observe_px(cam, pose, 8)
            return pose, cur + rng.normal(size=cur.shape) * 0.5, vis.all() and np.ptp(cur[:, 0]) >= 40

        calib = []
        while len(calib) < 24:
            _, cur, ok = noisy_frame(rng.uniform(np.deg2rad(20), np.deg2rad(160)) * rng.choice([-1, 1]))
            if ok:
                calib.append(cur)
        frames = jax.vmap(frame_T, in_axes=(None, 0))(jnp.asarray(tgt, jnp.float32), jnp.asarray(np.stack(calib), jnp.float32))
        nrm = normaliser(jnp.asarray(tgt, jnp.float32))
        T_fused, _, ok = fuse_rectifiers(frames, normalise_points(nrm, jnp.asarray(tgt, jnp.float32)))
        assert bool(ok)
        k = 0
        while k < 10:
            pose, cur, ok = noisy_frame(rng.uniform(np.deg2rad(20), np.deg2rad(160)) * rng.choice([-1, 1]))
            if not ok:
                continue
            fr, s_pf, _, _ = analyse(jnp.asarray(tgt, jnp.float32), jnp.asarray(cur, jnp.float32), jnp.float32(0.0))
            s_fu = state_with(jnp.asarray(tgt, jnp.float32), jnp.asarray(cur, jnp.float32), T_fused, jnp.float32(0.0))
            per_frame.append(float32_errors(s_pf, pose))
            fused.append(float32_errors(s_fu, pose))
            k += 1
        cams += 1
    med_pf, med_fu = np.rad2deg(np.median(per_frame)), np.rad2deg(np.median(fused))
    assert med_fu < 1.0, (med_fu, med_pf)
    assert med_fu < 0.6 * med_pf, (med_fu, med_pf)


# ---------------------------------------------------------------- degenerate frames

SQ = S.box_outline(4)


def _frame(H, tq=None):
    tq = jnp.asarray(SQ) if tq is None else tq
    return jax.jit(rectify_frame)(jnp.asarray(H), tq)


def test_identity_flagged():
    fr = _frame(np.eye(3))
    assert bool(fr.near_identity) and int(fr.level) == RectifierLevel.NONE and float(fr.sin_theta) == 0.0


def test_pure_translation_gives_affine_only():
    cam = S.camera((3.0, -16.0, 9.0))
    tgt, cur, ok = visible_pair(cam, (2.0, -6.0, 0.0))
    assert ok
    fr = analyse(jnp.asarray(tgt), jnp.asarray(cur), 0.0)[0]
    assert bool(fr.translation) and int(fr.level) == RectifierLevel.AFFINE
    # The horizon from the translation is the true one: it agrees with a rotation frame's.
    _, cur_r, _ = visible_pair(cam, (2.0, -6.0, 1.0))
    fr_r = analyse(jnp.asarray(tgt), jnp.asarray(cur_r), 0.0)[0]
    np.testing.assert_allclose(np.asarray(fr.horizon), np.asarray(fr_r.horizon), rtol=1e-6, atol=1e-9)


def test_half_turn_flagged():
    cam = S.camera((3.0, -16.0, 9.0))
    tgt, cur, ok = visible_pair(cam, (1.0, -5.0, np.pi))
    assert ok
    fr = analyse(jnp.asarray(tgt), jnp.asarray(cur), 0.0)[0]
    assert float(fr.sin_theta) < 1e-6
    assert int(fr.level) != RectifierLevel.SIMILARITY


def test_gradients_finite_at_degenerate_frames():
    cam = S.camera((3.0, -16.0, 9.0))
    tgt, _, _ = visible_pair(cam, (0.0, 0.0, 0.0))

    def f(c):
        fr, s, _, _ = analyse(jnp.asarray(tgt), c, 0.1)
        return jnp.sum(fr.T) + s.rho_bar + s.alpha_bar + s.phi_bar + fr.sin_theta

    grad = jax.jit(jax.grad(f))  # one compiled gradient for the three frames (same target, same shapes)
    for pose in [(0.0, 0.0, 0.0), (2.0, -6.0, 0.0), (1.0, -5.0, np.pi)]:
        _, cur, _ = visible_pair(cam, pose)
        g = grad(jnp.asarray(cur))
        assert np.all(np.isfinite(np.asarray(g))), pose


def test_grad_matches_finite_differences():
    cam = S.camera((3.0, -16.0, 9.0))
    tgt, cur, _ = visible_pair(cam, (2.0, -6.0, 0.8))
    f = jax.jit(lambda c: analyse(jnp.asarray(tgt), c, 0.1)[1].alpha_bar)
    g = jax.jit(jax.grad(lambda c: analyse(jnp.asarray(tgt), c, 0.1)[1].alpha_bar))(jnp.asarray(cur))
    eps = 1e-5
    for i, j in [(0, 0), (1, 1), (3, 0)]:
        e = np.zeros_like(cur)
        e[i, j] = eps
        fd = (float(f(jnp.asarray(cur + e))) - float(f(jnp.asarray(cur - e)))) / (2 * eps)
        assert abs(float(g[i, j]) - fd) < 1e-6 * max(1, abs(fd))


def test_vmap_over_frames():
    cam = S.camera((3.0, -16.0, 9.0))
    tgt, _, _ = visible_pair(cam, (0.0, 0.0, 0.0))
    poses = [(1.0, -3.0, 0.5), (-2.0, -7.0, -1.0), (3.0, -8.0, 2.0)]
    curs = np.stack([visible_pair(cam, p)[1] for p in poses])
    out = jax.vmap(analyse, in_axes=(None, 0, None))(jnp.asarray(tgt), jnp.asarray(curs), 0.0)[1]
    for k, p in enumerate(poses):
        assert abs(S.wrap(float(out.phi_bar[k]) - p[2])) < 1e-8


def test_fused_rectifier_jit_vmap_grad():
    """fuse_rectifiers under jit, and its gradient (through the per-frame closed forms) matches finite differences."""
    cam = S.camera((3.0, -16.0, 9.0))
    tgt, _, _ = visible_pair(cam, (0.0, 0.0, 0.0))
    curs = np.stack([visible_pair(cam, p)[1] for p in [(1.0, -3.0, 0.9), (-2.0, -7.0, -1.2), (2.0, -6.0, 2.0)]])
    _, probe, _ = visible_pair(cam, (1.5, -5.0, 0.4))
    nrm = normaliser(jnp.asarray(tgt))
    tq = normalise_points(nrm, jnp.asarray(tgt))

    def f(c):
        frames = jax.vmap(frame_T, in_axes=(None, 0))(jnp.asarray(tgt), c)
        T, _, _ = fuse_rectifiers(frames, tq)
        return image_state(tq, normalise_points(nrm, jnp.asarray(probe)), T, 0.2).alpha_bar

    c0 = jnp.asarray(curs)
    g = jax.jit(jax.grad(f))(c0)
    assert np.all(np.isfinite(np.asarray(g)))
    fj = jax.jit(f)
    eps = 1e-5
    for idx in [(0, 0, 0), (1, 2, 1), (2, 3, 0)]:
        e = np.zeros(c0.shape)
        e[idx] = eps
        fd = (float(fj(c0 + e)) - float(fj(c0 - e))) / (2 * eps)
        assert abs(float(g[idx]) - fd) < 1e-6 * max(1.0, abs(fd)), idx
    # Noise-free, the fused rectifier gives the exact state.
    rho, alpha, phi = S.true_state((1.5, -5.0, 0.4), 0.2)
    assert abs(float(fj(c0)) - alpha) < 1e-8


def test_a_half_turn_is_never_a_similarity_whatever_the_rounding():
    """At a half-turn sin(theta) = 0 and s2 = det M sin^2(theta) is rounding alone: its sign must not decide the
    level.  The same frame with its points moved by 1e-12 px in 32 ways (rounding-sized changes of H) gives no
    similarity in any of them.  Without the floor on s2, about half of them did (and jaxlib 0.10.2's LAPACK
    flipped the unperturbed frame itself: the one test that failed in the issue's loaded run)."""
    cam = S.camera((3.0, -16.0, 9.0))
    tgt, cur, ok = visible_pair(cam, (1.0, -5.0, np.pi))
    assert ok
    jitter = np.random.default_rng(0).normal(scale=1e-12, size=(32,) + cur.shape)
    frames = jax.vmap(lambda c: analyse(jnp.asarray(tgt), c, 0.0)[0])(jnp.asarray(cur + jitter))
    assert np.all(np.asarray(frames.level) != RectifierLevel.SIMILARITY), np.asarray(frames.level)
    assert np.all(np.asarray(frames.sin_theta) == 0.0)
    # a rotation just above the floor still solves
    _, cur_r, _ = visible_pair(cam, (1.0, -5.0, np.pi - 1e-5))
    fr = analyse(jnp.asarray(tgt), jnp.asarray(cur_r), 0.0)[0]
    assert int(fr.level) == RectifierLevel.SIMILARITY and float(fr.sin_theta) == pytest.approx(1e-5, rel=1e-3)


# ---------------------------------------------------------------- conditioning


def test_rectifier_anisotropy_closed_form():
    """sigma_1 / sigma_2 of the rectifier's Jacobian: 1 for a similarity, k for a stretch, capped beyond the horizon."""
    q = jnp.asarray(SQ * 0.8)
    c, s = np.cos(0.7), np.sin(0.7)
    sim = jnp.asarray([[2 * c, -2 * s, 0.3], [2 * s, 2 * c, -0.1], [0.0, 0.0, 1.0]])
    assert abs(float(rectifier_anisotropy(sim, q)) - 1.0) < 1e-6
    stretch = jnp.asarray(np.diag([1.0, 57.0, 1.0]))
    assert abs(float(rectifier_anisotropy(sim @ stretch, q)) - 57.0) < 1e-6
    # projective: against the Jacobian's singular values by autodiff, at each point
    T = jnp.asarray([[1.0, 0.2, 0.0], [0.1, 3.0, 0.0], [0.3, -0.4, 1.0]])
    worst = 0.0
    for p in np.asarray(q):
        J = jax.jacfwd(lambda x: (T[:2, :2] @ x + T[:2, 2]) / (T[2, :2] @ x + T[2, 2]))(jnp.asarray(p))
        sv = np.linalg.svd(np.asarray(J), compute_uv=False)
        worst = max(worst, sv[0] / sv[1])
    assert abs(float(rectifier_anisotropy(T, q)) - worst) < 1e-9 * worst
    # a point on the far side of the horizon, and weights leaving it out
    far = jnp.concatenate([q, jnp.asarray([[0.0, 3.0]])])
    assert float(rectifier_anisotropy(T, far)) == 1.0 / np.finfo(np.float64).eps
    w = jnp.asarray([1.0] * 4 + [0.0])
    assert abs(float(rectifier_anisotropy(T, far, w)) - worst) < 1e-9 * worst
    g = jax.grad(lambda t: rectifier_anisotropy(T.at[1, 1].set(t), q))(3.0)
    assert np.isfinite(float(g))
