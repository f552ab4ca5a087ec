"""Projective -> affine -> similarity rectification, eqs. (3)-(9), and its modes.

All work happens in *normalised image coordinates* q, centred on the target
image's feature centroid, scaled by their RMS radius and with the image's v
axis flipped (so that q is a right-handed frame, like the floor seen from
above).  In raw pixels a horizon passing near pixel (0, 0) costs float32
half a degree; in q the target centroid is the origin, which is on the
visible side of the horizon, so ell_3 = 1 never divides by a small number.

Facts used (see the design notes):

* H (target -> current) is conjugate to a planar Euclidean motion E.  Scaled
  to det 1 its real eigenvalue is 1, and the image of the line at infinity
  ell is the fixed line of H: ell^T (H - I) = 0.  For a rotation this is a
  cross product of two columns of H - I; for a pure translation (an elation,
  H - I of rank one) every row of H - I is proportional to ell.  This is
  eq. (5) solved in closed form (no eigen-decomposition).
* With A = H_A H H_A^-1 = [[M, b], [0, 1]] and M = [[a, b], [c, d]], eq. (8)
  has the closed form s = sqrt(det M - tr(M)^2 / 4), m1 = 1, m3 = |b| / s,
  m2 = sign(b) (a - d) / (2 s); |sin theta| = s / sqrt(det M) is the
  conditioning of the frame (theta the object's rotation).
* (8) cannot tell H_S from its mirror image.  The image-only rule: the
  target's feature polygon keeps its orientation (signed area) from q to the
  similarity plane.  Every camera sees the floor from above, so q and the
  floor have the same orientation and the plane is never mirrored.
* The camera is fixed, so the rectifier T = H_S H_A is a constant of the
  camera up to a similarity.  Modes: PER_FRAME (the paper's: each frame's own
  T, gated by its conditioning), HELD (the first frame with
  |sin theta| >= hold_gate, kept), FUSED (least squares over well-posed
  frames on the image of the dual conic of the circular points,
  C* = T^-1 diag(1, 1, 0) T^-T, a similarity invariant).
"""

from __future__ import annotations

import enum
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .._checks import check_matrix3, check_points
from ._linalg import (
    apply_homography,
    det3,
    inv3,
    matmul,
    safe_div,
    safe_sqrt,
    signed_area,
    sym3_smallest_eigvec,
)
from .kernels import traced_once

SIN2_FLOOR_EPS = 100.0  # a frame solves for the similarity only where sin^2(theta) > this many eps


class RectifierLevel(enum.IntEnum):
    """What a rectifier recovers."""

    NONE = 0  # nothing yet: the controller reports "vision degenerate"
    AFFINE = 1  # the horizon only (from a pure translation): angles distorted
    SIMILARITY = 2  # the full rectification: angles and length ratios exact


class RectifierMode(enum.IntEnum):
    PER_FRAME = 0
    HELD = 1
    FUSED = 2

    @classmethod
    def parse(cls, name: str) -> RectifierMode:
        key = str(name).strip().upper().replace("-", "_")
        if key not in cls.__members__:
            raise ValueError(f"unknown rectifier mode {name!r}; choose one of {[m.name.lower() for m in cls]}")
        return cls[key]


class Normaliser(NamedTuple):
    """q = ((u - cu) / s, -(v - cv) / s): centred and scaled on the target points."""

    center: jax.Array  # (2,) pixels
    scale: jax.Array  # () pixels


class FrameRectification(NamedTuple):
    """The rectification one frame's homography gives, with its conditioning.

    T: (3, 3) maps q to the similarity plane (or the affine plane if level is AFFINE).
    level: RectifierLevel of this frame.
    sin_theta: |sin theta| of the object's rotation seen in this frame (0 for a
      translation, near identity, or theta = pi).
    horizon: (3,) the image of the line at infinity in q, scaled so ell_3 = 1.
    horizon_distance: distance from the target centroid to the horizon, in q
      units (large: weak perspective; small: the horizon is near the object).
    near_identity: H is the identity to within tolerance (no information).
    translation: H is an elation (pure translation of the object).
    """

    T: jax.Array
    level: jax.Array
    sin_theta: jax.Array
    horizon: jax.Array
    horizon_distance: jax.Array
    near_identity: jax.Array
    translation: jax.Array


