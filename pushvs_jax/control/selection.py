"""Pushing points chosen with the direction: the face, the two contacts and δ together, by a margin.

The default rule (``control.pushing_points = "offset"``) chooses δ by (22) under the friction cones and then
puts the contacts at a fixed fraction of the available half-width (``contacts.pushing_points``).  This
module's rule (``"margin"``) scores every pair (δ, w) of a grid of directions and the candidate offsets of
``contacts.offset_candidates`` at the start state, and takes the best pair; the face (or the two faces) is the
one the contacts' lines enter through (the rear boundary at δ), so it follows from (δ, w).

The margins of a pair (each dimensionless, 1 at best, ≥ 0 when the requirement holds)
-----------------------------------------------------------------------------------
``cone``  (2,)  each contact's friction-cone margin d·(−n) − cos β over its largest value 1 − cos β
                (β = atan μ_c: 1 for a push along the face's normal, 0 at the cone's edge).
``rate``  ()    the turning rate two pushing robots can give the object, against what the law asks at the
                start.  With both robots pushing (speeds ≥ 0) the object turns at most |ω| ≤ v / r, r = ‖r_L‖
                for ω > 0 else ‖r_R‖ ((23)-(24)); the law (17)-(18) asks, at the start state and this δ,
                v0 = k_ρ ρ̄ cos ᾱ, ω0 = k_φ φ̄ − k_α ᾱ, so  rate = 1 − r |ω0| / v0  (the fraction of the
                capacity left; < 0: a robot would have to pull at once).
``room``  (2,)  the turn the contacts' faces allow.  While the object turns, the material point under a
                robot heading along d moves across d at −r_y ω (the x-term of (14)), so each contact slides
                along its edge (tangent t) by r_y (t·e) Δφ over a net turn Δφ; to reach the target the object
                turns by Δφ = −φ̄ (φ̄ its orientation error, measured like θ).  room = 1 − |slide| / (the
                contact's distance along its edge to the end it slides toward); < 0: it slides off its face.
                This is the net turn only: the paths of (17)-(18) may overshoot, and the heading lag of (28)
                adds slide, so room ≥ 0 is necessary, not sufficient.

``margin = min(cone_L, cone_R, rate, room_L, room_R)`` (the cone terms only with ``cones``).

The score (lexicographic, best first)
-------------------------------------
1. *admissible*: (21) holds at δ, both contacts are clear of the vertices (``offset_candidates``), the offset
   is at least ``min_offset`` (two robots of finite width cannot both stand nearer the centre line; the
   margins above favour a narrow stance, ``rate`` and ``room`` both grow as w shrinks), and, with ``cones``,
   both cone margins are ≥ 0.  No admissible pair: ``feasible`` is False (the loop's
   NO_FEASIBLE_PUSHING_POINTS; never an exception under ``jit``);
2. ``margin ≥ min_margin`` (``control.min_margin``, default 0.2: ``room`` and ``rate`` leave out the paths'
   overshoot and the heading lag, and least V alone would settle on the boundary margin = 0);
3. among the pairs of rule 2: the least V (31) at δ, the objective of (22) (V depends on δ only);
   if no admissible pair meets rule 2: the largest margin instead (the pair closest to making the turn);
4. at the chosen δ: the largest margin.  Or, with ``widest`` (``control.margin_stance = "wide"``): the widest
   admissible offset (rule 1) up to that fraction of the half-width.  The margins above credit a narrow stance
   (rate and room grow as w shrinks), which suits sliding contacts; sticking contacts turn the object by the
   robots' lever and lose contact when narrow (docs/shapes.md), and they do not slide along the face.

Why lexicographic and not a weighted sum: the requirements are of different kinds (the cones and (21) are
hard; ``rate`` and ``room`` predict a lost contact; V measures the manoeuvre), a weight between them would
have no unit to be set in, and the paper's (22) stays what it is whenever a pair meets every margin.  The
directions are a grid (1440 by default, 0.25°) without (22)'s parabolic refinement: the contacts change
with δ, and the grid point is the pair that was scored.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..geometry import wrap
from .contacts import offset_candidates
from .direction import lyapunov_value

__all__ = ["PairMargins", "PushingChoice", "choose_pushing", "pair_margins"]

N_GRID = 1440


class PairMargins(NamedTuple):
    """The margins of every candidate offset at one direction (K candidates; see the module docstring)."""

    ws: jax.Array  # (K,) the offsets (the requested one first)
    W: jax.Array  # () the available half-width
    cone: jax.Array  # (K, 2) normalised cone margins
    rate: jax.Array  # (K,) the turning-rate margin of (23) at the start command
    room: jax.Array  # (K, 2) the face room left after the net turn
    margin: jax.Array  # (K,) the min of the above (cones only with ``cones``)
    admissible: jax.Array  # (K,) rule 1
    tier: jax.Array  # (K,) int32: 2 admissible with margin >= min_margin, 1 admissible, 0 not
    score: jax.Array  # (K,) 10 · tier + the margin clipped to [-4, 1] (so the tiers never overlap)
    value: jax.Array  # () V (31) at this direction


class PushingChoice(NamedTuple):
    """The pair (δ, w) ``choose_pushing`` takes and its margins."""

    delta: jax.Array  # the motion direction (rad, the polygon's frame)
    w: jax.Array  # the lateral offset (units of the polygon)
    width_fraction: jax.Array  # w / W, W the half-width available at delta
    feasible: jax.Array  # an admissible pair exists
    value: jax.Array  # V (31) at delta
    margin: jax.Array  # min of the margins below
    cone: jax.Array  # (2,)
    rate: jax.Array
    room: jax.Array  # (2,)
    tier: jax.Array  # 2: margin >= min_margin; 1: admissible only; 0: nothing admissible


def _on_edge(polygon, edges, points):
    """(start vertex, unit tangent, length) of each contact's edge; a running selection (no gather, see contacts)."""
    n = polygon.shape[0]
    a = jnp.zeros(points.shape, polygon.dtype)
    b = jnp.zeros(points.shape, polygon.dtype)
    for k in range(n):
        on = (edges == k)[..., None]
        a = jnp.where(on, polygon[k], a)
        b = jnp.where(on, polygon[(k + 1) % n], b)
    length = jnp.sqrt(jnp.sum((b - a) ** 2, axis=-1))
    return a, (b - a) / jnp.maximum(length, jnp.finfo(polygon.dtype).tiny)[..., None], length


