"""The MJX plant behind the loop's plant interface (``run.backend = "mjx"``; ``sim.plant`` registers it by name).

Per rollout, the base model gets that rollout's friction values, box size (a
prism's mesh, ``settings.polygon`` and ``polygon_height``, is fixed) and mass and actuator limits (``mjx_plant.with_params``; under the loop's vmap
this is the batched model), the box and the robots are put at their contacts,
and each camera frame runs ``n_physics_steps`` physics steps under the held
commands.  The robots' speed limit is the configured one capped at
``settings.mjx_speed_cap`` (quasi-static pushing: inertia stays negligible).
The floor friction acts where ``settings.mjx_support`` says (``mjx_plant.Support``:
"corners", MJX's corner contacts, or "distributed", ``settings.mjx_support_grid``
points per side of the bottom face).

Failures from the physics, checked at every camera frame:
contact lost, by ``settings.contact_semantics``: "strict" (the paper's
reading: the loop never sends a negative speed), a robot's bumper more than
``CONTACT_GAP`` from the box for longer than the grace time; "regain" (the
loop sends signed speeds: a robot asked to pull drives back and separates,
and pushes again when it drives forward onto its face), a contact that cannot
be regained: the bumper's tip slid off its face (beyond the face's ends), or
farther than ``settings.max_gap`` behind it, or separated (more than
``CONTACT_GAP`` from the box) for more than ``settings.max_gap_frames``
consecutive camera frames;
sliding (the box's lateral speed over its forward speed beyond
``SLIDE_RATIO`` while it moves, for longer than the same grace time: a
start-up transient is no failure), penetration beyond ``PENETRATION_TOL``,
tipping, and NaN; ranked by ``failures.MJX_PRIORITY`` (cause before consequence).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco

from .. import paper
from ..control.contacts import edge_normals
from ..failures import MJX_PRIORITY, Failure, first_failure
from ..geometry import direction, norm, rot2
from . import mjx_plant as M
from .mjx_plant import MjxState
from .plant import Plant

SLIDE_RATIO = 0.3  # |lateral| / forward speed of the box beyond which it no longer moves like a unicycle
SLIDE_MIN_SPEED = 0.02  # m/s: below this forward speed the ratio is not meaningful
PENETRATION_TOL = 0.02  # m
CONTACT_GAP = 0.005  # m: a robot's bumper farther than this from the box is out of contact
QUASI_STATIC_SPEED = paper.MJX_SPEED_CAP  # m/s: the default of LoopSettings.mjx_speed_cap
MAX_ACCEL = 0.5  # m/s^2: the robots ramp their speed (quasi-static pushing, no impacts)


def base_mj_model(polygon: tuple[tuple[float, float], ...] = (), height: float = 0.0) -> mujoco.MjModel:
    """The host-side MjModel (numpy); converted to an MJX model inside each trace.

    polygon: () the XML's box; else the prism of that top face (body frame about G) and ``height`` (m): the box
    geom becomes a convex mesh (``mjx_plant.add_prism``).

    One object per scene, however it is asked for: the box's model is the same object whether called with no
    argument or with the box's settings (``()``, ``0.0``), so a change made to it (a test's solver options, say)
    reaches every rollout that uses it.
    """
    if not polygon:
        return _box_model()
    return _prism_model(tuple((float(x), float(y)) for x, y in polygon), float(height))


@functools.cache
def _box_model() -> mujoco.MjModel:
    return M.load_model()


@functools.cache
def _prism_model(polygon: tuple[tuple[float, float], ...], height: float) -> mujoco.MjModel:
    return M.load_model(polygon=polygon, box_size=(0.0, 0.0, height))


def n_physics_steps(camera_dt: float) -> int:
    """Physics steps per camera frame of ``camera_dt`` seconds (at least one)."""
    return max(1, round(camera_dt / float(base_mj_model().opt.timestep)))


class Outline(NamedTuple):
    """The object's outline as the failure checks see it (body frame), for bumper tips (2, 2).

    gaps(tip) -> (2,)                   distance of each tip from the outline (2-D; < 0 inside)
    face_coords(tip) -> ((2,), (2,))    per robot: the tip's distance behind its face along the face's outward
                                        normal (m, > 0 separated), and how far beyond the face's nearer end it
                                        is along the face (m, > 0 slid off); each robot's face is the one its
                                        start contact is on
    """

    gaps: Callable[[jax.Array], jax.Array]
    face_coords: Callable[[jax.Array], tuple[jax.Array, jax.Array]]


def box_outline(half, c0) -> Outline:
    """The box's outline (half sizes (2,)); the faces of the start contacts c0 (2, 2)."""
    # Each robot's face, from its start contact: the body axis it is most "out" along, and the side.
    on_x = jnp.abs(c0[:, 0]) / half[0] >= jnp.abs(c0[:, 1]) / half[1]
    normal_axis = jnp.where(on_x, 0, 1)
    side = jnp.sign(jnp.take_along_axis(c0, normal_axis[:, None], axis=1)[:, 0])

    def gaps(tip):
        q = jnp.abs(tip) - half
        outside = jnp.sqrt(jnp.sum(jnp.maximum(q, 0.0) ** 2, axis=1))
        return outside + jnp.minimum(jnp.max(q, axis=1), 0.0)

    def face_coords(tip):
        normal = jnp.take_along_axis(tip, normal_axis[:, None], axis=1)[:, 0]
        along = jnp.take_along_axis(tip, (1 - normal_axis)[:, None], axis=1)[:, 0]
        return side * normal - half[normal_axis], jnp.abs(along) - half[1 - normal_axis]

    return Outline(gaps, face_coords)