class RectifierState(NamedTuple):
    """The rectifier a rollout carries from frame to frame.

    T, level, sin_theta: the rectifier in use (sin_theta of the frame(s) it
    came from).  conic, conic_weight: running weighted sum of normalised dual
    conics of well-posed frames (FUSED mode).
    """

    T: jax.Array
    level: jax.Array
    sin_theta: jax.Array
    conic: jax.Array
    conic_weight: jax.Array


def normaliser(target_px) -> Normaliser:
    """The normalisation of image coordinates, fixed by the target points alone."""
    check_points("target_px", target_px, n_min=2)
    c = jnp.mean(target_px, axis=0)
    s = jnp.sqrt(jnp.mean(jnp.sum((target_px - c) ** 2, axis=1)))
    return Normaliser(center=c, scale=s)


def normalise_points(nrm: Normaliser, px):
    """Pixels (N, 2) -> normalised, right-handed coordinates q (N, 2)."""
    check_points("px", px)
    d = (px - nrm.center) / nrm.scale
    return jnp.stack([d[:, 0], -d[:, 1]], axis=1)


def normaliser_matrix(nrm: Normaliser):
    """The 3x3 matrix N with q ~ N p (for conjugating homographies)."""
    s, (cu, cv) = nrm.scale, nrm.center
    z = jnp.zeros_like(s)
    one = jnp.ones_like(s)
    return jnp.array([[1 / s, z, -cu / s], [z, -1 / s, cv / s], [z, z, one]])


def det_normalise(H):
    """H / cbrt(det H): det 1, so a Euclidean motion's real eigenvalue is 1."""
    check_matrix3("H", H)
    det = det3(H)
    tiny = jnp.finfo(H.dtype).tiny
    c = jnp.cbrt(jnp.where(jnp.abs(det) > tiny, det, 1.0))
    return H / c


def affine_residuals(H, ell):
    """The two left-hand sides of eq. (5) for a det-normalised H and ell = (l1, l2[, 1])."""
    l1, l2 = ell[0], ell[1]
    h = H
    common = h[2, 2] + h[0, 2] * l1 + h[1, 2] * l2
    r1 = h[2, 0] - l1 * common + h[0, 0] * l1 + h[1, 0] * l2
    r2 = h[2, 1] - l2 * common + h[0, 1] * l1 + h[1, 1] * l2
    return jnp.stack([r1, r2])


def affine_rectifier(ell):
    """H_A of eq. (4)."""
    l1, l2 = ell[0], ell[1]
    z = jnp.zeros_like(l1)
    one = jnp.ones_like(l1)
    return jnp.array([[one, z, z], [z, one, z], [l1, l2, one]])


def similarity_residuals(H_S, A):
    """The three left-hand sides of eq. (8) for E = H_S A H_S^-1 (A with a33 = 1)."""
    E = matmul(H_S, matmul(A, inv3(H_S)))
    return jnp.stack([E[0, 0] - E[1, 1], E[0, 1] + E[1, 0], E[0, 0] * E[1, 1] - E[0, 1] * E[1, 0] - 1.0])


def _orient(H_S, H_A, target_q):
    """Flip H_S's mirror image if it would reverse the target polygon's orientation."""
    T = matmul(H_S, H_A)
    rect, _ = apply_homography(T, target_q)
    same = jnp.sign(signed_area(rect)) == jnp.sign(signed_area(target_q))
    flip = jnp.diag(jnp.array([1.0, -1.0, 1.0], H_S.dtype))
    return jnp.where(same, H_S, matmul(flip, H_S))


