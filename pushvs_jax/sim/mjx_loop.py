"""The MJX plant behind the loop's plant interface (``run.backend = "mjx"``).

Importing this module registers the plant under ``loop.PLANTS["mjx"]``.  Per
rollout, the base model gets that rollout's friction values, box size and
mass and actuator limits (``mjx_plant.with_params``; under the loop's vmap
this is the batched model), the box and the robots are put at their contacts,
and each camera frame runs ``round(camera_dt / timestep)`` physics steps under
the held commands.

Failures from the physics, checked at every camera frame:
contact lost (a robot's bumper more than ``CONTACT_GAP`` from the box for
longer than the grace time),
sliding (the box's lateral speed over its forward speed beyond
``SLIDE_RATIO`` while it moves, for longer than the same grace time: a
start-up transient is no failure), penetration beyond ``PENETRATION_TOL``,
tipping, and NaN.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from .. import loop
from ..failures import Failure
from . import mjx_plant as M
from .scene import direction, rot2

SLIDE_RATIO = 0.3  # |lateral| / forward speed of the box beyond which it no longer moves like a unicycle
SLIDE_MIN_SPEED = 0.02  # m/s: below this forward speed the ratio is not meaningful
PENETRATION_TOL = 0.02  # m
CONTACT_GAP = 0.005  # m: a robot's bumper farther than this from the box is out of contact
QUASI_STATIC_SPEED = 0.5  # m/s: the robots' speed cap on this plant (inertia stays negligible)
MAX_ACCEL = 0.5  # m/s^2: the robots ramp their speed (quasi-static pushing, no impacts)


@functools.lru_cache(maxsize=None)
def base_mj_model():
    """The host-side MjModel (numpy); converted to an MJX model inside each trace."""
    return M.load_model()


def mjx_plant(p, settings, start, delta, pp_true, faces) -> loop.Plant:
    mj = base_mj_model()
    model = M.with_params(M.put_model(mj), mu_f=p.mu_f, mu_c=p.mu_c, box_size=p.box, box_mass=p.mass,
                          max_speed=jnp.minimum(p.max_speed, QUASI_STATIC_SPEED), max_turn=p.max_turn)
    n_phys = max(1, int(round(settings.camera_dt / float(mj.opt.timestep))))
    data0 = M.init_state(model, start, delta, pp_true.r, settings.robot_radius, p.box)

    def contact_body(data):
        pose = M.object_pose(data)
        rp = M.robot_poses(data)
        tip = rp[:, :2] + settings.robot_radius * direction(rp[:, 2])
        return (tip - pose[:2]) @ rot2(pose[2])  # world -> body

    c0 = contact_body(data0)
    half = 0.5 * p.box[:2]

    def gaps(data):
        """Distance of each bumper tip from the box outline (2-D, body frame; < 0 inside)."""
        q = jnp.abs(contact_body(data)) - half
        outside = jnp.sqrt(jnp.sum(jnp.maximum(q, 0.0) ** 2, axis=1))
        return outside + jnp.minimum(jnp.max(q, axis=1), 0.0)
    grace = settings.pull_grace

    def step(state, speed, turn):
        data, n_off, n_slide = state
        data, info = M.step(model, data, speed, turn, n_phys, max_accel=MAX_ACCEL)
        ci = M.contact_info(model, data, delta)
        touching = gaps(data) < CONTACT_GAP
        n_off = jnp.where(jnp.all(touching), 0, n_off + 1)
        sliding = (ci.box_forward > SLIDE_MIN_SPEED) & (jnp.abs(ci.box_slip) > SLIDE_RATIO)
        n_slide = jnp.where(sliding, n_slide + 1, 0)
        events = jnp.stack([~info.finite, M.tipped(data), jnp.max(info.max_penetration) > PENETRATION_TOL, n_slide > grace,
                            n_off > grace])
        codes = jnp.array([Failure.NUMERICAL, Failure.TIPPED, Failure.PENETRATION, Failure.SLIDING, Failure.CONTACT_LOST], jnp.int32)
        code = jnp.where(jnp.any(events), codes[jnp.argmax(events)], jnp.int32(Failure.NONE))
        return (data, n_off, n_slide), touching, code

    return loop.Plant(
        state0=(data0, jnp.int32(0), jnp.int32(0)),
        step=step,
        object_pose=lambda s: M.object_pose(s[0]),
        robot_poses=lambda s: M.robot_poses(s[0]),
        drift=lambda s: jnp.max(jnp.sqrt(jnp.sum((contact_body(s[0]) - c0) ** 2, axis=1))),
    )


loop.PLANTS["mjx"] = mjx_plant
