"""Homography estimation by the normalised DLT (Hartley), eq. (1)-(2), refined by Gauss-Newton
(or, for exactly four points, the exact solution in closed form).

``estimate_homography(src, dst)`` returns H with dst ~ H @ src (any scale) and
a status code.  It is a pure JAX function of one unbatched sample: no host
callbacks, no SVD (the normal equations of the DLT in the gauge h33 = 1, an
8x8 Cholesky solve unrolled into elementwise operations, or the 9x9 normal
matrix's smallest eigenvector by ``eigh``: ``solver``), so it can sit
inside a compiled rollout and be vmapped.

Degenerate inputs are flagged, never turned silently into NaN: the estimate
is then computed on a harmless stand-in problem (the double-``where`` trick)
so that values *and gradients* stay finite, and ``status`` says what went
wrong.

``estimate_homography_robust`` re-weights it against false matches: iteratively
reweighted least squares (Huber or Cauchy), optionally started from the best of
a fixed set of minimal 4-point hypotheses (RANSAC without run-time randomness),
every hypothesis solved at once under vmap.
"""

from __future__ import annotations

import enum
import functools
import itertools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._checks import check_points
from ._linalg import cholesky_solve, homogeneous, matmul, safe_div, safe_sqrt
from .kernels import four_point, fused, traced_once


class HomographyStatus(enum.IntEnum):
    """Why an estimate can or cannot be trusted (stored as int32 in results)."""

    OK = 0
    NAN_INPUT = 1  # a NaN or inf among the points or weights that are used
    TOO_FEW_POINTS = 2  # fewer than 4 distinct points with positive weight
    COLLINEAR = 3  # the used points of src or dst lie on one line
    ILL_CONDITIONED = 4  # the DLT null space is not one-dimensional


class HomographyResult(NamedTuple):
    """H (3, 3), any scale; ``status`` a HomographyStatus; ``conditioning``.

    ``conditioning`` measures how far the normalised DLT is from a
    non-unique solution (``estimate_homography``'s ``solver`` says how it is
    computed): 0 means the solution is not unique, values near 1e-2 or above
    are well posed.
    """

    H: jax.Array
    status: jax.Array
    conditioning: jax.Array


# A unit square mapped to itself: the stand-in problem for degenerate input.
# a numpy constant: a jnp one would start JAX's backend when the package is imported
_SAFE = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])


def _hartley(p, w):
    """Similarity T with T p centred on the weighted centroid, mean distance sqrt(2)."""
    wsum = jnp.sum(w)
    c = jnp.sum(p * w[:, None], axis=0) / wsum
    d = jnp.sqrt(jnp.sum((p - c) ** 2, axis=1))
    mean_d = jnp.sum(d * w) / wsum
    s = jnp.sqrt(2.0).astype(p.dtype) / mean_d
    z = jnp.zeros((), p.dtype)
    one = jnp.ones((), p.dtype)
    T = jnp.array([[s, z, -s * c[0]], [z, s, -s * c[1]], [z, z, one]])
    return T


def _distinct_count(p, w, tol):
    """Number of points with positive weight not within tol of an earlier such point."""
    n = p.shape[0]
    d2 = jnp.sum((p[:, None, :] - p[None, :, :]) ** 2, axis=-1)
    used = w > 0
    earlier = jnp.tril(jnp.ones((n, n), bool), k=-1)
    dup = jnp.any(earlier & (d2 <= tol**2) & used[None, :], axis=1)
    return jnp.sum(used & ~dup)


