"""The ideal plant: the object moves like the paper's unicycle (15), pushed at the true contacts.

Each robot is a unicycle that touches the object at a contact point on its
rear boundary.  The robots' commanded speeds v_i, projected on the object's
motion direction (u_i = v_i cos e_i, e_i the robot's heading error), are the
speeds of the object's material points under the contacts; the object takes
the one rigid twist that matches both,

    omega_o = (u_R - u_L) / (r_Rx - r_Lx),     v_o = u_L - r_Lx omega_o,

and moves along its motion direction (no sideways slip: the paper's
non-holonomic assumption).  So the same commands drive this plant and the
MJX one, and the unknown scale k of eq. (16) acts as it would in reality:
the controller's r_bar = k r make omega_o = k omega, v_o = v.

The contacts slide along the faces: the robot's velocity relative to the
object's material point under it, projected on the face, moves the contact
(the x-term -r_y omega of eq. (14) plus the robot's own heading error).  A
contact that leaves its face is lost.

Its times carry the unknown scale k = 1/L of eq. (16): the controller's rho_bar
is in units of the object size L = sqrt(area) (0.894 m for the paper's box), so
v = k_rho rho_bar cos alpha_bar drives rho down at the rate k k_rho cos^2 alpha,
and the paper's pushes reach 1 % of rho_0 in 41-42 s where k = 1 (the box
scaled to L = 1 m) takes 46-47 s.  The contacts also drift along the faces (up
to 0.21 m in case0) while the controller keeps the r_bar it chose, so the object
turns k = 1.12 times the law's omega at the start and up to 1.65 times it (1.48
times the k-scaled model) once case0's contacts have slid; docs/ideal_plant.md
has the measurements.

A robot that cannot pull (``contact_semantics``):

* "strict" (the paper's reading): the loop never commands a negative speed; a
  robot asked to pull stops at its face, and the object's twist still matches
  both contact speeds (it pivots about the stopped robot).  The loop fails the
  rollout if that lasts.
* "regain": the robot drives back at its (negative) command and separates; each
  robot has a gap to its face.  A robot pushes when it touches its face and
  drives forward (u_i > 0).  Both push: the paper's twist above.  One pushes
  alone: the object takes the twist of a single pusher on an ellipsoidal limit
  surface, v_o = u_i / (1 + r_ix^2 / c^2), omega_o = r_ix v_o / c^2, with c the
  mean distance of the box's footprint from G (``friction_radius``), unless the
  other, touching robot blocks the motion (the object's point under it would
  move back faster than it retreats), when both contacts hold again.  None
  pushes: the object stays (quasi-static).  A separated robot closes its gap at
  its own speed less the object's under it, and pushes again on touching.  The
  contact is lost only when it slid off its face or stayed separated farther
  than ``settings.max_gap`` or longer than ``settings.max_gap_frames``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..failures import Failure
from ..geometry import direction, motion_frame, norm, rot2, to_motion_frame
from .plant import Plant


class IdealState(NamedTuple):
    """pose: (3,) object x, y (m), body angle (rad, 0 at the target).
    heading: (2,) robots' headings (rad, like theta), left then right.
    r: (2, 2) true contact points in the motion frame (m): (x right of d, y along d).
    gap: (2,) each robot's distance behind its face along d (m; "regain" only, None: touching).
    separated_s: (2,) how long each robot has been separated without a break (s; "regain" only)."""

    pose: jax.Array
    heading: jax.Array
    r: jax.Array
    gap: jax.Array | None = None
    separated_s: jax.Array | None = None


class Faces(NamedTuple):
    """The face under each contact, in the motion frame: start a (2, 2), unit tangent t (2, 2), length (2,)."""

    a: jax.Array
    t: jax.Array
    length: jax.Array


def faces_of(polygon, edges, delta):
    """The contact faces (polygon edges ``edges``) expressed in the motion frame."""
    n = polygon.shape[0]
    a = to_motion_frame(delta, polygon[edges])
    b = to_motion_frame(delta, polygon[(edges + 1) % n])
    length = jnp.sqrt(jnp.sum((b - a) ** 2, axis=-1))
    return Faces(a=a, t=(b - a) / length[:, None], length=length)


def robot_poses(state: IdealState, delta, radius):
    """World (x, y, heading) of both robots: centres a radius behind their contacts (and their gaps, "regain")."""
    e, d = motion_frame(delta)
    behind = state.r[:, 1:] if state.gap is None else state.r[:, 1:] - state.gap[:, None]
    body = state.r[:, :1] * e + behind * d
    contact = body @ rot2(state.pose[2]).T + state.pose[:2]
    centre = contact - radius * direction(state.heading)
    return jnp.concatenate([centre, state.heading[:, None]], axis=1)


class StepInfo(NamedTuple):
    v_obj: jax.Array
    w_obj: jax.Array
    on_face: jax.Array  # (2,) contacts still on their faces
    touching: jax.Array  # (2,) the robot touches its face (gap 0)


def friction_radius(box) -> jax.Array:
    """c (m): the mean distance of the box's footprint (width box[0], depth box[1]) from its centre, on a 16 x 16 grid.

    c = m_max / f_max of a uniformly supported rectangle, the ratio an ellipsoidal limit surface uses.
    """
    g = (jnp.arange(16, dtype=jnp.asarray(box).dtype) + 0.5) / 16 - 0.5
    x, y = jnp.meshgrid(g * box[0], g * box[1])
    return jnp.mean(jnp.sqrt(x**2 + y**2))


def polygon_friction_radius(polygon) -> float:
    """c (m) of a uniformly supported convex polygon (vertices (V, 2) about its centroid): the mean distance of
    its area from G, the ratio ``friction_radius`` gives a box.  Config time, in float64: the mean over the
    cells of a 256 x 256 grid on the bounding box whose centres fall inside (to about 0.1 % of c)."""
    a = np.asarray(polygon, np.float64)
    lo, hi = a.min(axis=0), a.max(axis=0)
    g = (np.arange(256) + 0.5) / 256
    x, y = np.meshgrid(lo[0] + g * (hi[0] - lo[0]), lo[1] + g * (hi[1] - lo[1]))
    inside = np.ones(x.shape, bool)
    for (x0, y0), (x1, y1) in zip(a, np.roll(a, -1, axis=0), strict=True):
        inside &= (x1 - x0) * (y - y0) - (y1 - y0) * (x - x0) >= 0.0  # left of every counter-clockwise edge
    return float(np.mean(np.hypot(x[inside], y[inside])))


class Twist(NamedTuple):
    v: jax.Array  # the object's speed along d (m/s)
    w: jax.Array  # its turn rate (rad/s)
    active: jax.Array  # (2,) the contacts that hold (their gap stays 0)


def two_contact_twist(u, rx) -> tuple[jax.Array, jax.Array]:
    """The paper's rigid twist matching both contacts' speeds u (2,) along d at their x-offsets rx (2,)."""
    span = rx[1] - rx[0]
    span = jnp.where(jnp.abs(span) > 1e-9, span, 1e-9)
    w = (u[1] - u[0]) / span
    return u[0] - rx[0] * w, w


def regain_twist(u, rx, touching, c2) -> Twist:
    """The object's twist when each robot pushes only while it touches its face and drives forward (module doc)."""
    pushing = touching & (u > 0)
    v2, w2 = two_contact_twist(u, rx)

    def alone(i: int, j: int) -> tuple[jax.Array, jax.Array, jax.Array]:
        v = u[i] / (1 + rx[i] ** 2 / c2)
        w = rx[i] * v / c2
        blocked = touching[j] & (v + w * rx[j] < u[j])  # the object would move back into robot j
        return jnp.where(blocked, v2, v), jnp.where(blocked, w2, w), blocked

    vl, wl, bl = alone(0, 1)
    vr, wr, br = alone(1, 0)
    both = pushing[0] & pushing[1]
    only_l = pushing[0] & ~pushing[1]
    only_r = pushing[1] & ~pushing[0]
    v = jnp.where(both, v2, jnp.where(only_l, vl, jnp.where(only_r, vr, 0.0)))
    w = jnp.where(both, w2, jnp.where(only_l, wl, jnp.where(only_r, wr, 0.0)))
    active = jnp.stack([both | only_l | (only_r & br), both | only_r | (only_l & bl)])
    return Twist(v=v, w=w, active=active)


