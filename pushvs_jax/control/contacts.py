"""Pushing points on a convex polygon, with friction-cone feasibility.

Pure geometry, unit-agnostic: the controller uses it in the similarity
plane (lengths in units of the object's size L), the simulator in metres.

Frames
------
*Body frame*: the polygon's own frame, origin at the centre of mass G,
vertices ``(N, 2)`` counter-clockwise.  A motion direction is an angle δ in
that frame measured like θ (counter-clockwise from body +y): the object
moves along ``d = (−sin δ, cos δ)``.

*Motion frame* (what (27) needs, see ``law``): y along d, x to the right
of d, ``e = (cos δ, sin δ)``.  A point p of the body frame has motion-frame
coordinates ``(p·e, p·d)``.

Contacts
--------
The *rear boundary* is the part of the boundary whose outward normal n has
n·d < 0.  For a lateral offset s the line {s e + t d} enters the polygon
through the rear boundary at t(s) = max over rear edges of
(c_i − s n_i·e)/(n_i·d) (the polygon is {p : n_i·p ≤ c_i}); the entering
edge is the arg-max.  The two contacts are at s = −w (left, r_Lx = −w < 0)
and s = +w (right, r_Rx = +w > 0), at equal distance w from the line
through G along d, as (27) requires.  Both robots push along d; a contact
can transmit that force iff d lies in its friction cone of half-angle
atan μ_c about the inward normal −n:

    cone margin = d·(−n) − cos(atan μ_c) = d·(−n) − 1/√(1 + μ_c²)  ≥ 0.

Choice of w
-----------
The lateral half-width available on both sides of the centre line is
W = min(−min_v v·e, max_v v·e).  The desired offset is ``w`` if given
(clipped to [0, W]), else ``width_fraction · W`` (default 0.5: a
moment arm that lets the robots steer while keeping r = ‖r‖ moderate,
since (23) requires |ω| ≤ v/r).  Candidates are that offset and a grid of
``n_candidates`` offsets inside (0, W); a candidate is *clear* when both
contacts are at least ``vertex_clearance · R`` (R = largest vertex radius)
from every vertex, so no contact sits on a corner where the normal is
undefined.  Chosen: among clear candidates whose two cone margins are ≥ 0,
the one closest to the desired offset (the desired one itself when it
qualifies); if none qualifies, the clear candidate with the largest margin,
and ``feasible`` is False.  No exceptions under ``jit``: infeasibility is a
flag.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._checks import concrete, scalar
from ..geometry import box_corners, direction, motion_frame, wrap
from ..vision.kernels import traced_once

__all__ = [
    "OffsetCandidates",
    "PushingPoints",
    "box_direction_intervals",
    "box_polygon",
    "cone_margin",
    "cone_margins",
    "edge_normals",
    "face_direction_intervals",
    "offset_candidates",
    "pushing_points",
    "rear_contact",
    "regular_polygon",
]

_REAR_TOL = 1e-9


class PushingPoints(NamedTuple):
    """Result of :func:`pushing_points` (row 0 left robot, row 1 right).

    points        (2, 2) contact points, body frame
    r             (2, 2) (r_x, r_y) of G → contact in the motion frame
                  (r[0, 0] = r_Lx = −w < 0, r[1, 0] = r_Rx = +w > 0)
    normals       (2, 2) inward unit normals at the contacts, body frame
    edges         (2,)   index of the edge (v_i → v_{i+1}) each contact is on
    w             ()     the lateral offset used
    cone_margins  (2,)   d·(−n) − cos(atan μ_c) per contact
    margin        ()     min of cone_margins
    clear         ()     both contacts keep the vertex clearance
    feasible      ()     clear and margin ≥ 0
    """

    points: jnp.ndarray
    r: jnp.ndarray
    normals: jnp.ndarray
    edges: jnp.ndarray
    w: jnp.ndarray
    cone_margins: jnp.ndarray
    margin: jnp.ndarray
    clear: jnp.ndarray
    feasible: jnp.ndarray


# --------------------------------------------------------------------------
# polygons
# --------------------------------------------------------------------------


def box_polygon(a=0.5, b=0.4):
    """Rectangle with half-extents (a along body x, b along body y), CCW: ``geometry.box_corners``.

    Default: the 1.0 m × 0.8 m box; pushing along δ = 0 acts on its
    y = −b face (1.0 m wide).
    """
    a = jnp.asarray(a, dtype=jnp.result_type(float))
    b = jnp.asarray(b, dtype=a.dtype)
    return box_corners(jnp.stack([2 * a, 2 * b]))


def regular_polygon(n: int, radius=1.0, rotation=0.0):
    """Regular n-gon, CCW, vertex k at angle rotation + 2πk/n from body +x."""
    ang = rotation + 2.0 * math.pi * jnp.arange(n) / n
    return radius * jnp.stack([jnp.cos(ang), jnp.sin(ang)], axis=-1)


def _check_polygon(polygon):
    polygon = jnp.asarray(polygon)
    if polygon.ndim != 2 or polygon.shape[1] != 2 or polygon.shape[0] < 3:
        raise ValueError(f"polygon must have shape (N, 2) with N >= 3 (one unbatched polygon), got {polygon.shape}")
    if not jnp.issubdtype(polygon.dtype, jnp.floating):
        polygon = polygon.astype(jnp.result_type(float))
    p = concrete(polygon)
    if p is not None:
        q = np.roll(p, -1, axis=0)
        cross_edges = (q - p)[:, 0] * (np.roll(q, -1, axis=0) - q)[:, 1] - (q - p)[:, 1] * (np.roll(q, -1, axis=0) - q)[:, 0]
        scale = max(float(np.max(np.abs(p))), 1e-300) ** 2
        if np.any(cross_edges <= -1e-12 * scale):
            raise ValueError("polygon must be convex with vertices in counter-clockwise order")
        # G (the origin) strictly inside: every edge line has G on its inner side
        t = q - p
        n = np.stack([t[:, 1], -t[:, 0]], axis=-1)
        c = np.sum(n * p, axis=-1)
        if np.any(c <= 0):
            raise ValueError("polygon must contain its centre of mass G = (0, 0) strictly inside")
    return polygon


def edge_normals(polygon):
    """Outward unit normals (N, 2) and offsets c (N,) of the edges v_i → v_{i+1}.

    The polygon is {p : n_i·p ≤ c_i}.
    """
    polygon = _check_polygon(polygon)
    t = jnp.roll(polygon, -1, axis=0) - polygon
    n = jnp.stack([t[:, 1], -t[:, 0]], axis=-1)
    n = n / jnp.linalg.norm(n, axis=-1, keepdims=True)
    c = jnp.sum(n * polygon, axis=-1)
    return n, c


def _dot2(a, b):
    """a . b over the last axis of size 2, written out (no dot op: it fuses under vmap)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