@traced_once
def rectify_frame(H_q, target_q, *, translation_tol=None, identity_tol=None) -> FrameRectification:
    """Eqs. (3)-(9) in closed form for one frame.

    Args:
      H_q: (3, 3) homography target -> current in normalised coordinates q.
      target_q: (N, 2) the target features in q (fixes the orientation rule).
      translation_tol: below this ratio sigma_2 / sigma_1 (roughly) of H - I
        the motion is taken for a pure translation.
      identity_tol: below this Frobenius norm of H - I the frame carries no
        information.

    Returns:
      FrameRectification.  For a rotation the level is SIMILARITY (the caller
      gates on sin_theta); for a pure translation AFFINE (T = H_A); otherwise
      NONE.
    """
    check_matrix3("H_q", H_q)
    check_points("target_q", target_q, n_min=3)
    dtype = H_q.dtype
    eps = jnp.finfo(dtype).eps
    if translation_tol is None:
        translation_tol = 1e-3 if dtype == jnp.float32 else 1e-7
    if identity_tol is None:
        identity_tol = 1e-5 if dtype == jnp.float32 else 1e-10
    H = det_normalise(H_q)
    D = H - jnp.eye(3, dtype=dtype)
    dnorm2 = jnp.sum(D * D)
    near_identity = dnorm2 < identity_tol**2

    # Rotation: ell is orthogonal to every column of D.
    cols = D.T
    crosses = jnp.stack([jnp.cross(cols[0], cols[1]), jnp.cross(cols[0], cols[2]), jnp.cross(cols[1], cols[2])])
    cnorm = jnp.sum(crosses**2, axis=1)
    i = jnp.argmax(cnorm)
    ell_rot = crosses[i]
    rank2 = safe_div(jnp.sqrt(cnorm[i]), dnorm2, jnp.finfo(dtype).tiny)
    # Translation: every row of D is proportional to ell.
    rnorm = jnp.sum(D * D, axis=1)
    ell_tr = D[jnp.argmax(rnorm)]
    translation = (~near_identity) & (rank2 < translation_tol)
    ell = jnp.where(translation, ell_tr, ell_rot)
    ell_ok = jnp.abs(ell[2]) > 1e3 * eps * jnp.sqrt(jnp.sum(ell * ell))
    ell = safe_div(ell, ell[2], jnp.finfo(dtype).tiny)
    ell = jnp.where(ell_ok & ~near_identity, ell, jnp.array([0.0, 0.0, 1.0], dtype))
    H_A = affine_rectifier(ell)

    # A = H_A H H_A^-1, normalised to a33 = 1 (a33 is H's real eigenvalue, ~1).
    H_A_inv = affine_rectifier(-ell)
    A = matmul(H_A, matmul(H, H_A_inv))
    A = safe_div(A, A[2, 2], jnp.finfo(dtype).tiny)
    a, b, c, d = A[0, 0], A[0, 1], A[1, 0], A[1, 1]
    detM = a * d - b * c
    s2 = detM - 0.25 * (a + d) ** 2
    s = safe_sqrt(s2)
    sin_theta = safe_div(s, safe_sqrt(jnp.abs(detM)), jnp.finfo(dtype).tiny)
    # s2 = det M sin^2(theta) carries rounding of order eps |det M|: at a half-turn (and at theta ~ 0 when the
    # translation test does not catch it) its sign is the rounding's, so a plain s2 > 0 let the LAPACK build
    # decide the level.  Below the floor (|sin theta| ~ 10 sqrt(eps): 1.5e-7 in float64, 3.5e-3 in float32)
    # m3 = |b| / s is rounding over rounding, and the frame gives no similarity.
    solvable = (s2 > SIN2_FLOOR_EPS * eps * jnp.abs(detM)) & (jnp.abs(b) > eps) & ~translation & ~near_identity & ell_ok
    m3 = safe_div(jnp.abs(b), s, jnp.finfo(dtype).tiny)
    m2 = safe_div(jnp.sign(b) * (a - d), 2.0 * s, jnp.finfo(dtype).tiny)
    z = jnp.zeros_like(a)
    one = jnp.ones_like(a)
    H_S = jnp.array([[one, z, z], [m2, m3, z], [z, z, one]])
    H_S = jnp.where(solvable, H_S, jnp.eye(3, dtype=dtype))
    H_S = _orient(H_S, H_A, target_q)
    T = matmul(H_S, H_A)

    level = jnp.where(
        solvable,
        RectifierLevel.SIMILARITY,
        jnp.where(translation & ell_ok, RectifierLevel.AFFINE, RectifierLevel.NONE),
    ).astype(jnp.int32)
    sin_theta = jnp.where(solvable, sin_theta, 0.0)
    horizon_distance = safe_div(one, safe_sqrt(ell[0] ** 2 + ell[1] ** 2), jnp.finfo(dtype).tiny)
    return FrameRectification(
        T=T,
        level=level,
        sin_theta=sin_theta,
        horizon=ell,
        horizon_distance=horizon_distance,
        near_identity=near_identity,
        translation=translation,
    )


