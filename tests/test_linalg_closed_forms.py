"""The closed forms the rollout uses once per frame (vision/_linalg.py), against numpy in float64."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from pushvs_jax import HomographyStatus, estimate_homography
from pushvs_jax.vision import active_kernels, kernel_style
from pushvs_jax.vision._linalg import cholesky_solve, det3, inv3, matmul, sym3_smallest_eigvec


@pytest.fixture(params=["fused", "library"])
def style(request):
    """Both kernel styles (on a CPU, "auto" is "library"); restored afterwards."""
    with kernel_style(request.param):
        yield request.param


def test_det_inv_matmul_match_numpy(style):
    rng = np.random.default_rng(0)
    for _ in range(20):
        M = rng.normal(size=(3, 3))
        assert abs(float(det3(jnp.asarray(M))) - np.linalg.det(M)) < 1e-12 * max(1.0, abs(np.linalg.det(M)))
        np.testing.assert_allclose(np.asarray(inv3(jnp.asarray(M))), np.linalg.inv(M), rtol=1e-9, atol=1e-9)
        for a_shape, b_shape in [((3, 3), (3, 3)), ((8, 3), (3,)), ((3,), (3, 4)), ((16, 9), (9, 8)), ((5,), (5,))]:
            a, b = rng.normal(size=a_shape), rng.normal(size=b_shape)
            np.testing.assert_allclose(np.asarray(matmul(jnp.asarray(a), jnp.asarray(b))), a @ b, rtol=1e-12, atol=1e-12)


def test_cholesky_solve_and_pivots():
    rng = np.random.default_rng(1)
    for _ in range(20):
        A = rng.normal(size=(8, 11))
        A = A @ A.T
        b = rng.normal(size=8)
        x, piv = cholesky_solve(jnp.asarray(A), jnp.asarray(b))
        np.testing.assert_allclose(np.asarray(x), np.linalg.solve(A, b), rtol=1e-8)
        # The squared pivots multiply to the determinant.
        assert np.isclose(np.prod(np.asarray(piv)), np.linalg.det(A), rtol=1e-8)
    # Singular: a pivot is not positive, and the result stays finite.
    v = rng.normal(size=(8, 3))
    x, piv = cholesky_solve(jnp.asarray(v @ v.T), jnp.asarray(rng.normal(size=8)))
    assert np.all(np.isfinite(np.asarray(x))) and float(jnp.min(piv)) < 1e-10


@pytest.mark.parametrize("noise", [0.0, 1e-6, 1e-3])
def test_smallest_eigvec_of_dual_conics(noise):
    rng = np.random.default_rng(2)
    for _ in range(50):
        T = rng.normal(size=(3, 3)) + 2 * np.eye(3)
        Ti = np.linalg.inv(T)
        C = Ti[:, :2] @ Ti[:, :2].T
        C /= np.linalg.norm(C)
        E = rng.normal(size=(3, 3)) * noise
        C = C + E @ E.T
        v = np.asarray(sym3_smallest_eigvec(jnp.asarray(C)))
        w, V = np.linalg.eigh(C)
        if w[1] < 1e-4 * w[2] or w[1] < 1e3 * max(w[0], 1e-15):
            continue  # near rank 1 (T near singular), or no gap: the null vector itself is ill-defined
        assert 1 - abs(v @ V[:, 0]) < 1e-10


def test_smallest_eigvec_gradient_finite_when_large_eigenvalues_meet():
    # A fronto-parallel dual conic: eigenvalues (a, a, 0).  The trigonometric closed form has no gradient there.
    C = jnp.diag(jnp.array([1.0, 1.0, 0.0])) / jnp.sqrt(2.0)
    g = jax.grad(lambda c: sym3_smallest_eigvec(c)[2])(C)
    assert bool(jnp.all(jnp.isfinite(g)))


def _random_views(rng, count, n, spread, noise_px=0.0):
    """``count`` pairs (src, dst) of ``n`` pixels, dst = H src for an H near the identity (``spread``) plus noise."""
    srcs, dsts = [], []
    for _ in range(count):
        H = np.eye(3)
        H[:2, :2] += rng.normal(size=(2, 2)) * spread
        H[:2, 2] = rng.uniform(-50, 50, size=2)
        H[2, :2] = rng.uniform(-1e-3, 1e-3, size=2)
        src = rng.uniform(0, 640, size=(n, 2))
        ph = np.c_[src, np.ones(n)] @ H.T
        srcs.append(src), dsts.append(ph[:, :2] / ph[:, 2:] + (rng.normal(size=(n, 2)) * noise_px if noise_px else 0.0))
    return srcs, dsts


def test_homography_solvers_agree():
    rng = np.random.default_rng(3)
    est_n = jax.jit(jax.vmap(lambda s, d: estimate_homography(s, d, solver="normal")))
    est_e = jax.jit(jax.vmap(lambda s, d: estimate_homography(s, d, solver="eigh")))
    srcs, dsts = _random_views(rng, 50, 8, 0.2, noise_px=0.3)
    a, b = est_n(jnp.asarray(np.stack(srcs)), jnp.asarray(np.stack(dsts))), est_e(jnp.asarray(np.stack(srcs)), jnp.asarray(np.stack(dsts)))
    assert np.all(np.asarray(a.status) == HomographyStatus.OK) and np.all(np.asarray(b.status) == HomographyStatus.OK)
    Ha = np.asarray(a.H) / np.asarray(a.H)[:, 2:, 2:]
    Hb = np.asarray(b.H) / np.asarray(b.H)[:, 2:, 2:]
    # Both refine the same geometric error to its minimum.
    np.testing.assert_allclose(Ha, Hb, rtol=1e-6, atol=1e-8)
    assert np.all(np.asarray(a.conditioning) > 1e-4)
    with pytest.raises(ValueError, match="solver"):
        estimate_homography(jnp.asarray(srcs[0]), jnp.asarray(dsts[0]), solver="svd")


def test_four_point_closed_form_is_the_dlt_solution():
    """Four correspondences: the closed form ("four-point", what "fused" uses for them) and the refined DLT
    ("normal", "eigh") give the same homography (float64: to 1e-9 of a unit-norm H), the same status and, with
    "normal", the same conditioning; every status of a degenerate set is the DLT's too.  The style "fused"
    picks the closed form for four points and the DLT for more; "fused-dlt" the DLT always."""
    rng = np.random.default_rng(5)
    srcs, dsts = _random_views(rng, 200, 4, 0.3)
    # degenerate sets: a repeated point, three points on a line, all on one line, a NaN
    for bad in range(4):
        src = rng.uniform(0, 640, size=(4, 2))
        if bad == 0:
            src[3] = src[1]
        elif bad == 1:
            src[2] = 0.3 * src[0] + 0.7 * src[1]
        elif bad == 2:
            src[2:] = [0.3 * src[0] + 0.7 * src[1], 1.4 * src[0] - 0.4 * src[1]]
        srcs.append(src), dsts.append(src * 1.1 + 3.0 if bad < 3 else np.full((4, 2), np.nan))
    S, D = jnp.asarray(np.stack(srcs), jnp.float64), jnp.asarray(np.stack(dsts), jnp.float64)  # the suite runs with x64
    out = {sv: jax.jit(jax.vmap(lambda s, d, sv=sv: estimate_homography(s, d, solver=sv)))(S, D) for sv in ("four-point", "normal", "eigh")}
    for sv in ("normal", "eigh"):
        np.testing.assert_array_equal(np.asarray(out["four-point"].status), np.asarray(out[sv].status))
    st = np.asarray(out["four-point"].status)
    assert np.all(st[:200] == HomographyStatus.OK)
    assert list(st[200:]) == [HomographyStatus.TOO_FEW_POINTS, HomographyStatus.ILL_CONDITIONED, HomographyStatus.COLLINEAR,
                              HomographyStatus.NAN_INPUT]
    np.testing.assert_allclose(np.asarray(out["four-point"].conditioning), np.asarray(out["normal"].conditioning), rtol=1e-10, atol=1e-14)
    Hs = {k: np.asarray(v.H) * np.sign(np.asarray(v.H)[:, 2:, 2:]) for k, v in out.items()}
    np.testing.assert_allclose(Hs["four-point"][:200], Hs["normal"][:200], atol=1e-9)
    np.testing.assert_allclose(Hs["four-point"][:200], Hs["eigh"][:200], atol=1e-9)
    # finite gradients through the closed form, on good and degenerate sets alike
    g = jax.jit(jax.grad(lambda d: jnp.sum(jax.vmap(lambda s, d: estimate_homography(s, d, solver="four-point").H)(S[198:202], d) ** 2)))(D[198:202])
    assert np.all(np.isfinite(np.asarray(g[:3])))
    with pytest.raises(ValueError, match="exactly 4"):
        estimate_homography(jnp.ones((5, 2)), jnp.ones((5, 2)), solver="four-point")
    # which solver each style picks: its traced program is the explicit solver's (and not the other one's)
    s4, d4 = jnp.asarray(srcs[0], jnp.float32), jnp.asarray(dsts[0], jnp.float32)
    s8, d8 = jnp.concatenate([s4, s4 + 7.0]), jnp.concatenate([d4, d4 + 7.0])

    def program(a, b, solver=None):
        return str(jax.make_jaxpr(lambda a, b: estimate_homography(a, b, solver=solver).H)(a, b))

    for style_name, four, more in (("fused", "four-point", "normal"), ("fused-dlt", "normal", "normal")):
        with kernel_style(style_name):
            assert program(s4, d4) == program(s4, d4, four)
            assert program(s4, d4) != program(s4, d4, "normal" if four == "four-point" else "four-point")
            assert program(s8, d8) == program(s8, d8, more)


def test_kernel_style_setting():
    with kernel_style("auto"):
        assert active_kernels() == ("library" if jax.default_backend() == "cpu" else "fused")
    with pytest.raises(ValueError, match="kernel style"):
        with kernel_style("fast"):
            pass


def test_the_solve_barrier_is_opt_in_and_changes_no_arithmetic():
    """"fused-barrier" is "fused" with the Cholesky solves' results behind an optimization barrier: the barrier
    is in its program only, and the homography (two Gauss-Newton steps, three solves) is bit for bit the same."""
    rng = np.random.default_rng(3)
    src = jnp.asarray(rng.uniform(-1, 1, (8, 2)), jnp.float32)
    dst = jnp.asarray(np.asarray(src) * 1.1 + 0.05 + rng.normal(0, 1e-3, (8, 2)), jnp.float32)
    out = {}
    for s in ("fused", "fused-barrier"):
        with kernel_style(s):
            assert active_kernels() == s
            fn = jax.jit(lambda a, b: estimate_homography(a, b).H)
            out[s] = (np.asarray(fn(src, dst)), "optimization_barrier" in str(jax.make_jaxpr(fn)(src, dst)))
    assert out["fused"][1] is False and out["fused-barrier"][1] is True
    np.testing.assert_array_equal(out["fused"][0], out["fused-barrier"][0])


def test_vision_over_a_push_agrees_across_kernel_styles():
    """The vision front-end with the GPU's kernels (run here on the CPU) against the CPU's, frame by frame.

    The object moves and turns through the default camera's view for 40 frames, with pixel noise; the fused
    rectifier accumulates.  The vision is the only part of the loop that the kernel style changes (``_linalg``
    is used nowhere else), so equal states mean equal rollouts; with "fused" as the CPU default too,
    ``pushvs reproduce-paper`` gave the same 42.2 / 41.0 / 41.6 s as with "library".
    """
    from pushvs_jax.sim.camera import add_pixel_noise, project
    from pushvs_jax.sim.scene import object_features_world
    from pushvs_jax.study.config import load_config
    from pushvs_jax.study.experiment import params_from_config
    from pushvs_jax.vision import RectifierMode, initial_rectifier_state, observe

    cfg = load_config(None, ["run.dtype=float64"])
    p = jax.tree.map(lambda x: x[0], params_from_config(cfg))
    t = jnp.linspace(0.0, 1.0, 40)
    poses = jnp.stack([4.0 * (1 - t), -6.0 * (1 - t), jnp.deg2rad(-50.0) * (1 - t) ** 2], axis=1)
    keys = jax.random.split(jax.random.PRNGKey(3), 41)

    def see(pose, key):
        px, _ = project(p.camera, object_features_world(pose, p.box, "corners"))
        return add_pixel_noise(key, px, 0.3)

    def run():
        target = see(jnp.zeros(3), keys[0])

        def frame(rect, x):
            out = observe(target, see(*x), rect, RectifierMode.FUSED, 0.2)
            return out.rectifier, jnp.stack([out.state.rho_bar, out.state.alpha_bar, out.state.phi_bar, out.status])

        return jax.lax.scan(frame, initial_rectifier_state(jnp.float64), (poses, keys[1:]))[1]

    out = {}
    for s_ in ("fused", "library"):
        with kernel_style(s_):
            out[s_] = np.asarray(jax.jit(run)())
    a, b = out["fused"], out["library"]
    np.testing.assert_array_equal(a[:, 3], b[:, 3])
    assert np.all(a[5:, 3] == 0)  # a similarity rectifier after the first turning frames: a real comparison
    np.testing.assert_allclose(a[:, :3], b[:, :3], rtol=1e-8, atol=1e-10)