def _line_spread(p, w):
    """Smaller over larger eigenvalue of the weighted 2x2 covariance (0: collinear)."""
    wsum = jnp.sum(w)
    c = jnp.sum(p * w[:, None], axis=0) / wsum
    q = p - c
    cxx = jnp.sum(w * q[:, 0] ** 2) / wsum
    cyy = jnp.sum(w * q[:, 1] ** 2) / wsum
    cxy = jnp.sum(w * q[:, 0] * q[:, 1]) / wsum
    tr = cxx + cyy
    det = cxx * cyy - cxy**2
    disc = jnp.sqrt(jnp.maximum(tr**2 / 4 - det, 0.0))
    lmax = tr / 2 + disc
    lmin = jnp.maximum(tr / 2 - disc, 0.0)
    return safe_div(lmin, lmax, jnp.finfo(p.dtype).tiny)


def _refine(h, basis, xs, xd, w, iterations):
    """Gauss-Newton on the transfer error in the (normalised) dst image.

    The DLT minimises an algebraic error; a few Gauss-Newton steps on the
    geometric error (what OpenCV's method 0 refines too) cost 8x8 solves.
    H has no preferred scale: with the "eigh" solver the steps stay in the
    orthogonal complement of h (the other eigenvectors of the normal
    matrix, ``basis``); with "normal" (``basis`` None) in h1..h8, the gauge
    h9 fixed.  With the "fused" kernel style the iterations are unrolled
    (straight-line code, no loop) and the 8x8 solves are unrolled Cholesky
    factorisations; with "library", a scan over ``jnp.linalg.solve``.
    """

    def residual(h):
        Hn = h.reshape(3, 3)
        ph = matmul(xs, Hn.T)
        den = ph[:, 2]
        den = jnp.where(jnp.abs(den) > 1e-12, den, 1e-12)
        r = ph[:, :2] / den[:, None] - xd[:, :2]
        return (r * jnp.sqrt(w)[:, None]).reshape(-1)

    def step(h, _):
        r = residual(h)
        J = jax.jacfwd(residual)(h)
        J = J[:, :8] if basis is None else matmul(J, basis)
        JtJ = matmul(J.T, J)
        if fused():
            d, _ = cholesky_solve(JtJ, -matmul(J.T, r), jitter=1e-12)
        else:
            d = jnp.linalg.solve(JtJ + 1e-12 * jnp.eye(JtJ.shape[0], dtype=JtJ.dtype), -matmul(J.T, r))
        h_new = h + (jnp.concatenate([d, jnp.zeros((1,), d.dtype)]) if basis is None else matmul(basis, d))
        # Keep the step only if it lowers the error (Gauss-Newton can overshoot).
        better = jnp.sum(residual(h_new) ** 2) <= jnp.sum(r**2)
        h_new = jnp.where(better, h_new, h)
        return h_new / jnp.sqrt(jnp.sum(h_new**2)), None

    h, _ = jax.lax.scan(step, h, None, length=iterations, unroll=fused())
    return h


def _square_to_quad(q):
    """The homography that maps the unit square's corners (0,0), (1,0), (1,1), (0,1) to q's four points
    (Heckbert's closed form, times its denominator: no division, so four points with three on a line give
    a singular matrix, never an inf)."""
    (x0, y0), (x1, y1), (x2, y2), (x3, y3) = ((q[i, 0], q[i, 1]) for i in range(4))
    dx1, dx2, dx3 = x1 - x2, x3 - x2, x0 - x1 + x2 - x3
    dy1, dy2, dy3 = y1 - y2, y3 - y2, y0 - y1 + y2 - y3
    den = dx1 * dy2 - dx2 * dy1
    g = dx3 * dy2 - dx2 * dy3
    h = dx1 * dy3 - dx3 * dy1
    return jnp.stack(
        [
            jnp.stack([den * (x1 - x0) + g * x1, den * (x3 - x0) + h * x3, den * x0]),
            jnp.stack([den * (y1 - y0) + g * y1, den * (y3 - y0) + h * y3, den * y0]),
            jnp.stack([g, h, den]),
        ]
    )