def _rear_point(n, c, d, e, s):
    """Entry point (..., 2), edge index (...) and inward normal (..., 2) of the lines at offsets ``s`` (...).

    ``d``, ``e`` (..., 2): the motion frame's axes, one per line (a direction each, or one for all).
    """
    # The edges are few and their number static: a running maximum over them in elementwise
    # operations (first maximum kept, as argmax does) instead of argmax and a gather, which
    # batched over rollouts, candidates and directions make a slow reduction on a GPU.
    shape = jnp.broadcast_shapes(jnp.shape(s), jnp.shape(d)[:-1])
    best_t = jnp.full(shape, -jnp.inf, n.dtype)
    best_i = jnp.zeros(shape, jnp.int32)
    best_n = jnp.broadcast_to(-n[0], (*shape, 2))
    for k in range(n.shape[0]):
        nd = n[k, 0] * d[..., 0] + n[k, 1] * d[..., 1]  # _dot2(n[k], d)
        ne = n[k, 0] * e[..., 0] + n[k, 1] * e[..., 1]
        rear = nd < -_REAR_TOL
        b = jnp.where(rear, (c[k] - s * ne) / jnp.where(rear, nd, -1.0), -jnp.inf)
        take = b > best_t
        best_t = jnp.where(take, b, best_t)
        best_i = jnp.where(take, k, best_i)
        best_n = jnp.where(take[..., None], -n[k], best_n)
    return jnp.asarray(s)[..., None] * e + best_t[..., None] * d, best_i, best_n


