"""Grazing camera views: the float32 image state against the truth, and what the vision reports.

The camera sits at an elevation ``e`` above the plane of the box's top face, seen from the
target pose's top-face centre (0, 0, 0.5), at a distance ``d`` and azimuth ``az``, looking at
that point.  For object poses around the target, the vision runs in float32 as the loop calls it
(pixels projected in float32, ``observe`` in the three rectifier modes; held and fused start from
the 8 calibration views of ``loop.rollout.calibrate``) and its state is compared with
``geometry.polar_state``.  Printed: per elevation, the worst and median error of phi_bar (and of
alpha_bar, rho_bar) over the frames reported OK, how many frames are OK / flagged, and the rectifier
conditioning ``VisionOutput.anisotropy`` that the vision flags on (``vision.rectifier_anisotropy``).

    .venv/bin/python benchmarks/grazing_views.py            # the table of docs/conditions.md ("Grazing views")
    .venv/bin/python benchmarks/grazing_views.py --quick    # fewer cameras
"""

from __future__ import annotations

import argparse
import itertools

import jax
import jax.numpy as jnp
import numpy as np
from pushvs_jax import paper
from pushvs_jax.geometry import polar_state, wrap
from pushvs_jax.loop.rollout import calibration_poses
from pushvs_jax.sim.camera import look_at, project
from pushvs_jax.sim.scene import object_features_world
from pushvs_jax.vision import (
    RectifierMode,
    VisionStatus,
    anisotropy_limit,
    estimate_homography,
    fuse_rectifiers,
    initial_rectifier_state,
    normalise_points,
    normaliser,
    observe,
    rectify_frame,
)

BOX = jnp.asarray(paper.BOX_SIZE, jnp.float32)
TOP = float(paper.BOX_SIZE[2])
DT = jnp.float32


def grazing_camera(elev_deg, az_deg, dist, focal=paper.CAMERA_FOCAL_PX):
    """A camera at elevation elev_deg above the top-face plane of the box at the target pose."""
    e, a = np.deg2rad(elev_deg), np.deg2rad(az_deg)
    c = np.array([0.0, 0.0, TOP])
    eye = c + dist * np.array([np.cos(e) * np.sin(a), -np.cos(e) * np.cos(a), np.sin(e)])
    return look_at(
        jnp.asarray(eye, DT),
        jnp.asarray(c, DT),
        focal_px=jnp.asarray(focal, DT),
        width=paper.CAMERA_WIDTH,
        height=paper.CAMERA_HEIGHT,
    )


def paper_camera():
    return look_at(
        jnp.asarray(paper.CAMERA_EYE, DT),
        jnp.asarray(paper.CAMERA_TARGET, DT),
        focal_px=jnp.asarray(paper.CAMERA_FOCAL_PX, DT),
        width=paper.CAMERA_WIDTH,
        height=paper.CAMERA_HEIGHT,
    )


def see(cam, pose):
    return project(cam, object_features_world(pose, BOX))


def calibrated(cam, tq, nrm, n_views=paper.CALIBRATION_VIEWS):
    """The fused calibration rectifier, as ``loop.rollout.calibrate`` builds it (no noise)."""
    poses = calibration_poses(n_views, DT)

    def frame(pose):
        px, vis = see(cam, pose)
        hom = estimate_homography(tq, normalise_points(nrm, jnp.where(jnp.isfinite(px), px, 0.0)))
        fr = rectify_frame(hom.H, tq)
        usable = (hom.status == 0) & jnp.all(vis)
        return fr._replace(level=jnp.where(usable, fr.level, 0).astype(jnp.int32))

    frames = jax.vmap(frame)(poses)
    T_c, _, ok = fuse_rectifiers(frames, tq)
    rect_c = initial_rectifier_state(DT, T_c, weight=float(n_views))
    return jax.tree.map(lambda a, b: jnp.where(ok, a, b), rect_c, initial_rectifier_state(DT))


def evaluate(cam, poses, mode: RectifierMode, max_anisotropy=None):
    """Per pose: errors (rho_bar relative, alpha_bar, phi_bar (rad)), status, visible, anisotropy.

    ``max_anisotropy=inf`` gives the status without the conditioning test (the vision before it).
    """
    target_px, tvis = see(cam, jnp.zeros(3, DT))
    nrm = normaliser(target_px)
    tq = normalise_points(nrm, target_px)
    rect = initial_rectifier_state(DT) if mode == RectifierMode.PER_FRAME else calibrated(cam, tq, nrm)
    L = jnp.sqrt(BOX[0] * BOX[1])

    def one(pose):
        px, vis = see(cam, pose)
        out = observe(
            target_px,
            px,
            rect,
            mode,
            0.0,
            frame_gate=paper.FRAME_GATE,
            hold_gate=paper.HOLD_GATE,
            max_anisotropy=max_anisotropy,
        )
        truth = polar_state(pose, 0.0)
        s = out.state
        err = jnp.stack(
            [
                jnp.abs(s.rho_bar * L / jnp.maximum(truth[0], 1e-3) - 1.0),
                jnp.abs(wrap(s.alpha_bar - truth[1])),
                jnp.abs(wrap(s.phi_bar - truth[2])),
            ]
        )
        return err, out.status, jnp.all(vis) & jnp.all(tvis), out.anisotropy

    return jax.vmap(one)(poses)