def _adjugate3(m):
    """The adjugate of a 3x3 matrix (its inverse times its determinant)."""

    e = [[m[i, j] for j in range(3)] for i in range(3)]  # each entry indexed once

    def c(i, j):  # the cofactor of entry (i, j)
        r = [k for k in range(3) if k != i]
        s = [k for k in range(3) if k != j]
        minor = e[r[0]][s[0]] * e[r[1]][s[1]] - e[r[0]][s[1]] * e[r[1]][s[0]]
        return -minor if (i + j) % 2 else minor

    return jnp.stack([jnp.stack([c(j, i) for j in range(3)]) for i in range(3)])


def _four_point(xs, xd):
    """The exact homography of four correspondences (normalised, homogeneous xs, xd with last coordinate 1),
    xd ~ H xs, as a 9-vector of unit norm with h9 > 0 (the gauge of the "normal" solver): the square-to-quad
    map of xd after the inverse of that of xs.  Elementwise operations only, about 200 of them."""
    Hn = matmul(_square_to_quad(xd[:, :2]), _adjugate3(_square_to_quad(xs[:, :2])))
    h = Hn.reshape(-1)
    h = jnp.where(h[8] < 0, -h, h)
    return h / safe_sqrt(jnp.sum(h * h))


def _dlt(src, dst, w, iterations=2, solver="normal"):
    Ts = _hartley(src, w)
    Td = _hartley(dst, w)
    xs = matmul(homogeneous(src), Ts.T)
    xd = matmul(homogeneous(dst), Td.T)
    x, y, one = xs[:, 0], xs[:, 1], xs[:, 2]
    u, v = xd[:, 0], xd[:, 1]
    z = jnp.zeros_like(x)
    # Two rows per correspondence of the DLT system A h = 0.
    r1 = jnp.stack([z, z, z, -x, -y, -one, v * x, v * y, v], axis=1)
    r2 = jnp.stack([x, y, one, z, z, z, -u * x, -u * y, -u], axis=1)
    sw = jnp.sqrt(w)[:, None]
    A = jnp.concatenate([r1 * sw, r2 * sw], axis=0)
    M = matmul(A.T, A)
    if solver == "eigh":
        evals, evecs = jnp.linalg.eigh(M)
        h = evecs[:, 0]
        basis = evecs[:, 1:]
        cond = safe_div(evals[1], evals[-1], jnp.finfo(src.dtype).tiny)
    else:
        # ("normal" and "four-point") Fix the gauge h9 = 1: in coordinates centred on the points, h9 = 0 would send the centroid of
        # src to infinity, which no view of a plane in front of the camera does.  Then A h = 0 is the
        # least-squares problem M8 h8 = -m9 (M8 = M[:8, :8]), an 8x8 Cholesky solve.
        scale = jnp.trace(M) / 9.0
        M8 = M[:8, :8] / scale
        h8, piv = cholesky_solve(M8, -M[:8, 8] / scale)
        # The smallest squared pivot bounds M8's smallest eigenvalue from above (each is the last pivot of a
        # leading block); it falls to ~0 when the null space of M is not one-dimensional.  Over trace(M) / 9.
        cond = jnp.maximum(jnp.min(piv), 0.0) / 9.0
        basis = None  # steps in h1..h8 (the gauge's coordinates)
        if solver == "four-point":
            # Four points: the DLT's solution interpolates them, and so does the closed form, without the
            # normal equations' squared condition number that the Gauss-Newton steps would correct.  h8 is
            # then unused (XLA drops the solve); the pivots still give ``cond``.
            h = _four_point(xs, xd)
        else:
            h = jnp.concatenate([h8, jnp.ones((1,), h8.dtype)])
            h = h / jnp.sqrt(jnp.sum(h * h))
    if iterations and solver != "four-point":  # the exact solution: nothing for Gauss-Newton to refine
        h = _refine(h, basis, xs, xd, w, iterations)
    Hn = h.reshape(3, 3)
    # Undo the normalisations: H = Td^-1 Hn Ts (Td is a similarity: closed-form inverse).
    s = Td[0, 0]
    Td_inv = jnp.array([[1 / s, 0.0, -Td[0, 2] / s], [0.0, 1 / s, -Td[1, 2] / s], [0.0, 0.0, 1.0]], dtype=src.dtype)
    H = matmul(Td_inv, matmul(Hn, Ts))
    H = H / jnp.sqrt(jnp.sum(H * H))
    return H, cond


