"""Robust homographies (estimate_homography_robust) and the simulated detector's failures (corrupt_features).

A square grid of 8 or 16 points seen under a strongly projective H, 0.5 px Gaussian noise and a few false
matches 20-50 px off: the deterministic hypotheses (RANSAC without run-time randomness) recover H and flag
exactly the false matches, where the plain weighted DLT is off by more than 5 px.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from pushvs_jax.sim.camera import corrupt_features
from pushvs_jax.vision import (
    HomographyStatus,
    estimate_homography,
    estimate_homography_robust,
    normalise_points,
    normaliser,
    normalize_homography,
)

# Strongly projective: across the 480 px grid the third row changes by a factor of about 2.
H_TRUE = np.array([[0.9, -0.25, 60.0], [0.15, 0.8, 40.0], [8e-4, 1.2e-3, 1.0]])

_plain = jax.jit(estimate_homography, static_argnames=("refine",))
_robust = jax.jit(estimate_homography_robust, static_argnames=("method", "loss", "hypotheses", "iterations", "refine"))


# Compiling is most of this file's time: always pass weights and a non-weak scale, so calls share programs.
def plain(src, dst, w=None, **kw):
    return _plain(src, dst, np.ones(len(src), np.asarray(src).dtype) if w is None else w, **kw)


def robust(src, dst, w=None, *, scale=1.0, **kw):
    dtype = np.asarray(src).dtype
    w = np.ones(len(src), dtype) if w is None else w
    return _robust(src, dst, w, scale=np.asarray(scale, dtype), **kw)


def apply(H, p):
    ph = np.c_[p, np.ones(len(p))] @ np.asarray(H, float).T
    return ph[:, :2] / ph[:, 2:]


def grid(n):
    """A square 480 px grid of 8 (4 x 2) or 16 (4 x 4) points in the target image."""
    cols, rows = (4, 2) if n == 8 else (4, 4)
    g = np.array([[i, j] for j in range(rows) for i in range(cols)], float)
    return 80.0 + g * (480.0 / 3)


def scene(n, n_out, seed):
    """(src, dst, inlier mask): 0.5 px noise on every point, n_out of them displaced by 20-50 px."""
    rng = np.random.default_rng(seed)
    src = grid(n)
    dst = apply(H_TRUE, src) + rng.normal(0.0, 0.5, (n, 2))
    rows = np.arange(n) // 4
    while True:
        # Leave two inliers on every row of 4: four collinear points and one more do not fix H.
        out = rng.choice(n, n_out, replace=False)
        if all(np.sum(rows[np.setdiff1d(np.arange(n), out)] == r) >= 2 for r in range(n // 4)):
            break
    angle = rng.uniform(0, 2 * np.pi, n_out)
    radius = rng.uniform(20, 50, n_out)
    dst[out] += np.c_[radius * np.cos(angle), radius * np.sin(angle)]
    inl = np.ones(n, bool)
    inl[out] = False
    return src, dst, inl


def truth_error(H, src, inl):
    """Largest distance [px] between H and the true H's images of the true inliers."""
    return float(np.max(np.linalg.norm(apply(H, src) - apply(H_TRUE, src), axis=1)[inl]))


def h_diff(A, B):
    return float(
        np.max(np.abs(np.asarray(normalize_homography(jnp.asarray(A))) - np.asarray(normalize_homography(jnp.asarray(B)))))
    )


@pytest.mark.parametrize(("n", "n_out"), [(8, 1), (8, 2), (8, 3), (16, 1), (16, 3)])
def test_hypotheses_recover_h_and_flag_the_false_matches(n, n_out):
    # C(8, 4) = 70 and C(16, 4) = 1820 subsets, of which the default 32 are tried.  Measured (seeds 0-2):
    # robust 0.36-0.83 px on the true inliers, plain 5.1-30 px.
    for seed in range(3):
        src, dst, inl = scene(n, n_out, seed)
        r = robust(src, dst, method="hypotheses")
        e_rob = truth_error(r.result.H, src, inl)
        e_plain = truth_error(plain(src, dst).H, src, inl)
        assert int(r.result.status) == HomographyStatus.OK
        assert np.array_equal(np.asarray(r.inliers), inl), (seed, np.asarray(r.inliers), inl)
        assert int(r.n_inliers) == n - n_out
        assert np.all(np.asarray(r.weights)[~inl] == 0) and np.all(np.asarray(r.weights)[inl] > 0)
        assert e_rob < 1.5, (seed, e_rob)
        assert e_plain > 5.0, (seed, e_plain)