# ---------------------------------------------------------------- conditioning

# Largest rectifier anisotropy (``rectifier_anisotropy``) at which the vision still reports a state, by
# floating type.  float32: measured over grazing cameras (benchmarks/grazing_views.py, docs/conditions.md,
# "Grazing views"): every frame whose phi_bar was off by more than 2 deg had an anisotropy of 49.6 or more
# (elevation of the camera above the object's plane 1.25 deg or less); with 30 or less the worst error of a
# frame was 0.023 deg.  30 (about 1.9 deg of elevation) keeps a factor 1.65 below the first wrong frame.
# float64 carries 2^29 times less rounding; its limit, 1000 (about 0.06 deg of elevation), is not measured
# over grazing cameras: it only keeps every view that float64 runs use (the paper's camera: 2.5) reported.
ANISOTROPY_MAX = {"float32": 30.0, "float64": 1000.0}


def anisotropy_limit(dtype) -> float:
    """The largest ``rectifier_anisotropy`` with which ``observe`` reports a state, for this floating type."""
    return ANISOTROPY_MAX["float64" if jnp.dtype(dtype) == jnp.float64 else "float32"]


def rectifier_anisotropy(T, q, weights=None):
    """Conditioning of the rectification: how unequally T stretches the image around the points q.

    The map q -> T q (projective) has at each image point a 2x2 Jacobian J;
    its singular values' ratio sigma_1 / sigma_2 >= 1 is how much more T
    stretches image errors across than along the least stretched direction.
    For a plane seen at an elevation e (the angle between the line of sight
    and the plane) it is about 1 / sin(e): 1 seen from straight above, 2.2
    for the paper's camera, 57 at 1 deg.  A point on or beyond the horizon of
    T (w of opposite sign to the target centroid's) or a singular J count as
    infinitely anisotropic (capped at 1 / eps, finite for gradients).  Only
    image quantities enter: T and the points, no camera.

    Closed form: with T = [[A, t], [v^T, w]], w(q) = v.q + w and
    M = w(q) A - (A q + t) v^T = w(q)^2 J, ||M||_F^2 / |det M| = kappa + 1 / kappa.

    Args:
      T: (3, 3) rectifier in normalised image coordinates (``RectifierState.T``).
      q: (N, 2) normalised image points.
      weights: optional (N,); points with weight <= 0 are left out.

    Returns:
      The largest anisotropy over the used points (a scalar >= 1; 1 if none is used).
    """
    check_matrix3("T", T)
    check_points("q", q)
    dtype = jnp.result_type(T, q)
    eps = jnp.finfo(dtype).eps
    cap = 1.0 / eps
    A, t, v, w0 = T[:2, :2], T[:2, 2], T[2, :2], T[2, 2]
    lin = matmul(q, A.T) + t  # (N, 2): A q + t
    w = matmul(q, v) + w0  # (N,)
    M = w[:, None, None] * A[None] - lin[:, :, None] * v[None, None, :]
    f2 = jnp.sum(M * M, axis=(1, 2))
    det = jnp.abs(M[:, 0, 0] * M[:, 1, 1] - M[:, 0, 1] * M[:, 1, 0])
    r = jnp.clip(safe_div(f2, det, jnp.finfo(dtype).tiny), 2.0, cap)  # kappa + 1 / kappa
    kappa = 0.5 * (r + safe_sqrt(r * r - 4.0))
    same_side = w * w0 > 0
    kappa = jnp.where(same_side & (det > 0), kappa, cap)
    used = jnp.ones(q.shape[:1], bool) if weights is None else jnp.asarray(weights) > 0
    return jnp.max(jnp.where(used, kappa, 1.0))