def pair_margins(
    gains,
    rho_bar,
    alpha0_bar,
    phi_bar,
    polygon,
    mu_c,
    delta,
    w,
    cones: bool = True,
    min_offset=0.0,
    min_margin=0.0,
    vertex_clearance=0.02,
    n_candidates: int = 33,
) -> PairMargins:
    """The margins of the offset ``w`` (first row) and the candidate grid at the direction ``delta``.

    Args:
      gains: with ``k_rho``, ``k_alpha``, ``k_phi``.
      rho_bar, alpha0_bar, phi_bar: the start state (alpha0_bar for delta = 0, as ``choose_direction``).
      polygon: (N, 2) the object's outline (units of L), counter-clockwise about G.
      mu_c: the friction coefficient the cones are checked with.
      delta, w: the direction and the first candidate offset (clipped to [0, W]).
      cones: the cone margins take part (``control.friction_cones``).
      min_offset: the least admissible offset (units of the polygon).
      min_margin: the margin of rule 2 (tier 2).
    """
    dtype = polygon.dtype
    C = offset_candidates(polygon, delta, mu_c, w=w, vertex_clearance=vertex_clearance, n_candidates=n_candidates)
    alpha = wrap(alpha0_bar + delta)
    m21 = jnp.minimum(jnp.pi / 2 - jnp.abs(alpha), jnp.pi / 2 - jnp.abs(wrap(phi_bar - alpha)))
    tiny = jnp.finfo(dtype).tiny
    mu = jnp.asarray(mu_c, dtype)
    cone_full = 1.0 - 1.0 / jnp.sqrt(1.0 + mu * mu)
    cone = C.cone_margins / jnp.maximum(cone_full, tiny)
    # The start command (17)-(18) at G and its turn against the capacity (23)-(24).
    v0 = gains.k_rho * rho_bar * jnp.cos(alpha)
    w0 = gains.k_phi * phi_bar - gains.k_alpha * alpha
    rx = C.points @ C.e
    ry = C.points @ C.d
    r_norm = jnp.sqrt(rx * rx + ry * ry)  # (K, 2)
    r24 = jnp.where(w0 > 0, r_norm[:, 0], r_norm[:, 1])
    rate = jnp.where(v0 > 0, 1.0 - r24 * jnp.abs(w0) / jnp.maximum(v0, tiny), -4.0)
    # The slide along each contact's edge over the net turn -phi_bar.
    a, t, length = _on_edge(polygon, C.edges, C.points)
    s = jnp.sum((C.points - a) * t, axis=-1)
    slide = ry * (t @ C.e) * (-phi_bar)
    room_len = jnp.where(slide > 0, length - s, s)
    room = 1.0 - jnp.abs(slide) / jnp.maximum(room_len, tiny)
    terms = [rate, jnp.min(room, axis=-1)] + ([jnp.min(cone, axis=-1)] if cones else [])
    margin = jnp.min(jnp.stack(terms), axis=0)
    pair_cone = jnp.min(C.cone_margins, axis=-1)
    admissible = C.clear & (C.ws >= min_offset) & (m21 >= 0)
    infeasible_by = jnp.where(C.clear, m21, -4.0)
    if cones:
        admissible = admissible & (pair_cone >= 0)
        infeasible_by = jnp.minimum(infeasible_by, pair_cone)
    tier = jnp.where(admissible, jnp.where(margin >= min_margin, 2, 1), 0)
    score = 10.0 * tier + jnp.clip(jnp.where(admissible, margin, infeasible_by), -4.0, 1.0)
    value = lyapunov_value(gains.k_rho, gains.k_phi, rho_bar, alpha, phi_bar)
    return PairMargins(C.ws, C.W, cone, rate, room, margin, admissible, tier.astype(jnp.int32), score, value)