def _correspondences(src, dst, weights):
    """(src, dst, weights) checked (shapes, at least 4 points) and as arrays of one floating type (float32 at least)."""
    check_points("src", src, n_min=4)
    check_points("dst", dst, n_min=4)
    if jnp.shape(src) != jnp.shape(dst):
        raise ValueError(f"src and dst must have the same shape, got {jnp.shape(src)} and {jnp.shape(dst)}")
    dtype = jnp.result_type(src, dst, jnp.float32)
    n = jnp.shape(src)[0]
    if weights is not None and jnp.shape(weights) != (n,):
        raise ValueError(f"weights must have shape ({n},), got {jnp.shape(weights)}")
    w = jnp.ones((n,), dtype) if weights is None else jnp.asarray(weights, dtype)
    return jnp.asarray(src, dtype), jnp.asarray(dst, dtype), w


@traced_once
def estimate_homography(src, dst, weights=None, *, rel_tol=None, refine: int = 2, solver: str | None = None) -> HomographyResult:
    """Normalised DLT for N >= 4 correspondences, dst ~ H src (eq. 1).

    Args:
      src: (N, 2) points, e.g. the target image's features (pixels).
      dst: (N, 2) corresponding points, e.g. the current image's features.
      weights: optional (N,) non-negative weights; a zero weight drops a point
        (use the camera's visibility mask here).
      rel_tol: tolerance for the degeneracy tests, relative to the point
        spread (default: 1e-6 in float32, 1e-10 in float64).
      refine: Gauss-Newton iterations on the geometric (transfer) error after
        the DLT (static; 0 gives the plain normalised DLT).
      solver: (static) how the DLT's null vector is found; None: "normal"
        with the "fused" kernel style (``vision.kernels``: the default on a
        GPU; "four-point" there when N == 4 and ``refine`` > 0, except in
        the styles "fused-dlt" and "fused-barrier"), "eigh" with "library"
        (the default on a CPU). "four-point" (N == 4 only): the exact
        homography of the four correspondences in closed form (the
        square-to-quad maps, Heckbert), which the DLT's solution and its
        Gauss-Newton steps approach to rounding; ``refine`` is then moot and
        ``conditioning`` is that of "normal". "normal": the
        gauge h33 = 1 of the normalised problem and an 8x8 Cholesky solve of
        its normal equations, in elementwise operations that fuse into a few
        kernels on a GPU (``conditioning`` is then the smallest
        squared pivot of the 8x8 normal matrix's Cholesky factor over the
        trace of the 9x9 one, an upper bound of its smallest eigenvalue over that trace);
        "eigh": the smallest eigenvector of the 9x9 normal matrix by
        ``jnp.linalg.eigh`` (``conditioning``: the second-smallest over the
        largest eigenvalue).  They agree to rounding on well-posed input.

    Returns:
      HomographyResult(H, status, conditioning). H has unit Frobenius norm and
      no particular sign; it is never divided by h33.

    Example:
      >>> res = estimate_homography(target_px, current_px)
      >>> bool(res.status == HomographyStatus.OK)
    """
    src, dst, w = _correspondences(src, dst, weights)
    dtype, n = src.dtype, src.shape[0]
    if rel_tol is None:
        rel_tol = 1e-6 if dtype == jnp.float32 else 1e-10

    used = w > 0
    finite = jnp.isfinite(src).all(axis=1) & jnp.isfinite(dst).all(axis=1) & jnp.isfinite(w)
    nan_bad = jnp.any(used & ~finite) | jnp.any(~jnp.isfinite(w))
    # Work on cleaned copies so that the checks below never see a NaN.
    w_c = jnp.where(finite & used, w, 0.0)
    src_c = jnp.where(finite[:, None], src, 0.0)
    dst_c = jnp.where(finite[:, None], dst, 0.0)

    wsum = jnp.sum(w_c)
    safe_w = jnp.where(wsum > 0, w_c, 1.0)
    spread = jnp.sqrt(
        jnp.sum(safe_w * jnp.sum((src_c - jnp.sum(src_c * safe_w[:, None], 0) / jnp.sum(safe_w)) ** 2, 1)) / jnp.sum(safe_w)
    )
    tol_s = rel_tol * jnp.maximum(spread, 1.0)
    spread_d = jnp.sqrt(
        jnp.sum(safe_w * jnp.sum((dst_c - jnp.sum(dst_c * safe_w[:, None], 0) / jnp.sum(safe_w)) ** 2, 1)) / jnp.sum(safe_w)
    )
    tol_d = rel_tol * jnp.maximum(spread_d, 1.0)
    n_distinct = jnp.minimum(_distinct_count(src_c, w_c, tol_s), _distinct_count(dst_c, w_c, tol_d))
    few = n_distinct < 4
    col_tol = jnp.asarray(1e-6 if dtype == jnp.float32 else 1e-12, dtype)
    collinear = (_line_spread(src_c, safe_w) < col_tol) | (_line_spread(dst_c, safe_w) < col_tol)

    bad_input = nan_bad | few | collinear
    # Stand-in problem keeps values and gradients finite on degenerate input.
    pad = n - 4
    safe = jnp.asarray(_SAFE, dtype)
    safe_src = jnp.concatenate([safe, jnp.zeros((pad, 2), dtype)]) if pad else safe
    safe_wts = jnp.concatenate([jnp.ones((4,), dtype), jnp.zeros((pad,), dtype)]) if pad else jnp.ones((4,), dtype)
    src_u = jnp.where(bad_input, safe_src, src_c)
    dst_u = jnp.where(bad_input, safe_src, dst_c)
    w_u = jnp.where(bad_input, safe_wts, w_c)
    if solver is None:
        solver = ("four-point" if n == 4 and refine > 0 and four_point() else "normal") if fused() else "eigh"
    if solver not in ("normal", "eigh", "four-point"):
        raise ValueError(f"unknown solver {solver!r}; choose 'normal', 'eigh' or 'four-point'")
    if solver == "four-point" and n != 4:
        raise ValueError(f"the 'four-point' solver takes exactly 4 correspondences, got {n}")
    H, cond = _dlt(src_u, dst_u, w_u, refine, solver)
    ill = (~bad_input) & (cond < jnp.asarray(1e-7 if dtype == jnp.float32 else 1e-14, dtype))

    status = jnp.where(
        nan_bad,
        HomographyStatus.NAN_INPUT,
        jnp.where(
            few,
            HomographyStatus.TOO_FEW_POINTS,
            jnp.where(
                collinear, HomographyStatus.COLLINEAR, jnp.where(ill, HomographyStatus.ILL_CONDITIONED, HomographyStatus.OK)
            ),
        ),
    ).astype(jnp.int32)
    H = jnp.where(bad_input, jnp.eye(3, dtype=dtype) / jnp.sqrt(3.0).astype(dtype), H)
    cond = jnp.where(bad_input, 0.0, cond)
    return HomographyResult(H=H, status=status, conditioning=cond)


