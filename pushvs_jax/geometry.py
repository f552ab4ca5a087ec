"""The plane geometry of the pushing scene, written once.

The angle convention of the whole package: an angle theta (the object's body
angle, a robot's heading, the motion direction delta) is **measured from +y,
counter-clockwise**, so its unit vector is ``direction(theta) = (-sin, cos)``.
The motion frame of a direction delta has ``d = direction(delta)`` (forward)
and ``e`` (to the right of d): a point in it is written (x along e, y along d).

Pure ``jax.numpy`` with no imports from the rest of the package: vision,
control and sim may all import it without the controller seeing the world.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def direction(th) -> jax.Array:
    """Unit vector(s) (..., 2) of the angle(s) ``th``: measured from +y, counter-clockwise."""
    return jnp.stack([-jnp.sin(th), jnp.cos(th)], axis=-1)


def wrap(a) -> jax.Array:
    """Wrap an angle (any shape) to (-pi, pi]; both +pi and -pi map to +pi, derivative 1 off the cut."""
    return jnp.pi - jnp.mod(jnp.pi - a, 2 * jnp.pi)


def norm(v, axis=-1) -> jax.Array:
    """Euclidean norm of ``v`` along ``axis``, with a zero (not NaN) gradient where the norm is 0."""
    n2 = jnp.sum(v * v, axis=axis)
    ok = n2 > 0
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, n2, 1.0)), 0.0)


def rot2(th) -> jax.Array:
    """The (2, 2) matrix of a counter-clockwise rotation by the scalar angle ``th``."""
    c, s = jnp.cos(th), jnp.sin(th)
    return jnp.array([[c, -s], [s, c]])


def rotate(c, s, v) -> jax.Array:
    """Rotate vectors v (..., 2) by the angle whose cosine and sine are ``c`` and ``s`` (written out, no matmul)."""
    return jnp.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def motion_frame(delta) -> tuple[jax.Array, jax.Array]:
    """Body-frame unit vectors (e, d) of the motion frame of the direction ``delta``.

    Returns:
      e: (2,) the frame's x axis, to the right of d (``rot2(delta) @ (1, 0)``).
      d: (2,) the motion direction, ``direction(delta)`` (``rot2(delta) @ (0, 1)``).
    """
    d = direction(delta)
    e = jnp.stack([d[1], -d[0]])
    return e, d


def to_motion_frame(delta, p) -> jax.Array:
    """Body-frame points p (..., 2) in the motion frame of ``delta``: (x along e, y along d)."""
    e, d = motion_frame(delta)
    return jnp.stack([p @ e, p @ d], axis=-1)


def box_corners(size) -> jax.Array:
    """Body-frame corners (4, 2) of a box's top face, counter-clockwise from the rear-left corner.

    Args:
      size: (2,) or (3,): width (along body x) and depth (along body y) first (m).

    Returns:
      (4, 2): (-a, -b), (a, -b), (a, b), (-a, b) with a, b the half-extents.  The rear face
      (y = -b) is the one a push along delta = 0 acts on; this order is the features' order.
    """
    a, b = size[0] / 2, size[1] / 2
    return jnp.stack([jnp.stack([-a, -b]), jnp.stack([a, -b]), jnp.stack([a, b]), jnp.stack([-a, b])])


def polar_state(pose, delta=0.0) -> jax.Array:
    """The true polar state (rho, alpha, phi) of an object at ``pose`` (x, y, theta) (the paper's (15)-(16)).

    rho: distance of G to the target (origin); alpha: the motion direction theta + delta
    against the bearing beta from G to the target, wrapped; phi: the body angle, wrapped.
    """
    rho = jnp.sqrt(jnp.sum(pose[:2] ** 2))
    beta = jnp.arctan2(pose[0], -pose[1])
    return jnp.stack([rho, wrap(pose[2] + delta - beta), wrap(pose[2])])