@pytest.mark.parametrize(("n", "n_out"), [(8, 2), (16, 3)])
def test_hypotheses_agree_with_opencv_ransac(n, n_out):
    """The second opinion: OpenCV's RANSAC (cv2.findHomography, same 3 px threshold) on the same scenes flags
    the same false matches, and the two fits map the true inliers to within a pixel of each other."""
    cv2 = pytest.importorskip("cv2")
    cv2.setRNGSeed(0)
    for seed in range(3):
        src, dst, inl = scene(n, n_out, seed)
        r = robust(src, dst, method="hypotheses", inlier_px=3.0)
        H_cv, mask = cv2.findHomography(src.astype(np.float64), dst.astype(np.float64), cv2.RANSAC, 3.0)
        assert H_cv is not None, seed
        cv_inl = mask.ravel().astype(bool)
        assert np.array_equal(cv_inl, inl), (seed, cv_inl, inl)
        assert np.array_equal(np.asarray(r.inliers), cv_inl), (seed, np.asarray(r.inliers), cv_inl)
        gap = np.max(np.linalg.norm(apply(r.result.H, src) - apply(H_cv, src), axis=1)[inl])
        assert gap < 1.0, (seed, gap)


def test_the_subsets_are_fixed_at_trace_time():
    from pushvs_jax.vision.homography import _subsets

    assert _subsets(4, 32).tolist() == [[0, 1, 2, 3]]
    assert len(_subsets(6, 32)) == 15  # C(6, 4) = 15 <= 32: every subset
    a = _subsets(16, 32)
    assert a.shape == (32, 4) and len({tuple(r) for r in a}) == 32 and np.all(np.diff(a, axis=1) > 0)
    _subsets.cache_clear()
    assert np.array_equal(_subsets(16, 32), a)  # seed 0: the same subsets in every process


def test_irls_cauchy_alone_improves_on_plain_for_one_outlier_among_16():
    # Measured: IRLS-Cauchy 0.54-0.57 px, plain 8.0-11.1 px.
    for seed in range(3):
        src, dst, inl = scene(16, 1, seed)
        r = robust(src, dst, method="irls", loss="cauchy")
        e_irls = truth_error(r.result.H, src, inl)
        e_plain = truth_error(plain(src, dst).H, src, inl)
        assert e_irls < 1.5 and e_plain > 5.0, (seed, e_irls, e_plain)
        assert np.array_equal(np.asarray(r.inliers), inl)


def test_normalised_coordinates_with_scale_match_pixels():
    """The pipeline's normalised coordinates with scale = pixels per unit give the pixel answer."""
    src, dst, inl = scene(16, 3, 1)
    nrm = normaliser(jnp.asarray(src))
    tq, cq = normalise_points(nrm, jnp.asarray(src)), normalise_points(nrm, jnp.asarray(dst))
    r_px = robust(src, dst, method="hypotheses")
    r_q = robust(tq, cq, method="hypotheses", scale=nrm.scale)
    assert np.array_equal(np.asarray(r_q.inliers), inl)
    # back to pixels: H_px ~ N^-1 H_q N
    s, (cu, cv) = float(nrm.scale), np.asarray(nrm.center)
    N = np.array([[1 / s, 0, -cu / s], [0, -1 / s, cv / s], [0, 0, 1]])
    H_back = np.linalg.inv(N) @ np.asarray(r_q.result.H) @ N
    assert h_diff(H_back, r_px.result.H) < 1e-9
    # a wrong scale (1 px per unit: the 3 px radius becomes ~1e3 px) keeps every point
    assert int(robust(tq, cq, method="hypotheses").n_inliers) == 16