def normalize_homography(H):
    """Scale H to unit Frobenius norm with a positive largest-magnitude entry.

    Only for comparing estimates (tests, reports); the pipeline never needs it.
    """
    H = H / jnp.sqrt(jnp.sum(H * H))
    i = jnp.argmax(jnp.abs(H))
    return H * jnp.sign(H.reshape(-1)[i])


def reprojection_error(H, src, dst):
    """Per-point distance between H src (dehomogenised) and dst."""
    ph = matmul(homogeneous(src), H.T)
    proj = ph[:, :2] / ph[:, 2:3]
    return jnp.sqrt(jnp.sum((proj - dst) ** 2, axis=1))


# ---------------------------------------------------------------- robust estimation
# Outliers (false matches) and dropped features: the weighted DLT above minimises a squared error, so one
# false match 30 px away pulls every point of the fit.  ``estimate_homography_robust`` re-weights it.

_ROBUST_METHODS = ("irls", "hypotheses")
_ROBUST_LOSSES = ("huber", "cauchy")
# The loss's scale c = inlier_px / _TUNING: with inlier_px = 3 px (six sigma of 0.5 px noise) c = 1.2 px,
# 2.4 sigma: Cauchy's usual 95%-efficiency tuning (2.385 sigma); Huber's (1.345 sigma) would be c = 0.67 px.
_TUNING = 2.5
# A projection counts as finite when |w| > _DEN_REL (|x| + |y| + |w|) for its homogeneous (x, y, w).
_DEN_REL = 1e-6