class _RearEdge(NamedTuple):
    """One edge's terms of :func:`_rear_point` that do not depend on the offset, over a vector of directions."""

    ne: jax.Array  # n_k . e
    rear: jax.Array  # the edge faces backwards: n_k . d < -_REAR_TOL
    den: jax.Array  # n_k . d where it does, else -1
    margin: jax.Array  # the cone margin of a contact on it: (-n_k) . d - cos(atan mu_c)

    @classmethod
    def of(cls, n_k, d, e, cos_cone) -> _RearEdge:
        nd = n_k[0] * d[..., 0] + n_k[1] * d[..., 1]  # as in _rear_point
        rear = nd < -_REAR_TOL
        margin = (-n_k[0]) * d[..., 0] + (-n_k[1]) * d[..., 1] - cos_cone  # _dot2(-n_k, d) - cos_cone
        return cls(ne=n_k[0] * e[..., 0] + n_k[1] * e[..., 1], rear=rear, den=jnp.where(rear, nd, -1.0), margin=margin)


def _rear_hit(edges: list[_RearEdge], c, d, e, s):
    """``_rear_point``'s entry point (..., 2) at offsets ``s``, with the cone margin of its edge instead of the
    edge and its normal: the same running maximum over the edges, the edges' terms computed beforehand."""
    best_t = jnp.full(jnp.shape(s), -jnp.inf, c.dtype)
    best_m = edges[0].margin
    for k, edge in enumerate(edges):
        b = jnp.where(edge.rear, (c[k] - s * edge.ne) / edge.den, -jnp.inf)
        take = b > best_t
        best_t = jnp.where(take, b, best_t)
        best_m = jnp.where(take, edge.margin, best_m)
    return jnp.stack([s * e[..., 0] + best_t * d[..., 0], s * e[..., 1] + best_t * d[..., 1]], axis=-1), best_m


def _nearest_vertex_sq(polygon, *points):
    """The squared distance (...) from the nearest of ``points`` (each (..., 2)) to its nearest vertex, as a
    running minimum (see _rear_point)."""
    d2 = jnp.full(jnp.shape(points[0])[:-1], jnp.inf, polygon.dtype)
    for p_ in points:
        for k in range(polygon.shape[0]):
            d2 = jnp.minimum(d2, (p_[..., 0] - polygon[k, 0]) ** 2 + (p_[..., 1] - polygon[k, 1]) ** 2)
    return d2


def rear_contact(polygon, delta, s):
    """Entry point of the line at lateral offset ``s`` through the rear boundary.

    Returns (point (2,) body frame, edge index, inward normal (2,)).  ``s``
    is the motion-frame x (negative = left); it must be within the
    polygon's lateral extent.
    """
    polygon = _check_polygon(polygon)
    delta = scalar("delta", delta)
    s = scalar("s", s)
    n, c = edge_normals(polygon)
    e, d = motion_frame(delta)
    return _rear_point(n, c, d, e, s)


# --------------------------------------------------------------------------
# pushing points
# --------------------------------------------------------------------------


def _checked(polygon, mu_c, width_fraction, vertex_clearance, n_candidates):
    """The candidates' arguments checked: (polygon, mu_c, width_fraction, vertex_clearance)."""
    polygon = _check_polygon(polygon)
    mu_c = scalar("mu_c", mu_c).astype(polygon.dtype)
    width_fraction = scalar("width_fraction", width_fraction)
    vertex_clearance = scalar("vertex_clearance", vertex_clearance)
    if int(n_candidates) < 1:
        raise ValueError(f"n_candidates must be >= 1, got {n_candidates}")
    return polygon, mu_c, width_fraction, vertex_clearance