@pytest.mark.parametrize("method", ["irls", "hypotheses"])
def test_four_points_have_no_redundancy_robust_is_plain(method):
    rng = np.random.default_rng(3)
    src = grid(16)[[0, 3, 12, 15]]
    dst = apply(H_TRUE, src) + rng.normal(0.0, 0.5, (4, 2))
    dst[0] += 30.0  # not detectable with 4 points
    r = robust(src, dst, method=method)
    assert int(r.result.status) == HomographyStatus.OK and bool(np.all(r.inliers))
    assert h_diff(r.result.H, plain(src, dst).H) < 1e-12


@pytest.mark.parametrize(("method", "loss"), [("irls", "huber"), ("irls", "cauchy"), ("hypotheses", "huber")])
def test_without_outliers_robust_is_plain(method, loss):
    src = grid(16)
    dst = apply(H_TRUE, src)  # noise-free, float64
    r = robust(src, dst, method=method, loss=loss)
    assert bool(np.all(r.inliers)) and int(r.n_inliers) == 16
    assert h_diff(r.result.H, plain(src, dst).H) < 1e-5
    assert h_diff(r.result.H, H_TRUE) < 1e-9


@pytest.mark.parametrize("method", ["irls", "hypotheses"])
def test_zero_weight_points_are_never_inliers(method):
    src, dst, inl = scene(16, 2, 4)
    w = np.ones(16)
    dropped = np.array([1, 6, 9, 14])
    w[dropped] = 0.0
    w[~inl] = 0.0  # the false matches dropped too: every positive-weight point is an inlier
    r = robust(src, dst, w, method=method)
    assert not np.any(np.asarray(r.inliers)[w == 0]) and np.all(np.asarray(r.weights)[w == 0] == 0)
    assert np.array_equal(np.asarray(r.inliers), w > 0)
    assert truth_error(r.result.H, src, inl) < 1.5
    # one false match kept, plus the zero weights: it is flagged, the dropped points stay out
    w2 = np.ones(16)
    w2[dropped] = 0.0
    r2 = robust(src, dst, w2, method="hypotheses")
    assert np.array_equal(np.asarray(r2.inliers), inl & (w2 > 0))


@pytest.mark.parametrize("method", ["irls", "hypotheses"])
def test_three_points_are_too_few(method):
    src, dst, _ = scene(16, 0, 5)
    w = np.zeros(16)
    w[[0, 5, 10]] = 1.0
    r = robust(src, dst, w, method=method)
    assert int(r.result.status) == HomographyStatus.TOO_FEW_POINTS
    assert int(r.n_inliers) <= 3
    assert np.all(np.isfinite(np.asarray(r.result.H))) and np.all(np.isfinite(np.asarray(r.weights)))
    # a non-finite used point: NAN_INPUT, finite values
    dst_nan = dst.copy()
    dst_nan[2] = np.nan
    r = robust(src, dst_nan, method=method)
    assert int(r.result.status) == HomographyStatus.NAN_INPUT
    assert np.all(np.isfinite(np.asarray(r.result.H))) and not bool(r.inliers[2])


@pytest.mark.parametrize("method", ["irls", "hypotheses"])
def test_jit_vmap_matches_unbatched_and_grad_is_finite(method):
    scenes = [scene(16, k % 3, 10 + k) for k in range(4)]
    src = np.stack([s[0] for s in scenes])
    dst = np.stack([s[1] for s in scenes])
    w = np.ones((4, 16))

    def origin_image(d, s, wk):  # a scale-free scalar of H: the image of the origin (u)
        r = estimate_homography_robust(s, d, wk, method=method)
        return r.result.H[0, 2] / r.result.H[2, 2], r

    # One compile for both: the batched values and the gradients w.r.t. dst.
    (_, rb), g = jax.jit(jax.vmap(jax.value_and_grad(origin_image, has_aux=True)))(dst, src, w)
    g = np.asarray(g)
    for k in range(4):
        r1 = robust(src[k], dst[k], method=method)
        assert h_diff(rb.result.H[k], r1.result.H) < 1e-12
        assert np.array_equal(np.asarray(rb.inliers[k]), np.asarray(r1.inliers))
        assert np.allclose(np.asarray(rb.weights[k]), np.asarray(r1.weights), rtol=0, atol=1e-12)
        assert int(rb.result.status[k]) == int(r1.result.status) == HomographyStatus.OK
        assert np.all(np.isfinite(g[k])) and np.any(g[k] != 0)
        if method == "hypotheses":  # the false matches never enter a fit: they cannot move it
            assert np.all(g[k][~scenes[k][2]] == 0)


