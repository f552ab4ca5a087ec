"""Small closed-form linear algebra shared by the vision modules.

Everything here runs at full float32 precision: TF32 matrix products on a GPU
cost about half a pixel at image scale, which the rectifier then amplifies.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from .kernels import fused, solve_barrier

_matmul_highest = functools.partial(jnp.matmul, precision=jax.lax.Precision.HIGHEST)
_UNROLL_K = 32

# ---------------------------------------------------------------- kernel style
# "fused": the per-frame linear algebra written out in elementwise operations (unrolled small products, an
#   unrolled 8x8 Cholesky, the homography's normal equations): few, large fused kernels on a GPU, where every
#   library call (dot, LU, eigh) is a launch of its own; but a larger program, slower to compile.
# "library": jnp.matmul, jnp.linalg.solve and eigh: compact programs that compile about twice as fast (on a
#   2-core CPU at batch 64 a frame runs 4x slower than with "fused" since its four-point homography:
#   vision.kernels).
# "auto" (default): "library" on a CPU, "fused" on any accelerator.  Both compute the same functions (they
#   agree to rounding; tests/test_linalg_closed_forms.py).  Read at trace time, from ``kernels.kernel_style``
#   (the loop traces under ``LoopSettings.vision_kernels``, so the style is part of every compile-cache key).


def matmul(a, b):
    """a @ b at full float32 precision for the vision's small matrices (vectors and 2-D only).

    With the "fused" kernel style and a contraction of at most 32 terms, the
    product is written out as a sum of broadcast products: elementwise operations, which fuse with their
    neighbours under vmap, where a batched dot of 3x3 matrices is a library
    call per product on a GPU (and TF32 there unless told otherwise).
    Otherwise ``jnp.matmul`` at HIGHEST precision.
    """
    a = jnp.asarray(a)
    b = jnp.asarray(b)
    if fused() and a.ndim in (1, 2) and b.ndim in (1, 2) and a.shape[-1] == b.shape[0] and a.shape[-1] <= _UNROLL_K:
        K = a.shape[-1]
        if a.ndim == 2 and b.ndim == 2:
            terms = [a[:, k : k + 1] * b[k : k + 1, :] for k in range(K)]
        elif a.ndim == 2:
            terms = [a[:, k] * b[k] for k in range(K)]
        elif b.ndim == 2:
            terms = [a[k] * b[k, :] for k in range(K)]
        else:
            terms = [a[k] * b[k] for k in range(K)]
        out = terms[0]
        for t in terms[1:]:
            out = out + t
        return out
    return _matmul_highest(a, b)


def safe_div(num, den, eps):
    """num / den with den pushed away from zero (double-where: finite gradients)."""
    ok = jnp.abs(den) > eps
    den_safe = jnp.where(ok, den, jnp.where(den >= 0, eps, -eps))
    return num / den_safe


def safe_sqrt(x):
    """sqrt(max(x, 0)) with a finite gradient at and below zero."""
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def safe_norm(x, axis=-1):
    sq = jnp.sum(x * x, axis=axis)
    return safe_sqrt(sq)


def homogeneous(p):
    """(N, 2) -> (N, 3) with a trailing 1."""
    return jnp.concatenate([p, jnp.ones_like(p[..., :1])], axis=-1)


def apply_homography(H, p, eps=None):
    """Map (N, 2) points through a 3x3 homography; returns (points, w).

    The division by w is guarded (points mapped to infinity stay finite); the
    caller decides from w whether a point is usable.
    """
    ph = matmul(homogeneous(p), H.T)
    w = ph[..., 2]
    if eps is None:
        eps = jnp.finfo(ph.dtype).tiny ** 0.5
    return safe_div(ph[..., :2], w[..., None], eps), w


def signed_area(p):
    """Shoelace signed area of the polygon p (N, 2), positive when counter-clockwise."""
    x, y = p[:, 0], p[:, 1]
    return 0.5 * jnp.sum(x * jnp.roll(y, -1) - jnp.roll(x, -1) * y)


# ---------------------------------------------------------------- closed forms
# The rollout calls these once per camera frame for every rollout of a batch.
# Written in elementwise operations, they fuse under vmap into a few kernels;
# jnp.linalg's det, inv, solve and eigh are library calls (LU, a Jacobi or
# QR eigensolver) launched one by one, and on a GPU each is slower per problem
# than the arithmetic it does (BENCHMARKS.md, "What dominates the step").


def det3(M):
    """Determinant of a 3x3 matrix (cofactor expansion)."""
    return (
        M[0, 0] * (M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1])
        - M[0, 1] * (M[1, 0] * M[2, 2] - M[1, 2] * M[2, 0])
        + M[0, 2] * (M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0])
    )


def inv3(M):
    """Inverse of a 3x3 matrix by its adjugate (the caller keeps M away from singular)."""
    r0, r1, r2 = M[0], M[1], M[2]
    adj_t = jnp.stack([jnp.cross(r1, r2), jnp.cross(r2, r0), jnp.cross(r0, r1)])  # rows: cofactor columns
    return adj_t.T / jnp.dot(r0, jnp.cross(r1, r2))


def cholesky_solve(A, b, jitter=0.0):
    """Solve A x = b for a small symmetric positive definite A, by a Cholesky factor unrolled at trace time.

    Also returns the squared pivots (diag of L, squared): the smallest over
    the largest is a cheap measure of how close A is to singular.  A pivot
    that is not positive (A not positive definite to working precision) is
    replaced by eps times A's mean diagonal, so the result stays finite; the caller reads the
    pivots to tell.  The factor is unrolled: for n up to about 10.
    """
    n = A.shape[-1]
    # Pivot floor relative to A's scale: a singular A gives large but finite values.
    tiny = jnp.finfo(A.dtype).eps * (sum(jnp.abs(A[j, j]) for j in range(n)) / n) + jnp.finfo(A.dtype).tiny
    L = [[None] * n for _ in range(n)]
    piv = []
    for j in range(n):
        s = A[j, j] + jitter - sum(L[j][k] * L[j][k] for k in range(j))
        piv.append(s)
        L[j][j] = jnp.sqrt(jnp.where(s > tiny, s, tiny))
        for i in range(j + 1, n):
            L[i][j] = (A[i, j] - sum(L[i][k] * L[j][k] for k in range(j))) / L[j][j]
    y = [None] * n
    for i in range(n):
        y[i] = (b[i] - sum(L[i][k] * y[k] for k in range(i))) / L[i][i]
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum(L[k][i] * x[k] for k in range(i + 1, n))) / L[i][i]
    if solve_barrier():
        # The solution's and the pivots' entries as one kernel's outputs: without the barrier XLA fuses the
        # stack below into its consumers and recomputes the whole factorisation for each entry it reads (on
        # a GPU the homography's two costliest kernels; docs/performance.md, "The homography's factorisation").
        # Opt-in ("fused-barrier"): small-batch GPU compiles with it did not finish (vision.kernels).
        x, piv = jax.lax.optimization_barrier((x, piv))
    return jnp.stack(x), jnp.stack(piv)


def sym3_smallest_eigvec(C, iterations: int = 4):
    """The eigenvector of the smallest eigenvalue of a symmetric PSD 3x3 C that is close to rank 2.

    The smallest eigenvalue by Newton's method on the characteristic
    polynomial det(C - lambda I) from lambda = 0 (below the smallest root and
    the polynomial's inflection, so the iterates rise monotonically to it,
    quadratically while it is well below the middle one), then the vector as
    the largest cross product of two rows of C - lambda I.  Unlike the
    trigonometric closed form it stays differentiable when the two larger
    eigenvalues meet (a dual conic seen fronto-parallel).  Unit norm, no
    particular sign.  For a dual conic (rank 2 up to noise) it agrees with
    ``eigh`` to rounding.
    """
    dtype = C.dtype
    tiny = jnp.finfo(dtype).tiny
    c2 = C[0, 0] + C[1, 1] + C[2, 2]
    c1 = C[0, 0] * C[1, 1] - C[0, 1] * C[1, 0] + C[0, 0] * C[2, 2] - C[0, 2] * C[2, 0] + C[1, 1] * C[2, 2] - C[1, 2] * C[2, 1]
    c0 = det3(C)
    lam = jnp.zeros((), dtype)
    for _ in range(iterations):
        f = c0 - lam * (c1 - lam * (c2 - lam))
        df = -c1 + lam * (2.0 * c2 - 3.0 * lam)
        lam = lam - safe_div(f, df, tiny)
    D = C - lam * jnp.eye(3, dtype=dtype)
    crosses = jnp.stack([jnp.cross(D[0], D[1]), jnp.cross(D[0], D[2]), jnp.cross(D[1], D[2])])
    cn = jnp.sum(crosses**2, axis=1)
    v = crosses[jnp.argmax(cn)]
    return v / safe_sqrt(jnp.sum(v * v) + tiny)