# ---------------------------------------------------------------- fusion


def dual_conic(T):
    """C* = T^-1 diag(1, 1, 0) T^-T, scaled to unit Frobenius norm (PSD)."""
    check_matrix3("T", T)
    Ti = inv3(T)
    C = matmul(Ti[:, :2], Ti[:, :2].T)
    return C / jnp.sqrt(jnp.sum(C * C))


def rectifier_from_conic(C, target_q):
    """Invert dual_conic: the similarity rectifier T whose dual conic is C.

    ell is C's null vector (its smallest eigenvector, in closed form:
    ``_linalg.sym3_smallest_eigvec``; this runs once per camera frame); then C_A = H_A C H_A^T has the
    2x2 block K K^T, and H_S's linear part is K^-1 (a closed-form 2x2
    Cholesky factor, lower triangular like eq. (7)'s H_S).
    """
    check_matrix3("C", C)
    dtype = C.dtype
    tiny = jnp.finfo(dtype).tiny
    C = 0.5 * (C + C.T)
    ell = sym3_smallest_eigvec(C)
    ell = safe_div(ell, ell[2], tiny)
    H_A = affine_rectifier(ell)
    CA = matmul(H_A, matmul(C, H_A.T))
    p, q, r = CA[0, 0], CA[0, 1], CA[1, 1]
    sign = jnp.where(p + r >= 0, 1.0, -1.0)  # C is defined up to sign
    p, q, r = sign * p, sign * q, sign * r
    l11 = safe_sqrt(p)
    l21 = safe_div(q, l11, tiny)
    l22 = safe_sqrt(r - l21**2)
    # inverse of [[l11, 0], [l21, l22]]
    z = jnp.zeros_like(p)
    one = jnp.ones_like(p)
    i11 = safe_div(one, l11, tiny)
    i22 = safe_div(one, l22, tiny)
    i21 = -l21 * i11 * i22
    H_S = jnp.array([[one, z, z], [i21 / i11, i22 / i11, z], [z, z, one]])
    H_S = _orient(H_S, H_A, target_q)
    ok = (p > 0) & (r - l21**2 > 0)
    return matmul(H_S, H_A), ok


def fuse_rectifiers(frames: FrameRectification, target_q, weights=None):
    """FUSED rectifier from a stack of frames (leading axis), least squares on C*.

    Each well-posed frame (level SIMILARITY) contributes its normalised dual
    conic with weight sin^2(theta) (times ``weights`` if given); the weighted
    mean minimises sum_i w_i ||C - C_i||^2.  Returns (T, sin_theta_max, ok).
    """
    T = frames.T
    if T.ndim != 3 or T.shape[1:] != (3, 3):
        raise ValueError(f"frames.T must have shape (F, 3, 3), got {T.shape}")
    w = jnp.where(frames.level == RectifierLevel.SIMILARITY, frames.sin_theta**2, 0.0)
    if weights is not None:
        w = w * weights
    Cs = jax.vmap(dual_conic)(T)
    wsum = jnp.sum(w)
    C = jnp.sum(Cs * w[:, None, None], axis=0) / jnp.where(wsum > 0, wsum, 1.0)
    C = jnp.where(wsum > 0, C, jnp.diag(jnp.array([1.0, 1.0, 0.0], T.dtype)))
    Tf, ok = rectifier_from_conic(C, target_q)
    return Tf, jnp.max(jnp.where(w > 0, frames.sin_theta, 0.0)), ok & (wsum > 0)