def test_float32_stays_float32():
    src, dst, inl = scene(16, 3, 0)
    r = robust(src.astype(np.float32), dst.astype(np.float32), method="hypotheses")
    assert r.result.H.dtype == jnp.float32 and r.weights.dtype == jnp.float32
    assert np.array_equal(np.asarray(r.inliers), inl)
    assert truth_error(r.result.H, src, inl) < 1.5


def test_unknown_options_are_refused():
    src = grid(8)
    with pytest.raises(ValueError, match="method"):
        estimate_homography_robust(src, src, method="ransac")
    with pytest.raises(ValueError, match="loss"):
        estimate_homography_robust(src, src, loss="l1")


# ---------------------------------------------------------------- corrupt_features


def test_corrupt_features_with_zero_probabilities_changes_nothing():
    key = jax.random.key(7)
    pixels = jax.random.uniform(jax.random.key(1), (50, 2), jnp.float64, 0, 640)
    visible = jnp.arange(50) % 7 != 0

    @jax.jit
    def f(d, o, r):  # traced probabilities, as in a sweep
        return corrupt_features(key, pixels, visible, d, o, r)

    px, w = f(0.0, 0.0, 40.0)
    assert np.array_equal(np.asarray(px).view(np.uint64), np.asarray(pixels).view(np.uint64))
    assert np.array_equal(np.asarray(w), np.asarray(visible).astype(np.float64))
    assert w.dtype == pixels.dtype


def test_corrupt_features_rates_and_offsets():
    n, p_drop, p_out, radius = 20_000, 0.2, 0.1, 35.0
    pixels = jnp.zeros((n, 2), jnp.float32) + 300.0
    visible = jnp.ones((n,), bool).at[:1000].set(False)
    px, w = jax.jit(corrupt_features)(jax.random.key(3), pixels, visible, p_drop, p_out, radius)
    assert px.dtype == jnp.float32 and w.dtype == jnp.float32
    px, w = np.asarray(px, np.float64), np.asarray(w)
    assert np.all(np.isfinite(px))
    off = np.linalg.norm(px - 300.0, axis=1)
    moved = off > 0

    # dropout: over the visible features (invisible ones always weigh 0)
    assert np.all(w[:1000] == 0)
    m = n - 1000
    drop_rate = np.mean(w[1000:] == 0)
    assert abs(drop_rate - p_drop) < 3 * np.sqrt(p_drop * (1 - p_drop) / m), drop_rate
    # every feature, visible or not, is dropped with p_drop: dropped ones never move
    kept = w > 0
    assert not np.any(moved[1000:][~kept[1000:]])
    # outliers among the kept features
    out_rate = np.mean(moved[kept])
    k = int(np.sum(kept))
    assert abs(out_rate - p_out) < 3 * np.sqrt(p_out * (1 - p_out) / k), out_rate
    # offsets within the disc, uniform in it: a quarter of them within half the radius
    assert np.all(off <= radius * (1 + 1e-6))
    q = np.mean(off[moved] < radius / 2)
    nm = int(np.sum(moved))
    assert abs(q - 0.25) < 3 * np.sqrt(0.25 * 0.75 / nm), q
    print(f"dropout {drop_rate:.4f} (asked {p_drop}), outliers {out_rate:.4f} (asked {p_out}), inner quarter {q:.3f}")


def test_corrupt_features_vmaps_over_probabilities():
    pixels = jnp.full((2000, 2), 100.0)
    visible = jnp.ones((2000,), bool)
    d = jnp.array([0.0, 0.5, 1.0])
    _, w = jax.vmap(lambda p: corrupt_features(jax.random.key(0), pixels, visible, p, 0.0, 10.0))(d)
    rates = 1 - np.asarray(w).mean(axis=1)
    assert rates[0] == 0 and rates[2] == 1 and abs(rates[1] - 0.5) < 3 * np.sqrt(0.25 / 2000)