def ideal_step(state: IdealState, delta, speed, turn, faces: Faces, dt, pivot_y=0.0, c2=None) -> tuple[IdealState, StepInfo]:
    """Advance the plant by dt under robot speeds ``speed`` (2,) and turn rates ``turn`` (2,).

    ``pivot_y`` (m): the motion-frame y of the object's non-holonomic point P = G + pivot_y d,
    the point that moves along d (0: G, the paper's (15); the mean of ``state.r[:, 1]``: the
    contact line, where sticking pushers hold the object sideways).  G then moves sideways at
    pivot_y * omega (to the right of d), and the material points under contacts on that line
    have no sideways velocity.

    ``c2`` (m^2): None = "strict", the object's twist always matches both robots (the paper's
    model); a number = "regain", c^2 of ``friction_radius``: robots separate and push again
    (module doc; ``state.gap`` and ``state.separated_s`` evolve).
    """
    theta_m = state.pose[2] + delta
    e = state.heading - theta_m
    u = speed * jnp.cos(e)
    r = state.r
    gap = jnp.zeros_like(u) if state.gap is None else state.gap
    if c2 is None:
        v_o, w_o = two_contact_twist(u, r[:, 0])
        active = jnp.ones((2,), bool)
    else:
        tw = regain_twist(u, r[:, 0], gap <= 0, c2)
        v_o, w_o, active = tw.v, tw.w, tw.active
    pivot_y = jnp.asarray(pivot_y, r.dtype)
    mid = theta_m + 0.5 * w_o * dt
    e_mid, d_mid = motion_frame(mid)  # e: x of the motion frame (right of d)
    pos = state.pose[:2] + (v_o * d_mid + pivot_y * w_o * e_mid) * dt
    pose = jnp.concatenate([pos, state.pose[2:] + w_o * dt])
    # Contact drift: relative velocity of each robot w.r.t. the material point under it.
    v_robot = speed[:, None] * jnp.stack([-jnp.sin(e), jnp.cos(e)], axis=1)
    v_point = jnp.stack([-w_o * (r[:, 1] - pivot_y), v_o + w_o * r[:, 0]], axis=1)
    slide = jnp.sum((v_robot - v_point) * faces.t, axis=1)
    r_new = r + (slide * dt)[:, None] * faces.t
    s = jnp.sum((r_new - faces.a) * faces.t, axis=1)
    on_face = (s >= 0) & (s <= faces.length)
    if c2 is None:
        new = IdealState(pose=pose, heading=state.heading + turn * dt, r=r_new, gap=state.gap, separated_s=state.separated_s)
        return new, StepInfo(v_obj=v_o, w_obj=w_o, on_face=on_face, touching=jnp.ones((2,), bool))
    # The gap opens at the object's speed under the robot less the robot's own, along d.
    gap_new = jnp.where(active, 0.0, jnp.maximum(gap + (v_o + w_o * r[:, 0] - u) * dt, 0.0))
    sep = jnp.zeros_like(u) if state.separated_s is None else state.separated_s
    sep_new = jnp.where(gap_new > 0, sep + dt, 0.0)
    new = IdealState(pose=pose, heading=state.heading + turn * dt, r=r_new, gap=gap_new, separated_s=sep_new)
    return new, StepInfo(v_obj=v_o, w_obj=w_o, on_face=on_face, touching=gap_new <= 0)