class RobustHomography(NamedTuple):
    """The robust fit: ``result`` (H, status, conditioning of the final fit) and the points it kept.

    ``inliers`` (N,) bool: the points the final fit kept (never a zero-weight input point);
    ``weights`` (N,): the final fit's weights (input weight times the robust weight; 0 for rejected or
    unused points); ``n_inliers`` int32: how many points it kept.
    """

    result: HomographyResult
    inliers: jax.Array
    weights: jax.Array
    n_inliers: jax.Array


def _transfer_sq(H, src, dst):
    """Squared transfer distances |H src - dst|^2, (N,); a huge finite value where H sends a point to infinity."""
    ph = matmul(homogeneous(src), H.T)
    den = ph[:, 2]
    ok = jnp.abs(den) > _DEN_REL * (jnp.abs(ph[:, 0]) + jnp.abs(ph[:, 1]) + jnp.abs(den))
    den = jnp.where(ok, den, 1.0)  # double where: finite values and gradients
    r2 = jnp.sum((ph[:, :2] / den[:, None] - dst) ** 2, axis=1)
    return jnp.where(ok, r2, _huge(src.dtype))


def _huge(dtype):
    """A squared distance that no real point reaches, whose square root and square ratio stay finite."""
    return jnp.asarray(np.sqrt(np.finfo(dtype).max), dtype)


def _psi(r2, c, loss):
    """The robust weight of a squared residual r2 (the loss's scale c, same units)."""
    if loss == "huber":
        return c / jnp.maximum(safe_sqrt(r2), c)  # min(1, c / |r|) with a finite gradient at r = 0
    return 1.0 / (1.0 + r2 / c**2)  # cauchy


@functools.lru_cache(maxsize=64)
def _subsets(n: int, count: int) -> np.ndarray:
    """(K, 4) point indices of the minimal subsets, fixed at trace time: every subset if C(n, 4) <= count,
    else ``count`` distinct subsets drawn by numpy's generator with seed 0."""
    if math.comb(n, 4) <= count:
        out = np.array(list(itertools.combinations(range(n), 4)), np.int32)
    else:
        rng = np.random.default_rng(0)
        seen: set[tuple[int, ...]] = set()
        while len(seen) < count:
            seen.add(tuple(sorted(int(i) for i in rng.choice(n, 4, replace=False))))
        out = np.array(sorted(seen), np.int32)
    out.setflags(write=False)
    return out


