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

``--supports`` runs the table for each floor support (``mjx_plant.Support``:
"corners", MJX's 4 corner contacts, or "distributed", a linear pressure over a
``--grid`` x ``--grid`` mesh of the bottom face).  ``--single`` adds, per
support, one robot pushing the rear face at an offset x (the other parked, as in
tests/test_mjx_plant.py), its turn per metre between 0.6 and 1.0 s, against the
ellipsoidal limit surface of that support (sticking contact: w / v = r_x / (c^2 + r_y^2),
c the mean distance of the support from its centre of pressure) and against
Coulomb friction summed over the same support points, solved quasi-statically.

    python sweeps/mjx_turning.py                 # the table in docs/mjx_plant.md
    python sweeps/mjx_turning.py --deltas 0 --ratios 1 0.9 0.8 0.7
    python sweeps/mjx_turning.py --deltas 0 --ratios 1 0.84 0.68 0.5 --supports corners distributed --single
"""

from __future__ import annotations

import argparse
import itertools

import jax
import jax.numpy as jnp
import numpy as np

A, B = 0.5, 0.4  # the default box's half-width and half-depth
FAR = np.array([[-3.0, -3.0, 0.0], [3.0, -3.0, 0.0]])  # robots parked away from the box


def quasi_static(pts, n, mu, contact, u, eps=0.0):
    """Twist (vx, vy, w) of a box on point supports pts (K, 2) with loads n (K,) pushed at ``contact`` by
    a sticking pusher moving at u (2,) there: contact velocity = u, and Coulomb friction (regularized
    below eps) in force and moment balance with the pusher force (Newton, finite-difference Jacobian)."""

    def residual(z):
        vx, vy, w, fx, fy = z
        v = np.stack([vx - w * pts[:, 1], vy + w * pts[:, 0]], 1)
        f = -mu * n[:, None] * v / np.sqrt(np.sum(v * v, 1) + eps**2 + 1e-18)[:, None]
        F = np.sum(f, 0)
        M = np.sum(pts[:, 0] * f[:, 1] - pts[:, 1] * f[:, 0])
        return np.array([vx - w * contact[1] - u[0], vy + w * contact[0] - u[1],
                         F[0] + fx, F[1] + fy, M + contact[0] * fy - contact[1] * fx])

    z = np.array([0.0, u[1], 0.0, 0.0, mu * np.sum(n)])
    for _ in range(40):
        r = residual(z)
        J = np.stack([(residual(z + 1e-7 * e) - r) / 1e-7 for e in np.eye(5)], 1)
        z = z - np.linalg.solve(J, r)
    return z[:3]


def one_r(M, mx, sup, r, right, speed, n_frames):
    """One robot (the right one if ``right``) pushing at its contact of r (2, 2), the other parked far away:
    per 20 ms frame the box's pose, the support points and their loads."""
    q = M.initial_qpos(mx, jnp.zeros(3), 0.0, r)
    park = 0 if right else 1
    a = M.LAYOUT.robot_qpos[park]
    q = q.at[a:a + 3].set(jnp.asarray(FAR[park]))
    d = M.data_at(mx, q)
    v = jnp.where(jnp.arange(2) == park, 0.0, speed)

    def frame(d, _):
        d, _info = M.step(mx, d, v, jnp.zeros(2), 4, max_accel=0.8, sup=sup)
        pts = M.support_points(mx, d, sup)
        return d, (M.object_pose(d), pts.pos, pts.normal_force)

    _, (pose, pos, n) = jax.lax.scan(frame, d, None, length=n_frames)
    return pose, pos, n


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--deltas", type=float, nargs="+", default=[0.0, -18.7, -28.7], help="motion directions (deg)")
    ap.add_argument("--ratios", type=float, nargs="+", default=[1.0, 0.92, 0.84, 0.68], help="left / right speed")
    ap.add_argument("--speed", type=float, default=0.5, help="right robot's speed (m/s)")
    ap.add_argument("--seconds", type=float, default=1.6)
    ap.add_argument("--mu-c", type=float, default=0.6)
    ap.add_argument("--supports", nargs="+", default=["corners"], choices=["corners", "distributed"])
    ap.add_argument("--grid", type=int, default=8, help="points per side of the distributed support")
    ap.add_argument("--single", action="store_true", help="also the single offset pusher against the limit surface")
    ap.add_argument("--offsets", type=float, nargs="+", default=[0.25, -0.15], help="single pusher's x (m)")
    a = ap.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    from pushvs_jax.control import pushing_points
    from pushvs_jax.sim import mjx_plant as M

    mx = M.put_model(M.load_model(mu_c=a.mu_c))
    poly = jnp.array([[-A, -B], [A, -B], [A, B], [-A, B]])
    cases = list(itertools.product(a.deltas, a.ratios))
    n_frames = int(round(a.seconds / 0.02))

    for kind in a.supports:
        sup = M.support(kind, a.grid)

        def one(delta, ratio, sup=sup):
            pp = pushing_points(poly, delta, a.mu_c, width_fraction=0.5)
            d = M.init_state(mx, jnp.zeros(3), delta, pp.r)
            speed = jnp.stack([ratio * a.speed, a.speed])
            w_obj = (speed[1] - speed[0]) / (pp.r[1, 0] - pp.r[0, 0])

            def frame(d, _):
                pose, rp = M.object_pose(d), M.robot_poses(d)
                err = jnp.mod(rp[:, 2] - pose[2] - delta + jnp.pi, 2 * jnp.pi) - jnp.pi
                d, info = M.step(mx, d, speed, -2.0 * err + w_obj, 4, max_accel=0.5, sup=sup)
                ci = M.contact_info(mx, d, delta)
                return d, (info.contact_frac, ci.cone_usage * ci.in_contact, ci.box_slip, ci.box_forward, M.object_pose(d)[2])

            _, (cf, cone, slip, fwd, th) = jax.lax.scan(frame, d, None, length=n_frames)
            h = n_frames // 2
            turn_per_m = (th[-1] - th[h]) / jnp.maximum(jnp.sum(fwd[h:]) * 0.02, 1e-9)
            return jnp.mean(cf[h:], 0), jnp.max(cone[h:], 0), jnp.mean(jnp.abs(slip[h:])), turn_per_m

        D = jnp.deg2rad(jnp.array([c[0] for c in cases]))
        R = jnp.array([c[1] for c in cases])
        cf, cone, slip, tpm = jax.jit(jax.vmap(one))(D, R)
        print(f"support {kind}" + (f" ({a.grid} x {a.grid})" if kind == "distributed" else ""))
        print(f"{'delta (deg)':>11} {'vL/vR':>6} {'asked (rad/m)':>13} {'contact L':>9} {'contact R':>9} {'cone L':>6} {'cone R':>6} {'|slip|':>6} {'turn (rad/m)':>12}")
        for k, (dl, r) in enumerate(cases):
            pp = pushing_points(poly, np.deg2rad(dl), a.mu_c, width_fraction=0.5)
            asked = (1 - r) / float(pp.r[1, 0] - pp.r[0, 0]) / ((1 + r) / 2)
            print(f"{dl:11.1f} {r:6.2f} {asked:13.3f} {float(cf[k, 0]):9.2f} {float(cf[k, 1]):9.2f} {float(cone[k, 0]):6.2f} "
                  f"{float(cone[k, 1]):6.2f} {float(slip[k]):6.3f} {float(tpm[k]):12.3f}")

        if not a.single:
            continue
        mu_f = float(M.mu_floor(mx))
        eps = float(M.friction_eps(mx))
        print(f"single pusher, 0.2 m/s, rear face (y = -{B}), support {kind}: turn per metre, frames 30..50")
        print(f"{'x (m)':>6} {'MJX':>7} {'c (m)':>6} {'ellipsoid':>9} {'Coulomb':>8} {'Coulomb eps':>11} {'MJX/ellipsoid':>13} {'MJX/Coulomb eps':>15}")
        for x in a.offsets:
            r = np.array([[-0.25, -B], [0.25, -B]])
            r[1 if x > 0 else 0, 0] = x
            pose, pos, n = jax.jit(lambda r: one_r(M, mx, sup, r, x > 0, 0.2, 75))(jnp.asarray(r))
            pose, pos, n = np.asarray(pose), np.asarray(pos), np.asarray(n)
            k0, k1 = 30, 50
            rate = (pose[k1, 2] - pose[k0, 2]) / np.hypot(*(pose[k1, :2] - pose[k0, :2]))
            th = pose[k0, 2]
            Rm = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
            pts = (pos[k0, :, :2] - pose[k0, :2]) @ Rm
            nk = n[k0]
            cop = (nk[:, None] * pts).sum(0) / nk.sum()
            c = (nk * np.linalg.norm(pts - cop, axis=1)).sum() / nk.sum()
            rx, ry = x - cop[0], -B - cop[1]
            ell = rx / (c**2 + ry**2)
            u = Rm.T @ np.array([0.0, 0.2])
            vx, vy, w = quasi_static(pts, nk, mu_f, np.array([x, -B]), u)
            coul = w / np.hypot(vx, vy)
            vx, vy, w = quasi_static(pts, nk, mu_f, np.array([x, -B]), u, eps)
            coul_e = w / np.hypot(vx, vy)
            print(f"{x:6.2f} {rate:7.3f} {c:6.3f} {ell:9.3f} {coul:8.3f} {coul_e:11.3f} {rate / ell:13.2f} {rate / coul_e:15.2f}")


if __name__ == "__main__":
    main()
