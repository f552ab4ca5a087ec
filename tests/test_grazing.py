"""Grazing camera views in float32: no silent wrong state (docs/conditions.md, "Grazing views").

A camera a degree or two above the plane of the box's top face sees the box as a sliver; in float32 the
rectification built from it can be wrong by tens of degrees.  ``observe`` flags such frames DEGENERATE by a
conditioning test on the rectifier alone (``rectifier_anisotropy`` above ``anisotropy_limit``).  Here, over
grazing cameras (elevation 0.3 to 5 deg, three azimuths, two distances): every frame reported OK has
phi_bar and alpha_bar within the documented bound (2 deg) of the truth; every frame above the limit is
flagged; the paper's camera is never flagged.  The loop's way of calling the vision is followed: pixels
projected in float32, a fused rectifier from the 8 calibration views of ``loop.rollout.calibrate``.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from pushvs_jax import paper
from pushvs_jax.geometry import polar_state, wrap
from pushvs_jax.loop.rollout import calibration_poses
from pushvs_jax.sim.camera import look_at, project
from pushvs_jax.sim.scene import object_features_world
from pushvs_jax.vision import (
    RectifierLevel,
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

F32 = jnp.float32
BOUND_DEG = 2.0  # the documented bound on |phi_bar - phi| and |alpha_bar - alpha| of a frame reported OK
BOX = jnp.asarray(paper.BOX_SIZE, F32)
TOP = float(paper.BOX_SIZE[2])
ELEVATIONS = [0.3, 0.5, 0.7, 1.0, 1.5, 2.0, 3.0, 5.0]  # deg above the top-face plane, seen from the target
AZIMUTHS = [0.0, 35.0, 80.0]
DISTANCES = [6.0, 10.0]


def grazing_camera(elev_deg, az_deg, dist):
    e, a = np.deg2rad(elev_deg), np.deg2rad(az_deg)
    c = np.array([0.0, 0.0, TOP])
    eye = c + dist * np.array([np.cos(e) * np.sin(a), -np.cos(e) * np.cos(a), np.sin(e)])
    return look_at(
        jnp.asarray(eye, F32),
        jnp.asarray(c, F32),
        focal_px=jnp.asarray(paper.CAMERA_FOCAL_PX, F32),
        width=paper.CAMERA_WIDTH,
        height=paper.CAMERA_HEIGHT,
    )


def paper_camera():
    return look_at(
        jnp.asarray(paper.CAMERA_EYE, F32),
        jnp.asarray(paper.CAMERA_TARGET, F32),
        focal_px=jnp.asarray(paper.CAMERA_FOCAL_PX, F32),
        width=paper.CAMERA_WIDTH,
        height=paper.CAMERA_HEIGHT,
    )


def stack(cams):
    return jax.tree.map(lambda *x: jnp.stack(x), *cams)


def poses_around_target(n, seed=0):
    """Object poses 0.5-3 m from the target, turned by 5-175 deg either way."""
    rng = np.random.default_rng(seed)
    r, b = rng.uniform(0.5, 3.0, n), rng.uniform(-np.pi, np.pi, n)
    th = np.deg2rad(rng.uniform(5.0, 175.0, n)) * rng.choice([-1.0, 1.0], n)
    return jnp.asarray(np.stack([r * np.cos(b), r * np.sin(b), th], axis=1), F32)


def see(cam, pose):
    return project(cam, object_features_world(pose, BOX))


def calibrated(cam, tq, nrm):
    """The rectifier that ``loop.rollout.calibrate`` starts held and fused runs with (noise-free)."""
    n = paper.CALIBRATION_VIEWS

    def frame(pose):
        px, vis = see(cam, pose)
        hom = estimate_homography(tq, normalise_points(nrm, jnp.where(jnp.isfinite(px), px, 0.0)))
        fr = rectify_frame(hom.H, tq)
        return fr._replace(level=jnp.where((hom.status == 0) & jnp.all(vis), fr.level, RectifierLevel.NONE).astype(jnp.int32))

    T_c, _, ok = fuse_rectifiers(jax.vmap(frame)(calibration_poses(n, F32)), tq)
    rect_c = initial_rectifier_state(F32, T_c, weight=float(n))
    return jax.tree.map(lambda a, b: jnp.where(ok, a, b), rect_c, initial_rectifier_state(F32))


def frames(cams, poses, mode):
    """(phi error, alpha error) in deg, status, visible, anisotropy: (cameras, poses) each."""

    def per_camera(cam):
        target_px, tvis = see(cam, jnp.zeros(3, F32))
        nrm = normaliser(target_px)
        tq = normalise_points(nrm, target_px)
        rect = initial_rectifier_state(F32) if mode == RectifierMode.PER_FRAME else calibrated(cam, tq, nrm)

        def one(pose):
            px, vis = see(cam, pose)
            out = observe(target_px, px, rect, mode, 0.0, frame_gate=paper.FRAME_GATE, hold_gate=paper.HOLD_GATE)
            truth = polar_state(pose, 0.0)
            err = jnp.rad2deg(jnp.abs(jnp.stack([wrap(out.state.phi_bar - truth[2]), wrap(out.state.alpha_bar - truth[1])])))
            return err, out.status, jnp.all(vis) & jnp.all(tvis), out.anisotropy

        return jax.vmap(one)(poses)

    return [np.asarray(x) for x in jax.jit(jax.vmap(per_camera))(cams)]


GRAZING = [(e, a, d) for e in ELEVATIONS for a in AZIMUTHS for d in DISTANCES]
# the paper's three start poses (seen by the paper's camera; too far for some grazing ones), then poses near the target
POSES = jnp.concatenate([jnp.asarray([(x, y, np.deg2rad(t)) for _, (x, y, t) in paper.CASES], F32), poses_around_target(21)])


@pytest.fixture(scope="module", params=[RectifierMode.FUSED, RectifierMode.PER_FRAME], ids=["fused", "per_frame"])
def all_frames(request):
    """The grazing cameras' frames, then (last camera row) the paper camera's: one compile per mode."""
    cams = stack([grazing_camera(*g) for g in GRAZING] + [paper_camera()])
    return request.param, frames(cams, POSES, request.param)


@pytest.fixture(scope="module")
def grazing(all_frames):
    mode, out = all_frames
    return mode, [x[:-1] for x in out]


def test_frames_reported_ok_are_within_the_bound(grazing):
    """Every frame reported OK: phi_bar and alpha_bar within 2 deg of the truth (float32, grazing cameras)."""
    mode, (err, status, vis, kappa) = grazing
    ok = vis & (status == VisionStatus.OK)
    elev = np.asarray([g[0] for g in GRAZING])[:, None] + 0 * err[..., 0]
    # not vacuous: the well-conditioned grazing views (3 and 5 deg) are reported, and measured right
    assert ok[elev >= 3.0].mean() > 0.8, ok[elev >= 3.0].mean()
    bad = ok & (err.max(axis=-1) > BOUND_DEG)
    where = [(GRAZING[i], j, err[i, j].round(2).tolist(), float(kappa[i, j])) for i, j in zip(*np.nonzero(bad), strict=True)]
    assert not bad.any(), f"{mode.name}: {int(bad.sum())} frames reported OK off by more than {BOUND_DEG} deg: {where[:5]}"


def test_ill_conditioned_rectification_is_flagged(grazing):
    """Frames above the anisotropy limit are flagged DEGENERATE, and no view at or below 1 deg is reported OK."""
    _, (_, status, vis, kappa) = grazing
    limit = anisotropy_limit(F32)
    assert limit == 30.0
    above = vis & (kappa > limit)
    assert np.all(status[above] == VisionStatus.DEGENERATE)
    elev = np.asarray([g[0] for g in GRAZING])
    low = elev <= 1.0
    assert np.all(status[low][vis[low]] != VisionStatus.OK)
    # most views at 1 deg are caught by the conditioning test itself, not only by the homography's tests
    assert (kappa[elev == 1.0] > limit).mean() > 0.5


def test_paper_camera_never_flagged(all_frames):
    """The paper's camera: its three start poses and poses around the target are well inside the limit."""
    mode, out = all_frames
    err, status, vis, kappa = (x[-1] for x in out)
    assert vis.all()
    assert kappa.max() < 0.1 * anisotropy_limit(F32), kappa.max()
    if mode == RectifierMode.FUSED:  # calibrated from the start: every frame is reported, and right
        assert np.all(status == VisionStatus.OK)
        assert err.max() < 0.01
    else:  # per frame: reported wherever the object has turned enough for the frame gate
        assert np.all(status[np.abs(np.sin(np.asarray(POSES[:, 2]))) >= 0.25] == VisionStatus.OK)
