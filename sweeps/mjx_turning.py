"""Turning capacity of two pushers on the MJX plant (open loop, no camera, no controller).

Both robots start at the controller's pushing points (``control.pushing_points``,
offset fraction 0.5) behind the default box, headed along the motion direction
delta, and push for ``--seconds`` with the right robot at ``--speed`` and the
left one at ``ratio`` times that (a left turn; the right-turn cases mirror it).
Their headings follow (28) with the object's turn fed forward, as in the closed
loop.  Printed per case, over the second half of the push: the fraction of
physics steps each robot is in contact, the largest friction-cone usage
(1 = sliding), the box's mean |lateral / forward| speed in the motion frame
(0 for the paper's non-holonomic model) and its turn per metre pushed.

    python sweeps/mjx_turning.py                 # the table in docs/mjx_plant.md
    python sweeps/mjx_turning.py --deltas 0 --ratios 1 0.9 0.8 0.7
"""

from __future__ import annotations

import argparse
import itertools

import jax
import jax.numpy as jnp
import numpy as np


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--deltas", type=float, nargs="+", default=[0.0, -18.7, -28.7], help="motion directions (deg)")
    ap.add_argument("--ratios", type=float, nargs="+", default=[1.0, 0.92, 0.84, 0.68], help="left / right speed")
    ap.add_argument("--speed", type=float, default=0.5, help="right robot's speed (m/s)")
    ap.add_argument("--seconds", type=float, default=1.6)
    ap.add_argument("--mu-c", type=float, default=0.6)
    a = ap.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    from pushvs_jax.control import pushing_points
    from pushvs_jax.sim import mjx_plant as M

    mx = M.put_model(M.load_model(mu_c=a.mu_c))
    poly = jnp.array([[-0.5, -0.4], [0.5, -0.4], [0.5, 0.4], [-0.5, 0.4]])
    cases = list(itertools.product(a.deltas, a.ratios))
    n_frames = int(round(a.seconds / 0.02))

    def one(delta, ratio):
        pp = pushing_points(poly, delta, a.mu_c, width_fraction=0.5)
        d = M.init_state(mx, jnp.zeros(3), delta, pp.r)
        speed = jnp.stack([ratio * a.speed, a.speed])
        w_obj = (speed[1] - speed[0]) / (pp.r[1, 0] - pp.r[0, 0])

        def frame(d, _):
            pose, rp = M.object_pose(d), M.robot_poses(d)
            err = jnp.mod(rp[:, 2] - pose[2] - delta + jnp.pi, 2 * jnp.pi) - jnp.pi
            d, info = M.step(mx, d, speed, -2.0 * err + w_obj, 4, max_accel=0.5)
            ci = M.contact_info(mx, d, delta)
            return d, (info.contact_frac, ci.cone_usage * ci.in_contact, ci.box_slip, ci.box_forward, M.object_pose(d)[2])

        _, (cf, cone, slip, fwd, th) = jax.lax.scan(frame, d, None, length=n_frames)
        h = n_frames // 2
        turn_per_m = (th[-1] - th[h]) / jnp.maximum(jnp.sum(fwd[h:]) * 0.02, 1e-9)
        return jnp.mean(cf[h:], 0), jnp.max(cone[h:], 0), jnp.mean(jnp.abs(slip[h:])), turn_per_m

    D = jnp.deg2rad(jnp.array([c[0] for c in cases]))
    R = jnp.array([c[1] for c in cases])
    cf, cone, slip, tpm = jax.jit(jax.vmap(one))(D, R)
    print(f"{'delta (deg)':>11} {'vL/vR':>6} {'asked (rad/m)':>13} {'contact L':>9} {'contact R':>9} {'cone L':>6} {'cone R':>6} {'|slip|':>6} {'turn (rad/m)':>12}")
    for k, (dl, r) in enumerate(cases):
        pp = pushing_points(poly, np.deg2rad(dl), a.mu_c, width_fraction=0.5)
        asked = (1 - r) / float(pp.r[1, 0] - pp.r[0, 0]) / ((1 + r) / 2)
        print(f"{dl:11.1f} {r:6.2f} {asked:13.3f} {float(cf[k, 0]):9.2f} {float(cf[k, 1]):9.2f} {float(cone[k, 0]):6.2f} "
              f"{float(cone[k, 1]):6.2f} {float(slip[k]):6.3f} {float(tpm[k]):12.3f}")


if __name__ == "__main__":
    main()