def prism_outline(shape: M.Prism, c0) -> Outline:
    """A prism's outline (``mjx_plant.prism``); the faces of the start contacts c0 (2, 2) (``mjx_plant.prism_faces``)."""
    a = jnp.asarray(shape.outline, c0.dtype)
    b = jnp.roll(a, -1, axis=0)
    n, c = edge_normals(a)
    length = norm(b - a, axis=1)
    t = (b - a) / length[:, None]
    _, edge = M.prism_faces(shape, c0)

    def gaps(tip):
        inside = jnp.max(tip @ n.T - c, axis=1)  # < 0 inside: minus the distance to the nearest edge line
        s = jnp.clip(jnp.einsum("pvi,vi->pv", tip[:, None, :] - a[None], t), 0.0, length)
        outside = jnp.min(norm(tip[:, None, :] - a[None] - s[..., None] * t[None], axis=2), axis=1)
        return jnp.where(inside > 0, outside, inside)

    def face_coords(tip):
        behind = jnp.sum(tip * n[edge], axis=1) - c[edge]
        s = jnp.sum((tip - a[edge]) * t[edge], axis=1)
        return behind, jnp.maximum(-s, s - length[edge])

    return Outline(gaps, face_coords)


def make_plant(p, settings, start, delta, pp_true, faces) -> Plant:
    """The MJX plant of one rollout (the arguments of ``sim.plant.PlantFactory``; ``faces`` unused)."""
    mj = base_mj_model(settings.polygon, settings.polygon_height)
    shape = M.prism(mj)
    model = M.with_params(
        M.put_model(mj),
        mu_f=p.mu_f,
        mu_c=p.mu_c,
        box_size=p.box if shape is None else None,  # a prism's mesh is fixed (its size is not per rollout)
        box_mass=p.mass,
        max_speed=jnp.minimum(p.max_speed, settings.mjx_speed_cap),
        max_turn=p.max_turn,
    )
    n_phys = n_physics_steps(settings.camera_dt)
    data0 = M.init_state(model, start, delta, pp_true.r, settings.robot_radius, p.box if shape is None else None)

    def contact_body(data):
        pose = M.object_pose(data)
        rp = M.robot_poses(data)
        tip = rp[:, :2] + settings.robot_radius * direction(rp[:, 2])
        return (tip - pose[:2]) @ rot2(pose[2])  # world -> body

    c0 = contact_body(data0)
    outline = box_outline(0.5 * p.box[:2], c0) if shape is None else prism_outline(shape, c0)

    def gaps(data):
        return outline.gaps(contact_body(data))

    def face_coords(data):
        return outline.face_coords(contact_body(data))

    grace = settings.pull_grace
    regain = settings.contact_semantics == "regain"
    max_gap, max_gap_frames = settings.max_gap, settings.max_gap_frames
    # LoopSettings.mjx_support / mjx_support_grid (config object.support / object.support_grid)
    sup = M.support(settings.mjx_support, settings.mjx_support_grid)

    def step(state: MjxState, speed, turn):
        data, info = M.step(model, state.data, speed, turn, n_phys, max_accel=MAX_ACCEL, sup=sup)
        ci = M.contact_info(model, data, delta)
        touching = gaps(data) < CONTACT_GAP
        n_off = jnp.where(jnp.all(touching), 0, state.n_off + 1)
        n_sep = jnp.where(touching, 0, state.n_sep + 1)
        sliding = (ci.box_forward > SLIDE_MIN_SPEED) & (jnp.abs(ci.box_slip) > SLIDE_RATIO)
        n_slide = jnp.where(sliding, state.n_slide + 1, 0)
        if regain:
            behind, beyond = face_coords(data)
            lost = jnp.any(beyond > 0) | jnp.any(behind > max_gap) | jnp.any(n_sep > max_gap_frames)
        else:
            lost = n_off > grace
        code = first_failure(
            {
                Failure.NUMERICAL: ~info.finite,
                Failure.TIPPED: M.tipped(data),
                Failure.PENETRATION: jnp.max(info.max_penetration) > PENETRATION_TOL,
                Failure.SLIDING: n_slide > grace,
                Failure.CONTACT_LOST: lost,
            },
            priority=MJX_PRIORITY,
        )
        return MjxState(data, n_off, n_slide, n_sep), touching, code

    return Plant(
        state0=MjxState(data0, jnp.int32(0), jnp.int32(0), jnp.zeros((2,), jnp.int32)),
        step=step,
        object_pose=lambda s: M.object_pose(s.data),
        robot_poses=lambda s: M.robot_poses(s.data),
        drift=lambda s: jnp.max(norm(contact_body(s.data) - c0, axis=1)),
    )