@traced_once
def _candidates(polygon, delta, mu_c, w, width_fraction, vertex_clearance, n_candidates):
    polygon, mu_c, width_fraction, vertex_clearance = _checked(polygon, mu_c, width_fraction, vertex_clearance, n_candidates)
    delta = scalar("delta", delta).astype(polygon.dtype)
    n, c = edge_normals(polygon)
    e, d = motion_frame(delta)
    lateral = _dot2(polygon, e)
    W = jnp.minimum(-jnp.min(lateral), jnp.max(lateral))
    if w is None:
        w_des = width_fraction * W
    else:
        w_des = jnp.clip(scalar("w", w), 0.0, W)
    grid = W * (jnp.arange(n_candidates, dtype=polygon.dtype) + 0.5) / n_candidates
    ws = jnp.concatenate([w_des[None].astype(polygon.dtype), grid])
    cos_cone = 1.0 / jnp.sqrt(1.0 + mu_c * mu_c)
    clearance = vertex_clearance * jnp.max(jnp.linalg.norm(polygon, axis=-1))

    def one(wk):
        pL, iL, nL = _rear_point(n, c, d, e, -wk)
        pR, iR, nR = _rear_point(n, c, d, e, wk)
        pts = jnp.stack([pL, pR])
        nrm = jnp.stack([nL, nR])
        mar = _dot2(nrm, d) - cos_cone
        clear = (jnp.sqrt(_nearest_vertex_sq(polygon, pL, pR)) >= clearance) & (wk > 0) & (wk < W)
        return pts, nrm, jnp.stack([iL, iR]), mar, clear

    pts, nrm, idx, mar, clear = jax.vmap(one)(ws)
    pair = jnp.min(mar, axis=-1)
    return {
        "ws": ws,
        "w_des": w_des,
        "W": W,
        "pts": pts,
        "nrm": nrm,
        "idx": idx,
        "mar": mar,
        "pair": pair,
        "clear": clear,
        "d": d,
        "e": e,
    }


class OffsetCandidates(NamedTuple):
    """Every candidate offset of :func:`offset_candidates` at one direction (K = 1 + n_candidates rows).

    ws            (K,)       the offsets: the desired one first, then the grid
    points        (K, 2, 2)  contact points (left, right), body frame
    normals       (K, 2, 2)  their inward unit normals, body frame
    edges         (K, 2)     the edges they are on
    cone_margins  (K, 2)     d·(−n) − cos(atan μ_c) per contact
    clear         (K,)       both contacts keep the vertex clearance and 0 < w < W
    W             ()         the lateral half-width available on both sides
    e, d          (2,)       the motion frame's axes in the body frame
    """

    ws: jax.Array
    points: jax.Array
    normals: jax.Array
    edges: jax.Array
    cone_margins: jax.Array
    clear: jax.Array
    W: jax.Array
    e: jax.Array
    d: jax.Array


def offset_candidates(
    polygon, delta, mu_c, w=None, width_fraction=0.5, vertex_clearance=0.02, n_candidates: int = 33
) -> OffsetCandidates:
    """The candidate offsets that :func:`pushing_points` chooses among, with their contacts and cone margins.

    For a selection rule of its own (``control.selection``); the arguments are ``pushing_points``'.
    """
    C = _candidates(polygon, delta, mu_c, w, width_fraction, vertex_clearance, n_candidates)
    return OffsetCandidates(
        ws=C["ws"],
        points=C["pts"],
        normals=C["nrm"],
        edges=C["idx"],
        cone_margins=C["mar"],
        clear=C["clear"],
        W=C["W"],
        e=C["e"],
        d=C["d"],
    )


def pushing_points(
    polygon, delta, mu_c, w=None, width_fraction=0.5, vertex_clearance=0.02, n_candidates: int = 33
) -> PushingPoints:
    """Two pushing points on the rear boundary for motion direction δ.

    Parameters
    ----------
    polygon : (N, 2) convex, CCW, body frame centred at G.
    delta : motion direction in the body frame, d = (−sin δ, cos δ).
    mu_c : pusher–object friction coefficient (cone half-angle atan μ_c).
    w : desired lateral offset (same units as polygon), or None for
        ``width_fraction · W``.
    vertex_clearance : minimum contact–vertex distance, as a fraction of
        the largest vertex radius.
    n_candidates : static size of the fallback grid of offsets.

    See the module docstring for the selection rule.  jit/vmap/grad-able
    (the gradient flows through the geometry of the chosen contacts).
    """
    C = _candidates(polygon, delta, mu_c, w, width_fraction, vertex_clearance, n_candidates)
    ok = C["clear"] & (C["pair"] >= 0)
    W = jnp.maximum(C["W"], 1e-30)
    score = jnp.where(ok, 2.0 - jnp.abs(C["ws"] - C["w_des"]) / W, jnp.where(C["clear"], C["pair"] - 4.0, -10.0))
    j = jnp.argmax(score)
    pts = C["pts"][j]
    r = jnp.stack([pts @ C["e"], pts @ C["d"]], axis=-1)
    mar = C["mar"][j]
    margin = jnp.min(mar)
    clear = C["clear"][j]
    return PushingPoints(
        points=pts,
        r=r,
        normals=C["nrm"][j],
        edges=C["idx"][j],
        w=C["ws"][j],
        cone_margins=mar,
        margin=margin,
        clear=clear,
        feasible=clear & (margin >= 0),
    )


