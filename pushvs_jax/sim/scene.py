"""World geometry of the pushing scene: the object's features and the robots' markers.

Ground truth only: the controller sees these points through the camera.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..geometry import box_corners, direction, rot2

__all__ = [
    "box_corners",
    "box_features",
    "direction",
    "object_features_world",
    "polygon_features",
    "robot_markers_world",
    "rot2",
    "texture_fractions",
]


def texture_fractions(n: int) -> np.ndarray:
    """(n - 4, 2) fixed points inside a unit face, in fractions of its half-extents (in (-0.8, 0.8)).

    The Halton sequence in bases 2 and 3 (a low-discrepancy layout: the points spread evenly over the face
    for every n, and the first m points of n are those of m), shifted so that it starts off the centre.
    """

    def halton(i: int, base: int) -> float:
        f, r = 1.0, 0.0
        while i > 0:
            f /= base
            r += f * (i % base)
            i //= base
        return r

    pts = [(halton(i, 2), halton(i, 3)) for i in range(1, n - 3)]
    return 0.8 * (2.0 * np.asarray(pts, np.float64).reshape(-1, 2) - 1.0)


def box_features(size, kind: str = "corners", count: int = 8):
    """Body-frame features (N, 2): the corners (N = 4); corners and edge midpoints in boundary order (N = 8);
    or, for ``"texture"``, the corners and then ``count - 4`` points inside the face (``texture_fractions``)."""
    c = box_corners(size)
    if kind == "corners":
        return c
    if kind == "corners+midpoints":
        mid = 0.5 * (c + jnp.roll(c, -1, axis=0))
        return jnp.stack([c, mid], axis=1).reshape(8, 2)
    if kind == "texture":
        if not 4 <= count <= 64:
            raise ValueError(f"a texture has 4 to 64 features, got count = {count}")
        inside = jnp.asarray(texture_fractions(count), c.dtype) * (0.5 * jnp.stack([size[0], size[1]]))
        return jnp.concatenate([c, inside]) if count > 4 else c
    raise ValueError(f"unknown feature kind {kind!r}; choose 'corners', 'corners+midpoints' or 'texture'")


def polygon_features(polygon, kind: str = "corners", count: int = 8):
    """Body-frame features of a convex polygon's top face (vertices (V, 2), centred at G, counter-clockwise):
    the vertices; vertices and edge midpoints in boundary order (2V); or, for ``"texture"``, the vertices and
    then ``count - V`` points inside: the Halton pairs of ``texture_fractions`` rescaled to (u, v) in (0, 1)^2,
    u picking the fan triangle (G, vertex k, vertex k + 1), k = floor(V u), and the point at V u - k along its
    edge, 0.8 v of the way out from G (inside the face, clear of its edges, spread over every triangle)."""
    verts = jnp.asarray(polygon)
    n = verts.shape[0]
    if kind == "corners":
        return verts
    if kind == "corners+midpoints":
        mid = 0.5 * (verts + jnp.roll(verts, -1, axis=0))
        return jnp.stack([verts, mid], axis=1).reshape(2 * n, 2)
    if kind == "texture":
        if not n <= count <= 64:
            raise ValueError(f"a polygon's texture has {n} (its vertices) to 64 features, got count = {count}")
        if count == n:
            return verts
        f = (np.asarray(texture_fractions(count + 4 - n), np.float64) / 0.8 + 1.0) / 2.0  # (u, v) in (0, 1)^2
        k = np.minimum((f[:, 0] * n).astype(int), n - 1)
        s = f[:, 0] * n - k  # along the edge
        t = 0.8 * f[:, 1]  # from G toward the edge
        a = np.asarray(polygon, np.float64)
        inside = t[:, None] * ((1.0 - s)[:, None] * a[k] + s[:, None] * a[(k + 1) % n])
        return jnp.concatenate([verts, jnp.asarray(inside, verts.dtype)])
    raise ValueError(f"unknown feature kind {kind!r}; choose 'corners', 'corners+midpoints' or 'texture'")


def object_features_world(pose, size, kind: str = "corners", count: int = 8, polygon=()):
    """World coordinates (N, 3) of the top-face features of the object at pose (x, y, theta): a box of ``size``
    (width, depth, height), or the top face of the prism ``polygon`` (body frame, centred at G) at height
    ``size[2]``."""
    body = polygon_features(jnp.asarray(polygon, pose.dtype), kind, count) if len(polygon) else box_features(size, kind, count)
    xy = body @ rot2(pose[2]).T + pose[:2]
    return jnp.concatenate([xy, jnp.full((body.shape[0], 1), size[2], xy.dtype)], axis=1)


def robot_markers_world(robot_xyh, marker_height, spacing):
    """Rear and front markers (each (R, 3)) of robots at (x, y, heading) rows of robot_xyh (R, 3)."""
    d = direction(robot_xyh[:, 2])
    half = 0.5 * spacing * d
    z = jnp.full((robot_xyh.shape[0], 1), marker_height, robot_xyh.dtype)
    rear = jnp.concatenate([robot_xyh[:, :2] - half, z], axis=1)
    front = jnp.concatenate([robot_xyh[:, :2] + half, z], axis=1)
    return rear, front