def _best_hypothesis(src, dst, w, t2, count, solver):
    """The inlier set (N,) bool of the best minimal-subset hypothesis, and whether any hypothesis was usable.

    Every subset is solved (vmapped 4-point DLTs, no refinement); one with a zero-weight point or a
    degenerate fit scores -1.  Score: the number of positive-weight points whose squared transfer error
    (in the units of ``t2``) is below t2; ties go to the smaller sum of truncated squared errors (MSAC).
    """
    idx = _subsets(src.shape[0], count)
    s4, d4, w4 = src[idx], dst[idx], w[idx]
    hyp = jax.vmap(lambda s, d, m: estimate_homography(s, d, m, refine=0, solver=solver))(s4, d4, (w4 > 0).astype(src.dtype))
    valid = jnp.all(w4 > 0, axis=1) & (hyp.status == HomographyStatus.OK)
    r2 = jax.vmap(_transfer_sq, in_axes=(0, None, None))(hyp.H, src, dst)  # (K, N)
    used = w > 0
    inl = (r2 < t2) & used[None, :]
    score = jnp.where(valid, jnp.sum(inl, axis=1), -1)
    trunc = jnp.sum(jnp.where(used[None, :], jnp.minimum(r2, t2), 0.0), axis=1)
    best = jnp.max(score)
    b = jnp.argmin(jnp.where(score == best, trunc, jnp.inf))
    return inl[b], best >= 4