def choose_pushing(
    gains,
    rho_bar,
    alpha0_bar,
    phi_bar,
    polygon,
    mu_c,
    directions=None,
    cones: bool = True,
    min_offset=0.0,
    min_margin=0.0,
    vertex_clearance=0.02,
    n_candidates: int = 33,
    widest=None,
) -> PushingChoice:
    """The direction and the two pushing points together, by the score of the module docstring.

    Args:
      directions: the directions scored, (M,) (static length); None: ``N_GRID`` over [-pi, pi).
      widest: None: rule 4 as the module docstring says (the largest margin at the chosen delta).  A fraction
        f in (0, 1]: at the chosen delta, the widest admissible offset (rule 1) up to f of the half-width instead,
        if there is one (``control.margin_stance = "wide"``, for sticking contacts; the module docstring); else
        rule 4.  The direction does not depend on it (rules 1-3 score the best pair per delta).
      the others: as ``pair_margins`` (the first candidate offset is ``min_offset`` itself).

    Returns:
      PushingChoice; ``feasible`` False when no pair is admissible (then the pair least far from it,
      for reporting only).
    """
    polygon = jnp.asarray(polygon)
    dtype = polygon.dtype
    if directions is None:
        directions = jnp.linspace(-jnp.pi, jnp.pi, N_GRID, endpoint=False, dtype=dtype)
    directions = jnp.asarray(directions, dtype)
    w_min = jnp.asarray(min_offset, dtype)

    def at(delta):
        return pair_margins(
            gains,
            rho_bar,
            alpha0_bar,
            phi_bar,
            polygon,
            mu_c,
            delta,
            w_min,
            cones,
            w_min,
            min_margin,
            vertex_clearance,
            n_candidates,
        )

    def best(delta):
        m = at(delta)
        j = jnp.argmax(m.score)
        return m.score[j], m.tier[j], m.value

    # Blocks of 16 directions, as choose_direction: the candidates' work per direction is ~10^3 values.
    score, tier, value = jax.lax.map(best, directions, batch_size=16)
    top = jnp.max(tier)
    k = jnp.where(top == 2, jnp.argmin(jnp.where(tier == 2, value, jnp.inf)), jnp.argmax(score))
    delta = directions[k]
    m = at(delta)
    j = jnp.argmax(m.score)
    if widest is not None:
        wide = m.admissible & (m.ws <= jnp.asarray(widest, dtype) * m.W)
        j = jnp.where(jnp.any(wide), jnp.argmax(jnp.where(wide, m.ws, -jnp.inf)), j)
    return PushingChoice(
        delta=delta,
        w=m.ws[j],
        width_fraction=m.ws[j] / jnp.maximum(m.W, jnp.finfo(dtype).tiny),
        feasible=top >= 1,
        value=m.value,
        margin=m.margin[j],
        cone=m.cone[j],
        rate=m.rate[j],
        room=m.room[j],
        tier=top.astype(jnp.int32),
    )