def cone_margin(polygon, delta, mu_c, w=None, width_fraction=0.5, vertex_clearance=0.02, n_candidates: int = 33):
    """Best pair margin at δ: max over clear candidate offsets of min cone margin.

    A scalar constraint for a direction search: ≥ 0 ⇔ ``pushing_points``
    with the same arguments finds a feasible pair.  It is smooth in δ while
    the contacts stay on the same faces (cos(δ − ψ_face) − cos(atan μ_c))
    and jumps where the faces under the contacts change (as δ crosses a
    diagonal of the box).  −4 when no candidate is clear.
    """
    C = _candidates(polygon, delta, mu_c, w, width_fraction, vertex_clearance, n_candidates)
    return jnp.max(jnp.where(C["clear"], C["pair"], -4.0))


def cone_margins(
    polygon, deltas, mu_c, w=None, width_fraction=0.5, vertex_clearance=0.02, n_candidates: int = 33, unroll: bool = False
):
    """:func:`cone_margin` at each direction of ``deltas`` (G,), the same values, in a form that fuses.

    Mapping ``cone_margin`` over G directions holds all G × (1 + n_candidates) candidates' contacts,
    normals and margins in memory at once; here the candidate offsets are visited one at a time in a
    loop (the desired one, then the grid) with a running maximum, while the directions stay a vector.
    Each step is then one elementwise pass over the G directions.  Every value is computed by the same
    operations as in ``cone_margin`` (tests/test_contacts.py checks them to an ulp or so: XLA fuses the mapped form differently).

    For the direction search of eq. (22) (``choose_direction``'s ``GridConstraint``), whose 1440-point
    grid made this constraint most of a short rollout's time on a GPU (BENCHMARKS.md, "The direction
    search at the start").

    ``unroll``: the offsets' loop written out (static).  The same operations, the values to an ulp.  On a CPU
    the start 3-5x faster; on a GPU, where each trip of the loop is a kernel that reads every direction's
    terms from memory again, it was meant to fuse the search into one kernel, but it ran 15x slower and held
    12 KiB a rollout more (BENCHMARKS.md, "GPU: the direction search written out").
    ``run.direction_search = "unrolled"`` in a config.
    """
    polygon, mu_c, width_fraction, vertex_clearance = _checked(polygon, mu_c, width_fraction, vertex_clearance, n_candidates)
    deltas = jnp.asarray(deltas)
    if deltas.ndim != 1:
        raise ValueError(f"deltas must have shape (G,) (one unbatched grid of directions), got {deltas.shape}")
    deltas = deltas.astype(polygon.dtype)
    n, c = edge_normals(polygon)
    d = direction(deltas)  # (G, 2)
    e = jnp.stack([d[:, 1], -d[:, 0]], axis=-1)  # as motion_frame
    lateral = polygon[:, 0, None] * e[:, 0] + polygon[:, 1, None] * e[:, 1]  # (N, G), as _dot2(polygon, e)
    W = jnp.minimum(-jnp.min(lateral, axis=0), jnp.max(lateral, axis=0))
    if w is None:
        w_des = width_fraction * W
    else:
        w_des = jnp.clip(scalar("w", w), 0.0, W)
    w_des = w_des.astype(polygon.dtype)
    cos_cone = 1.0 / jnp.sqrt(1.0 + mu_c * mu_c)
    clearance = vertex_clearance * jnp.max(jnp.linalg.norm(polygon, axis=-1))

    # What the candidates' loop needs of each edge k depends on the direction alone, so it is computed once here,
    # not once per candidate offset: n_k.d and n_k.e, whether the edge faces backwards, and the cone margin of a
    # contact on it, (-n_k).d - cos(atan mu_c), which is ``_dot2(-n_k, d) - cos_cone`` as the mapped form computes
    # it from the chosen normal.  On a 2-core CPU the start 1.3x faster; on a GPU the loop's passes over memory are the
    # cost, not its arithmetic (BENCHMARKS.md, "the start's direction search").
    edges = [_RearEdge.of(n[k], d, e, cos_cone) for k in range(n.shape[0])]

    def step(k, best):
        grid_w = W * (jnp.asarray(k - 1).astype(polygon.dtype) + 0.5) / n_candidates
        wk = jnp.where(k == 0, w_des, grid_w)
        pL, mL = _rear_hit(edges, c, d, e, -wk)
        pR, mR = _rear_hit(edges, c, d, e, wk)
        pair = jnp.minimum(mL, mR)
        clear = (jnp.sqrt(_nearest_vertex_sq(polygon, pL, pR)) >= clearance) & (wk > 0) & (wk < W)
        return jnp.maximum(best, jnp.where(clear, pair, -4.0))

    start = jnp.full(deltas.shape, -jnp.inf, polygon.dtype)
    return jax.lax.fori_loop(0, 1 + int(n_candidates), step, start, unroll=True if unroll else None)


