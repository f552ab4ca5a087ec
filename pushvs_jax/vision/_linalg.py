"""Small closed-form linear algebra shared by the vision modules.

Everything here runs at full float32 precision: TF32 matrix products on a GPU
cost about half a pixel at image scale, which the rectifier then amplifies.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

matmul = functools.partial(jnp.matmul, precision=jax.lax.Precision.HIGHEST)


def check_points(name: str, x, n_min: int = 1) -> None:
    """Trace-time shape check for an (N, 2) array of image points."""
    shape = jnp.shape(x)
    if len(shape) != 2 or shape[-1] != 2:
        raise ValueError(f"{name} must have shape (N, 2) (one unbatched sample; vmap for batches), got {shape}")
    if shape[0] < n_min:
        raise ValueError(f"{name} needs at least {n_min} points, got {shape[0]}")


def check_matrix3(name: str, x) -> None:
    if jnp.shape(x) != (3, 3):
        raise ValueError(f"{name} must be a 3x3 matrix (one unbatched sample; vmap for batches), got {jnp.shape(x)}")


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


def cross3(a, b):
    return jnp.cross(a, b)


def largest(vectors, norms):
    """Pick, along axis 0, the vector with the largest norm (no Python branching)."""
    i = jnp.argmax(norms)
    return vectors[i], norms[i]
