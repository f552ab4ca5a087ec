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

import math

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


# --------------------------------------------------------------------------- convex prisms (plain Python: config time)


def polygon_area_centroid(vertices) -> tuple[float, tuple[float, float]]:
    """Signed area (> 0 counter-clockwise) and area centroid of a simple polygon (N, 2), by the shoelace sums."""
    pts = [(float(x), float(y)) for x, y in vertices]
    a = cx = cy = 0.0
    for (x0, y0), (x1, y1) in zip(pts, pts[1:] + pts[:1], strict=True):
        cross = x0 * y1 - x1 * y0
        a += cross
        cx += (x0 + x1) * cross
        cy += (y0 + y1) * cross
    a *= 0.5
    if a == 0.0:
        return 0.0, (0.0, 0.0)
    return a, (cx / (6.0 * a), cy / (6.0 * a))


def polygon_problem(vertices, *, rel_tol: float = 1e-9) -> str | None:
    """Why ``vertices`` is not a convex polygon given counter-clockwise, or None.

    Refused: fewer than 3 vertices, a vertex that is not a pair of finite numbers, zero area, repeated or
    collinear consecutive vertices (a turn of zero), a clockwise order, a reflex vertex (non-convex) and a
    polygon that winds more than once (a star: every turn to the left, yet self-intersecting).
    """
    try:
        pts = [(float(v[0]), float(v[1])) for v in vertices if len(v) == 2]
    except (TypeError, ValueError, IndexError):
        return "each vertex must be a pair [x, y] of numbers (m)"
    if len(pts) != len(vertices):
        return "each vertex must be a pair [x, y] of numbers (m)"
    if not all(math.isfinite(c) for p in pts for c in p):
        return "every coordinate must be finite"
    n = len(pts)
    if n < 3:
        return f"a polygon needs at least 3 vertices, got {n}"
    area, _ = polygon_area_centroid(pts)
    scale = max(max(abs(c) for p in pts for c in p), 1e-300)
    (ax, ay) = pts[0]
    spread = max(math.hypot(x - ax, y - ay) for x, y in pts)
    if spread <= rel_tol * scale or all(
        abs((x1 - ax) * (y2 - ay) - (y1 - ay) * (x2 - ax)) <= rel_tol * spread * spread for (x1, y1) in pts for (x2, y2) in pts
    ):
        return "the polygon has zero area (its vertices are collinear or repeated)"
    turns, angle = [], 0.0
    for i in range(n):
        (x0, y0), (x1, y1), (x2, y2) = pts[i - 1], pts[i], pts[(i + 1) % n]
        ux, uy, vx, vy = x1 - x0, y1 - y0, x2 - x1, y2 - y1
        if math.hypot(ux, uy) <= rel_tol * scale or math.hypot(vx, vy) <= rel_tol * scale:
            return f"vertex {i} repeats its neighbour"
        cross, dot = ux * vy - uy * vx, ux * vx + uy * vy
        if abs(cross) <= rel_tol * math.hypot(ux, uy) * math.hypot(vx, vy):
            return f"vertex {i} lies on the line of its neighbours (a turn of zero): leave it out"
        turns.append(cross)
        angle += math.atan2(cross, dot)
    if all(t < 0 for t in turns):
        return "the vertices run clockwise: give them counter-clockwise (reverse the list)"
    if abs(angle) < math.pi:  # the turns cancel: the boundary crosses itself (a bow tie)
        return "the polygon intersects itself (its edges cross)"
    if any(t < 0 for t in turns):
        bad = [i for i, t in enumerate(turns) if (t < 0) == (area > 0)]
        return f"the polygon is not convex (reflex vertex {bad[0]})"
    if angle > 2.0 * math.pi * (1.0 + 1e-6):
        return f"the polygon intersects itself (it winds {angle / (2.0 * math.pi):.0f} times around its inside)"
    return None


def centred_polygon(vertices) -> tuple[tuple[float, float], ...]:
    """The polygon's vertices relative to its area centroid G, the body frame's origin (the paper's G)."""
    _, (cx, cy) = polygon_area_centroid(vertices)
    return tuple((float(x) - cx, float(y) - cy) for x, y in vertices)