def pose_set(rng, n):
    """Object poses around the target: 0.5-3 m away, turned by 5-175 deg either way."""
    r = rng.uniform(0.5, 3.0, n)
    b = rng.uniform(-np.pi, np.pi, n)
    th = np.deg2rad(rng.uniform(5.0, 175.0, n)) * rng.choice([-1.0, 1.0], n)
    return jnp.asarray(np.stack([r * np.cos(b), r * np.sin(b), th], axis=1), DT)


def fmt(x):
    return f"{x:.3g}" if np.size(x) and np.isfinite(x) else "-"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    elevations = [0.3, 0.5, 0.7, 1.0, 1.25, 1.5, 2.0, 3.0, 5.0, 10.0, 30.0]
    azimuths = [0.0, 35.0, 80.0] if args.quick else [0.0, 20.0, 45.0, 80.0, 120.0, 160.0]
    dists = [10.0] if args.quick else [6.0, 10.0, 16.0]
    rng = np.random.default_rng(0)
    poses = pose_set(rng, 30 if args.quick else 60)
    fns = {
        (m, before): jax.jit(lambda cam, m=m, before=before: evaluate(cam, poses, m, jnp.inf if before else None))
        for m in RectifierMode
        for before in (False, True)
    }
    n_cams = len(azimuths) * len(dists)
    print(
        f"float32, noise-free; per elevation {len(poses)} poses x {len(azimuths)} azimuths x {len(dists)} distances = {len(poses) * n_cams} frames"
    )
    print("phi err: |phi_bar - phi| (deg) over the frames reported OK; kappa: rectifier_anisotropy; limit", anisotropy_limit(DT))
    print()
    print(
        "| mode | elev (deg) | visible | OK without test | max phi err | OK now | max phi err | max alpha err | "
        "kappa p50 | min kappa, phi err > 2 deg |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    worst_below, first_bad = 0.0, np.inf
    for mode in RectifierMode:
        for e in elevations:
            cols = {False: [], True: []}
            for az, d in itertools.product(azimuths, dists):
                cam = grazing_camera(e, az, d)
                for before in (False, True):
                    cols[before].append([np.asarray(x) for x in fns[mode, before](cam)])
            now = [np.concatenate(c) for c in zip(*cols[False], strict=True)]
            old = [np.concatenate(c) for c in zip(*cols[True], strict=True)]
            err, st, vis, kap = now
            st_old = old[1]
            phi, alpha = np.rad2deg(err[:, 2]), np.rad2deg(err[:, 1])
            ok = vis & (st == VisionStatus.OK)
            ok_old = vis & (st_old == VisionStatus.OK)
            off = ok_old & (phi > 2.0)
            first_bad = min(first_bad, kap[off].min()) if off.any() else first_bad
            worst_below = max(worst_below, phi[ok].max()) if ok.any() else worst_below
            print(
                f"| {mode.name.lower()} | {e:g} | {vis.sum()} | {ok_old.sum()} | {fmt(phi[ok_old].max() if ok_old.any() else np.nan)} | "
                f"{ok.sum()} | {fmt(phi[ok].max() if ok.any() else np.nan)} | {fmt(alpha[ok].max() if ok.any() else np.nan)} | "
                f"{fmt(np.median(kap[vis]))} | {fmt(kap[off].min() if off.any() else np.nan)} |"
            )
    print()
    print(
        f"worst phi err of a frame reported OK: {worst_below:.3g} deg; smallest kappa of a frame off by > 2 deg: {first_bad:.3g}"
    )
    # the paper's camera: its three cases' start poses and poses over the workspace
    cam = paper_camera()
    starts = jnp.asarray([(x, y, np.deg2rad(t)) for _, (x, y, t) in paper.CASES], DT)
    r = np.random.default_rng(1)
    work = jnp.asarray(np.stack([r.uniform(-4, 4, 200), r.uniform(-11, 1, 200), r.uniform(-np.pi, np.pi, 200)], 1), DT)
    for mode in RectifierMode:
        for name, ps in (("paper cases", starts), ("workspace", work)):
            err, st, vis, kap = (np.asarray(x) for x in jax.jit(lambda c, ps=ps, mode=mode: evaluate(c, ps, mode))(cam))
            print(
                f"paper camera, {mode.name.lower()}, {name}: {int(vis.sum())} visible, "
                f"flagged by the test {int((vis & (kap > anisotropy_limit(DT))).sum())}, kappa max {kap[vis].max():.3g}"
            )


if __name__ == "__main__":
    main()
