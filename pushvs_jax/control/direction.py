"""The motion-direction choice of eq. (22).

Rotating the motion direction by delta inside the object changes alpha_bar
(and psi_bar = phi_bar - alpha_bar) but not rho_bar or phi_bar.  Eq. (22)
picks delta minimising the Lyapunov function V of eq. (31)-(32),

    V = rho_bar^2 / (2 k_rho) + k_phi (alpha_bar - phi_bar)^2 / (2 k_rho) + sin^2(alpha_bar) / 2,

subject to condition (21), |alpha_bar| <= pi/2 and |psi_bar| <= pi/2.  The
search is a dense grid over delta (jit- and vmap-friendly, no host loop)
refined by a parabola through the best grid point's neighbours.  Further
constraints enter as functions delta -> margin (>= 0 admissible), e.g. the
friction cones of the pushing points.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..geometry import wrap
from .contacts import edge_normals


class GridConstraint(NamedTuple):
    """A constraint margin (>= 0 admissible) with its evaluation over a whole grid of directions at once.

    ``at(delta)`` gives the margin at one direction (a scalar); ``over(deltas)`` the margins at the
    directions (G,), the same values as mapping ``at`` to float32 rounding, computed in a form that
    fuses (e.g. ``contacts.cone_margins``).  ``choose_direction`` evaluates its grid with ``over``
    instead of mapping ``at``; elsewhere the constraint is called as a function of delta.
    """

    at: Callable[[jax.Array], jax.Array]
    over: Callable[[jax.Array], jax.Array]

    def __call__(self, delta: jax.Array) -> jax.Array:
        return self.at(delta)


class DirectionChoice(NamedTuple):
    """delta: chosen direction (rad); feasible: any admissible delta exists;
    value: V at delta; alpha_bar, psi_bar: the state for that delta."""

    delta: jax.Array
    feasible: jax.Array
    value: jax.Array
    alpha_bar: jax.Array
    psi_bar: jax.Array


def lyapunov_form(k_rho, k_phi, rho_bar, alpha_bar, psi_bar):
    """V of eq. (31) with P of eq. (32), in terms of psi_bar = phi_bar - alpha_bar (the one home of the paper's V).

    V = (rho_bar^2 + k_phi psi_bar^2) / (2 k_rho) + sin^2(alpha_bar) / 2.
    """
    return (rho_bar**2 + k_phi * psi_bar**2) / (2 * k_rho) + 0.5 * jnp.sin(alpha_bar) ** 2


def lyapunov_value(k_rho, k_phi, rho_bar, alpha_bar, phi_bar):
    """V of eq. (31) with P of eq. (32) (``lyapunov_form``), psi_bar = phi_bar - alpha_bar wrapped to (-pi, pi]."""
    return lyapunov_form(k_rho, k_phi, rho_bar, alpha_bar, wrap(phi_bar - alpha_bar))


# Directions per pass of a GridConstraint over the grid: a batch of B rollouts holds its loop's
# arrays (per edge, per direction) at B x _GRID_BLOCK, not B x n_grid.
_GRID_BLOCK = 160


def _over_grid(c: GridConstraint, grid):
    n = grid.shape[0]
    if n <= _GRID_BLOCK or n % _GRID_BLOCK:
        return c.over(grid)
    return jax.lax.map(c.over, grid.reshape(n // _GRID_BLOCK, _GRID_BLOCK)).reshape(n)


def choose_direction(
    gains,
    rho_bar,
    alpha0_bar,
    phi_bar,
    constraints: Sequence[Callable[[jax.Array], jax.Array] | GridConstraint] = (),
    n_grid: int = 1440,
) -> DirectionChoice:
    """Eq. (22): the motion direction delta minimising V subject to (21) and extra constraints.

    Args:
      gains: anything with ``k_rho`` and ``k_phi`` attributes.
      rho_bar, phi_bar: the image state (independent of delta).
      alpha0_bar: alpha_bar for delta = 0 (alpha_bar(delta) = alpha0_bar + delta).
      constraints: functions of delta returning a margin, >= 0 when admissible (a ``GridConstraint``
        is evaluated over the grid in one pass).
      n_grid: grid points over [-pi, pi) (static).

    Returns:
      DirectionChoice; ``feasible`` is False when no delta is admissible (then
      delta is the least-infeasible grid point, for reporting only).
    """
    k_rho, k_phi = gains.k_rho, gains.k_phi
    dtype = jnp.result_type(rho_bar, alpha0_bar, phi_bar, jnp.float32)
    grid = jnp.linspace(-jnp.pi, jnp.pi, n_grid, endpoint=False, dtype=dtype)

    def bounds(delta):
        alpha = wrap(alpha0_bar + delta)
        psi = wrap(phi_bar - alpha)
        return jnp.minimum(jnp.pi / 2 - jnp.abs(alpha), jnp.pi / 2 - jnp.abs(psi))

    def margin(delta, among=constraints):
        m = bounds(delta)
        for c in among:
            m = jnp.minimum(m, c(delta))
        return m

    mapped = [c for c in constraints if not isinstance(c, GridConstraint)]
    whole = [c for c in constraints if isinstance(c, GridConstraint)]

    def value(delta):
        return lyapunov_value(k_rho, k_phi, rho_bar, wrap(alpha0_bar + delta), phi_bar)

    # The constraints' work per grid point is ~10^3 values (cone_margin's candidates),
    # so a batch of B rollouts would hold B x n_grid x 10^3 of them at once: at B ~ 2700
    # more than 2^32 elements, which one XLA GPU build was seen to compute wrongly
    # (rows past that index got garbage), and ~17 GB besides.  Mapping over the grid
    # in blocks keeps the intermediate at B x 16 x 10^3.
    # A GridConstraint is evaluated over the whole grid at once, in its fused form (on a GPU the
    # mapped cone margins were most of a short rollout's time: BENCHMARKS.md).
    m = jax.lax.map(lambda delta: margin(delta, mapped), grid, batch_size=16) if mapped else jax.vmap(bounds)(grid)
    for c in whole:
        m = jnp.minimum(m, _over_grid(c, grid))
    v = jax.vmap(value)(grid)
    ok = m >= 0
    feasible = jnp.any(ok)
    i = jnp.where(feasible, jnp.argmin(jnp.where(ok, v, jnp.inf)), jnp.argmax(m))
    # Parabolic refinement when both neighbours are admissible too.
    h = grid[1] - grid[0]
    im, ip = (i - 1) % n_grid, (i + 1) % n_grid
    v0, vm, vp = v[i], v[im], v[ip]
    den = vm - 2 * v0 + vp
    step = jnp.where(den > 0, 0.5 * (vm - vp) / jnp.where(den > 0, den, 1.0), 0.0)
    step = jnp.clip(step, -1.0, 1.0)
    cand = grid[i] + step * h
    use = feasible & ok[im] & ok[ip] & (margin(cand) >= 0) & (value(cand) <= v0)
    delta = jnp.where(use, cand, grid[i])
    alpha = wrap(alpha0_bar + delta)
    return DirectionChoice(delta=delta, feasible=feasible, value=value(delta), alpha_bar=alpha, psi_bar=wrap(phi_bar - alpha))


def face_normal_directions(polygon):
    """The motion directions delta (N,) that push each edge of a convex polygon along its inward normal.

    Edge i (vertices i -> i+1, counter-clockwise) with outward normal n_i is pushed
    along d = -n_i; delta is measured like theta, d = (-sin delta, cos delta), so
    delta_i = atan2(n_x, -n_y).  For the box's rear face (n = (0, -1)) delta = 0.
    """
    n, _ = edge_normals(polygon)
    return jnp.arctan2(n[:, 0], -n[:, 1])


def choose_face_direction(
    gains,
    rho_bar,
    alpha0_bar,
    phi_bar,
    polygon,
    constraints: Sequence[Callable[[jax.Array], jax.Array] | GridConstraint] = (),
    max_curvature=0.0,
) -> DirectionChoice:
    """Eq. (22) over the face normals only: the motion directions along which two robots can turn the object.

    Two non-holonomic robots whose contacts stick hold the object rigidly; the
    composite's centre of rotation must lie on both robots' axle lines.  With
    both robots heading along d, the axles are parallel, and they coincide
    only when the two contacts lie on one line perpendicular to d: a push
    along a face's normal (docs/mjx_plant.md).  So the candidates are the
    polygon's inward edge normals (``face_normal_directions``), each
    admissible under (21) and ``constraints`` (margins >= 0).

    Among the admissible ones, the choice minimises V (31) as (22) does, over
    those whose initial command (17)-(18) turns no sharper than
    ``max_curvature`` (|omega| / v, rad per unit of the similarity plane).
    If none does, it takes the admissible one whose initial command needs the
    least curvature: a law clipped at the bound for long drifts off the
    paths (17)-(18) would take (docs/mjx_plant.md, "The curvature limit").
    ``max_curvature`` <= 0: no curvature test, plain (22) over the faces.
    """
    k_rho, k_phi, k_alpha = gains.k_rho, gains.k_phi, gains.k_alpha
    cand = face_normal_directions(polygon)
    alpha = wrap(alpha0_bar + cand)
    psi = wrap(phi_bar - alpha)
    m = jnp.minimum(jnp.pi / 2 - jnp.abs(alpha), jnp.pi / 2 - jnp.abs(psi))
    for c in constraints:
        m = jnp.minimum(m, jax.vmap(c.at if isinstance(c, GridConstraint) else c)(cand))
    ok = m >= 0
    value = lyapunov_value(k_rho, k_phi, rho_bar, alpha, phi_bar)
    v = k_rho * rho_bar * jnp.cos(alpha)
    w = k_phi * phi_bar - k_alpha * alpha
    curv = jnp.abs(w) / jnp.maximum(v, jnp.finfo(v.dtype).tiny)
    kmax = jnp.asarray(max_curvature, curv.dtype)
    within = ok & ((kmax <= 0) | (curv <= kmax))
    feasible = jnp.any(ok)
    i_v = jnp.argmin(jnp.where(within, value, jnp.inf))
    i_c = jnp.argmin(jnp.where(ok, curv, jnp.inf))
    i = jnp.where(jnp.any(within), i_v, jnp.where(feasible, i_c, jnp.argmax(m)))
    delta = cand[i]
    return DirectionChoice(delta=delta, feasible=feasible, value=value[i], alpha_bar=alpha[i], psi_bar=psi[i])