# ---------------------------------------------------------------- modes


def initial_rectifier_state(dtype=jnp.float32, T=None, weight=1.0) -> RectifierState:
    """No rectifier yet, or a given (e.g. fused offline) one held from the start.

    ``weight`` is the given rectifier's weight in the FUSED least squares, in
    units of one frame with |sin theta| = 1.
    """
    eye = jnp.eye(3, dtype=dtype)
    if T is None:
        return RectifierState(
            T=eye,
            level=jnp.int32(RectifierLevel.NONE),
            sin_theta=jnp.zeros((), dtype),
            conic=jnp.zeros((3, 3), dtype),
            conic_weight=jnp.zeros((), dtype),
        )
    T = jnp.asarray(T, dtype)
    return RectifierState(
        T=T,
        level=jnp.int32(RectifierLevel.SIMILARITY),
        sin_theta=jnp.ones((), dtype),
        conic=weight * dual_conic(T),
        conic_weight=jnp.asarray(weight, dtype),
    )


def update_rectifier(
    state: RectifierState, frame: FrameRectification, target_q, mode: RectifierMode, *, frame_gate=0.2, hold_gate=0.5, valid=True
) -> RectifierState:
    """One camera frame's update of the carried rectifier.

    PER_FRAME: use this frame's rectifier when |sin theta| >= frame_gate,
      else keep the last one that passed (the paper recomputes it always;
      the gate keeps H ~ I and pure translations from breaking it).
    HELD: keep the first rectifier with |sin theta| >= hold_gate forever.
    FUSED: accumulate every frame with |sin theta| >= hold_gate into the
      least-squares dual conic and use the fused rectifier.
    In every mode, an AFFINE frame (pure translation) fills in while no
    similarity rectifier exists yet. ``mode`` is static.
    """
    mode = RectifierMode(mode)
    sim_ok = (frame.level == RectifierLevel.SIMILARITY) & valid
    have_sim = state.level == RectifierLevel.SIMILARITY
    if mode == RectifierMode.PER_FRAME:
        take = sim_ok & (frame.sin_theta >= frame_gate)
        new = state._replace(
            T=jnp.where(take, frame.T, state.T),
            level=jnp.where(take, frame.level, state.level),
            sin_theta=jnp.where(take, frame.sin_theta, state.sin_theta),
        )
    elif mode == RectifierMode.HELD:
        take = sim_ok & (frame.sin_theta >= hold_gate) & ~have_sim
        new = state._replace(
            T=jnp.where(take, frame.T, state.T),
            level=jnp.where(take, frame.level, state.level),
            sin_theta=jnp.where(take, frame.sin_theta, state.sin_theta),
        )
    else:
        take = sim_ok & (frame.sin_theta >= hold_gate)
        w = jnp.where(take, frame.sin_theta**2, 0.0)
        conic = state.conic + w * dual_conic(frame.T)
        cw = state.conic_weight + w
        Tf, ok = rectifier_from_conic(jnp.where(cw > 0, conic, jnp.diag(jnp.array([1.0, 1.0, 0.0], conic.dtype))), target_q)
        use = (cw > 0) & ok & (take | have_sim)
        new = RectifierState(
            T=jnp.where(use, Tf, state.T),
            level=jnp.where(use, jnp.int32(RectifierLevel.SIMILARITY), state.level),
            sin_theta=jnp.where(take, jnp.maximum(state.sin_theta, frame.sin_theta), state.sin_theta),
            conic=conic,
            conic_weight=cw,
        )
    # Affine fill-in while nothing better exists.
    fill = (new.level == RectifierLevel.NONE) & (frame.level == RectifierLevel.AFFINE) & valid
    return new._replace(T=jnp.where(fill, frame.T, new.T), level=jnp.where(fill, frame.level, new.level).astype(jnp.int32))