def estimate_homography_robust(
    src,
    dst,
    weights=None,
    *,
    method: str = "irls",
    loss: str = "huber",
    inlier_px=3.0,
    scale=1.0,
    hypotheses: int = 32,
    iterations: int = 3,
    refine: int = 2,
    solver: str | None = None,
) -> RobustHomography:
    """A homography dst ~ H src that survives false matches: ``estimate_homography`` re-weighted.

    The transfer residuals r_i = |H src_i - dst_i| are measured in pixels: ``scale`` is the number of
    pixels per unit of the input coordinates (1.0 for pixel inputs; ``Normaliser.scale`` for the
    pipeline's normalised coordinates), so ``inlier_px`` keeps its meaning either way.

    * ``method="irls"``: start from the plain weighted fit ``estimate_homography(src, dst, weights)``.
    * ``method="hypotheses"``: deterministic RANSAC.  Minimal 4-point subsets, fixed at trace time
      (every one when C(N, 4) <= ``hypotheses``, else ``hypotheses`` distinct subsets from numpy's
      generator with seed 0), are each solved by a 4-point DLT (vmapped: fixed shapes, no host loop) and
      scored by how many points they transfer within ``inlier_px`` (ties: the smaller summed truncated
      squared error, MSAC).  A subset holding a zero-weight point or giving a degenerate fit scores
      lowest; if none is usable the start is the plain fit, as for "irls".  The start is the weighted
      fit on the best subset's inliers.  No randomness at run time: the same input gives the same
      answer, batched or not, on any device.

    Then ``iterations`` rounds of iteratively reweighted least squares: each refits with weights
    ``weights_i * psi(r_i / c)`` from the previous fit's residuals, c = inlier_px / 2.5, psi = min(1, c/|r|)
    (``loss="huber"``) or 1 / (1 + (r/c)^2) (``"cauchy"``), and drops every point with r_i >= inlier_px:
    in the last round only with "irls" (whose start may be far off), in every round with "hypotheses"
    (whose start is already clean: a soft round would let the false matches pull again, with Huber each
    by a constant force c).  ``inliers`` are the points the final fit kept; fewer than 4 gives
    ``HomographyStatus.TOO_FEW_POINTS`` (and the stand-in H of a degenerate fit).  ``iterations=0``
    returns the start fit.

    With N = 4 there is no redundancy: any four points in general position are fitted exactly, no
    outlier can be seen, and the result is the plain fit's (to rounding).  Zero-weight points are never
    inliers.  A non-finite used point gives NAN_INPUT, as in ``estimate_homography`` (the fit itself runs
    on the other points, so values stay finite).

    Pure and unbatched like ``estimate_homography``: jit- and vmap-able, any float dtype, finite values
    and gradients (w.r.t. the points) on well-posed input.  ``method``, ``loss``, ``hypotheses``,
    ``iterations``, ``refine`` and ``solver`` are static; ``inlier_px`` and ``scale`` may be traced.
    Cost: one 4-point DLT per hypothesis plus ``iterations + 1`` weighted fits.

    Args:
      src, dst: (N, 2) corresponding points, N >= 4.
      weights: optional (N,) non-negative weights (0 drops a point).
      method: "irls" or "hypotheses".
      loss: "huber" or "cauchy".
      inlier_px: the inlier radius [px].
      scale: pixels per unit of src and dst.
      hypotheses: the most minimal subsets tried (method "hypotheses").
      iterations: reweighting rounds.
      refine, solver: passed to every weighted fit (the hypotheses' 4-point fits use refine=0).

    Returns:
      RobustHomography(result, inliers, weights, n_inliers).
    """
    if method not in _ROBUST_METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {_ROBUST_METHODS}")
    if loss not in _ROBUST_LOSSES:
        raise ValueError(f"unknown loss {loss!r}; choose one of {_ROBUST_LOSSES}")
    if hypotheses < 1 or iterations < 0:
        raise ValueError(f"need hypotheses >= 1 and iterations >= 0, got {hypotheses} and {iterations}")
    src, dst, w = _correspondences(src, dst, weights)
    dtype = src.dtype

    finite = jnp.isfinite(src).all(axis=1) & jnp.isfinite(dst).all(axis=1) & jnp.isfinite(w)
    nan_bad = jnp.any((w > 0) & ~finite) | jnp.any(~jnp.isfinite(w))
    w = jnp.where(finite & (w > 0), w, 0.0)
    src = jnp.where(finite[:, None], src, 0.0)
    dst = jnp.where(finite[:, None], dst, 0.0)
    scale2 = jnp.asarray(scale, dtype) ** 2
    t2_px = jnp.asarray(inlier_px, dtype) ** 2
    t2 = t2_px / scale2  # in the inputs' units
    c = jnp.asarray(inlier_px, dtype) / _TUNING
    fit = functools.partial(estimate_homography, refine=refine, solver=solver)

    w0 = w
    if method == "hypotheses":
        sg = jax.lax.stop_gradient
        keep, found = _best_hypothesis(sg(src), sg(dst), sg(w), sg(t2), hypotheses, solver)
        w0 = jnp.where(found, jnp.where(keep, w, 0.0), w)

    def step(carry, cut):
        res = fit(src, dst, carry[0])
        r2 = _transfer_sq(res.H, src, dst) * scale2  # pixels^2
        psi = jnp.where(cut & (r2 >= t2_px), 0.0, _psi(r2, c, loss))
        return (w * psi, res, carry[0]), None

    # Fit k (k = 0: the start) uses weights from fit k - 1's residuals.  The points beyond inlier_px are
    # dropped in the last round only with "irls" (whose start may be far off), in every round with
    # "hypotheses" (whose start is clean: soft rounds would let the false matches it left out pull again,
    # with Huber each by a constant force c).  One scan, so that the fit is traced (and compiled) once.
    rounds = np.arange(1, iterations + 2)
    cuts = (rounds <= iterations) & ((rounds == iterations) | (method == "hypotheses"))  # cut of the next round
    blank = jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), jax.eval_shape(fit, src, dst, w0))
    (_, res, wk), _ = jax.lax.scan(step, (w0, blank, w0), jnp.asarray(cuts))
    kept = wk > 0
    n_in = jnp.sum(kept).astype(jnp.int32)
    status = jnp.where(nan_bad, HomographyStatus.NAN_INPUT, jnp.where(n_in < 4, HomographyStatus.TOO_FEW_POINTS, res.status))
    return RobustHomography(
        result=HomographyResult(H=res.H, status=status.astype(jnp.int32), conditioning=res.conditioning),
        inliers=kept,
        weights=wk,
        n_inliers=n_in,
    )