def make_plant(p, settings, start, delta, pp_true, faces: Faces) -> Plant:
    """The ideal plant behind the loop's ``Plant`` interface (``run.backend = "ideal"``).

    Args:
      p: the rollout's RolloutParams (the box's footprint under "regain"; the ideal plant has no physics parameters).
      settings: the LoopSettings (``substeps``, ``dt``, ``ideal_pivot``, ``robot_radius``, ``contact_semantics``,
        ``max_gap``, ``max_gap_frames``).
      start: (3,) the object's start pose.
      delta: the motion direction (rad, body frame).
      pp_true: the true contacts (control.PushingPoints on the true box).
      faces: the faces under the contacts (``faces_of``).
    """
    regain = settings.contact_semantics == "regain"
    zeros = jnp.zeros((2,), start.dtype)
    state0 = IdealState(
        pose=start,
        heading=jnp.full((2,), start[2] + delta),
        r=pp_true.r,
        gap=zeros if regain else None,
        separated_s=zeros if regain else None,
    )
    r0 = pp_true.r
    on_contact_line = settings.ideal_pivot == "contact_line"
    c2 = (polygon_friction_radius(settings.polygon) if settings.polygon else friction_radius(p.box)) ** 2 if regain else None
    max_separated_s = settings.max_gap_frames * settings.substeps * settings.dt

    def step(state, speed, turn):
        def sub(c, _):
            pl, onf = c
            # The non-holonomic point: G (the paper's (15)) or the line of the two (current) contacts.
            pivot = jnp.mean(pl.r[:, 1]) if on_contact_line else 0.0
            nxt, info = ideal_step(pl, delta, speed, turn, faces, settings.dt, pivot_y=pivot, c2=c2)
            return (nxt, onf & info.on_face), None

        (state_n, on_face), _ = jax.lax.scan(sub, (state, jnp.ones((2,), bool)), None, length=settings.substeps)
        # A contact that slid off its face is lost at once; under "regain" also one separated too far or too long.
        lost = ~jnp.all(on_face)
        if regain:
            lost = lost | jnp.any(state_n.gap > settings.max_gap) | jnp.any(state_n.separated_s > max_separated_s + 1e-9)
            on_face = on_face & (state_n.gap <= 0)
        code = jnp.where(lost, Failure.CONTACT_LOST, Failure.NONE).astype(jnp.int32)
        return state_n, on_face, code

    return Plant(
        state0=state0,
        step=step,
        object_pose=lambda s: s.pose,
        robot_poses=lambda s: robot_poses(s, delta, settings.robot_radius),
        drift=lambda s: jnp.max(norm(s.r - r0, axis=1)),
    )