# --------------------------------------------------------------------------
# feasible direction intervals
# --------------------------------------------------------------------------


def face_direction_intervals(polygon, mu_c):
    """For each edge, the δ-interval in which both contacts fit on it.

    Edge i (v_i → v_{i+1}) with inward normal at angle ψ_i (−n_i = d(ψ_i))
    can host both contacts (for small enough w) iff the centre line through
    G along d leaves the polygon backwards through that edge's interior,
    δ ∈ (γ_i − π, γ_{i+1} − π) with γ_v the θ-like angle of vertex v,
    and its cone admits d, |δ − ψ_i| ≤ atan μ_c.  Returns
    ``(lo (N,), hi (N,), nonempty (N,))`` with lo, hi in radians (lo near
    ψ_i, not wrapped; hi may exceed π).

    Pairs that straddle a vertex (contacts on two edges) are not listed;
    for a rectangle this union is the whole feasible set (adjacent faces'
    normals are 90° apart), for other polygons use ``cone_margin ≥ 0``.
    """
    polygon = _check_polygon(polygon)
    mu_c = scalar("mu_c", mu_c).astype(polygon.dtype)
    n, _ = edge_normals(polygon)
    psi = jnp.arctan2(n[:, 0], -n[:, 1])
    gam = jnp.arctan2(-polygon[:, 0], polygon[:, 1])
    gam_next = jnp.roll(gam, -1)
    span = wrap(gam_next - gam)
    lo_rel = wrap(gam - math.pi - psi)
    hi_rel = lo_rel + span
    beta = jnp.arctan(mu_c)
    lo = psi + jnp.maximum(lo_rel, -beta)
    hi = psi + jnp.minimum(hi_rel, beta)
    return lo, hi, lo < hi


def box_direction_intervals(a, b, mu_c):
    """Closed form of ``face_direction_intervals`` for ``box_polygon(a, b)``.

    Faces in the order of ``box_polygon``'s edges: y = −b (ψ = 0), x = a
    (ψ = π/2), y = b (ψ = π), x = −a (ψ = −π/2).  Face f is feasible for
    |δ − ψ_f| ≤ min(atan μ_c, h_f) with h_f = atan(a/b) for the y-faces and
    atan(b/a) for the x-faces (the rear face switches where the centre
    line crosses a corner, i.e. as δ crosses a diagonal).  Returns (4, 2).
    """
    a = scalar("a", a)
    b = scalar("b", b)
    beta = jnp.arctan(scalar("mu_c", mu_c))
    psi = jnp.array([0.0, 0.5 * math.pi, math.pi, -0.5 * math.pi], dtype=beta.dtype)
    h = jnp.stack([jnp.arctan(a / b), jnp.arctan(b / a), jnp.arctan(a / b), jnp.arctan(b / a)])
    half = jnp.minimum(beta, h)
    return jnp.stack([psi - half, psi + half], axis=-1)
