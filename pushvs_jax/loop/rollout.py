"""The closed loop as one ``jax.lax.scan``: plant -> camera -> vision -> law -> robots -> plant.

``rollout(params, settings)`` runs one rollout and returns a ``RolloutOutput``
(with ``settings.smooth``, the differentiable variant of ``study.optimize``: no
failure or convergence stops it, and every frame's smooth signals come back);
``batched_rollout(settings)`` is the jitted, vmapped function over a batch of
``RolloutParams`` (one compilation per settings, whatever the batch holds).
The camera runs at its own rate: the commands of one camera frame are held
over ``substeps`` plant steps.  Per-rollout summaries are reduced on the device
inside the scan; trajectories, decimated, only when ``settings.record_every`` > 0.

The pieces: ``initial_view`` (the controller's model from the first image),
``frame_step`` (one camera frame), ``summarise`` (the Summary of the last carry).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .. import paper
from ..control import (
    GridConstraint,
    PushingPoints,
    angular_speed_margin,
    choose_direction,
    choose_face_direction,
    choose_pushing,
    cone_margin,
    cone_margins,
    contact_keeping_speeds,
    face_normal_directions,
    limit_curvature,
    object_command,
    pivot_estimate,
    pushing_points,
    reference_point_state,
    robot_speeds,
    robot_turn_rates,
    update_pivot_estimate,
)
from ..failures import Failure, Outcome, Phase, first_failure
from ..geometry import motion_frame, polar_state, wrap
from ..sim.camera import add_pixel_noise, corrupt_features, project
from ..sim.ideal import faces_of
from ..sim.plant import Plant, get_plant
from ..sim.scene import box_features, object_features_world, robot_markers_world
from ..vision import (
    FilterNoise,
    FilterState,
    Front,
    ImageState,
    Normaliser,
    RectifierLevel,
    RectifierMode,
    RectifierState,
    VisionOutput,
    VisionStatus,
    estimate_homography,
    filter_init,
    filter_predict,
    filter_update,
    filtered_state,
    fuse_rectifiers,
    heading_filter_init,
    heading_filter_step,
    heading_from_markers,
    heading_sigma,
    initial_rectifier_state,
    kernel_style,
    measurement_noise,
    normalise_points,
    normaliser,
    observe,
    position_sigma,
    rectify_frame,
    target_polygon,
)
from .carry import Accumulators, FeedforwardMemory, FrameCarry, PivotMemory, StrictGrade, TrackMemory
from .kernel import pallas_frames
from .lanes import scan_as_lanes
from .settings import (
    ContactSemantics,
    ContactSpeeds,
    DirectionSearch,
    DirectionSet,
    Endgame,
    FeatureKind,
    FeedforwardRate,
    FrameKernel,
    FrameRecord,
    LoopSettings,
    MarginStance,
    PushingRule,
    ReferencePoint,
    RolloutOutput,
    RolloutParams,
    SmoothSignals,
    StopRule,
    Summary,
    Trajectory,
    VisionFilter,
)

CALIB_RADIUS = 2.0  # m: calibration views are taken around the target position
# The filter's prior on the unknown scale k (L per metre, vision.filter): log k ~ N(0, 0.5^2), k in about [0.37, 2.7]
# at two standard deviations; the process floors (units of L, rad per sqrt(s)) admit what the model misses at rest.
LOG_K_PRIOR = (0.0, 0.5)
FILTER_FLOORS = (0.005, 0.002, 0.01)  # position, phi, log k random walk

Eye = Callable[[jax.Array, jax.Array], tuple[jax.Array, jax.Array]]  # (pose, key) -> (pixels (N, 2), visible (N,))


def calibration_poses(n, dtype):
    """The object turned through |theta| in [30, 150] deg at points around the target: the fused rectifier's views."""
    k = jnp.arange(n, dtype=dtype)
    ang = 2 * jnp.pi * k / jnp.maximum(n, 1)
    th = jnp.where(k % 2 == 0, 1.0, -1.0) * jnp.deg2rad(30.0 + 120.0 * k / jnp.maximum(n - 1, 1))
    return jnp.stack([CALIB_RADIUS * jnp.cos(ang), CALIB_RADIUS * jnp.sin(ang), th], axis=1)


class Choice(NamedTuple):
    """The motion direction and, under ``pushing_points = "margin"``, the contacts' offset chosen with it."""

    delta: jax.Array
    feasible: jax.Array
    w: jax.Array | None  # the lateral offset on the controller's polygon (units of L); None: offset_fraction
    fraction: jax.Array | None  # w over the half-width available at delta: what the true object gets


class ControllerModel(NamedTuple):
    """What the controller knows after the first image (image quantities only; units of L)."""

    target_px: jax.Array  # (N, 2) the target image
    nrm: Normaliser  # the image normalisation, fixed by the target image
    tq: jax.Array  # (N, 2) the target image, normalised
    delta: jax.Array  # the motion direction chosen by (22) (rad)
    choice: Choice  # the direction choice (under pushing_points = "margin", with the offset chosen with it)
    feasible: jax.Array  # a direction and pushing points exist (in the image and on the true object)
    pp: PushingPoints  # the pushing points on the controller's polygon
    n: jax.Array  # (2, 2) the contacts' inward normals in the motion frame (x right of d, y along d)
    r_norm: jax.Array  # (2,) |r_i|: the pushing points' distance from G
    r_cy: jax.Array  # the law's reference point P = G + r_cy d (0: G)
    piv0: jax.Array  # (2,) the prior sums of the "estimated" reference point
    visible: jax.Array  # the target and the first image show every feature
    noise: FilterNoise  # vision.filter: the measurement noise (from the target image and filter_sigma_px) and process noise
    pose0: FilterState  # vision.filter: the filter initialised from the first image (averaged over still_frames)


def frame_noise(noise: FilterNoise, anisotropy, frames: int = 1) -> FilterNoise:
    """One frame's measurement noise: ``measurement_noise``'s first-order figures (a fronto-parallel view) times
    the rectification's anisotropy (about 1 / sin(elevation): an oblique view stretches the image's errors up to
    that much in the similarity plane; image-only, ``rectifier_anisotropy``), over sqrt(frames) averaged."""
    f = jnp.maximum(jnp.where(jnp.isfinite(anisotropy), anisotropy, 1.0), 1.0) / jnp.sqrt(
        jnp.asarray(frames, noise.sigma_pos.dtype)
    )
    return noise._replace(sigma_pos=noise.sigma_pos * f, sigma_phi=noise.sigma_phi * f)


def front_of(settings: LoopSettings) -> Front:
    """The vision front-end's homography estimator and feature layout (static)."""
    return Front(settings.homography.value, settings.robust_loss, settings.inlier_px, settings.hypotheses, settings.outline)


def outline_of(q, settings: LoopSettings):
    """The features (leading rows of q) that form the object's outline polygon."""
    return q if settings.outline is None else q[: settings.outline]


class TrueContacts(NamedTuple):
    """Where the simulator puts the robots: the same pushing points on the true object."""

    pp: PushingPoints
    faces: object  # sim.ideal.Faces
    delta: jax.Array  # the controller's motion direction in the body frame (``true_delta``)


def true_delta(delta, settings: LoopSettings):
    """The controller's motion direction ``delta`` (its object frame) in the true object's body frame."""
    return delta + settings.frame_angle if settings.polygon else delta


def make_eye(p: RolloutParams, settings: LoopSettings) -> Eye:
    """The camera looking at the object.

    Args:
      p: the rollout's parameters (camera, box, pixel noise).
      settings: the settings (the feature kind).

    Returns:
      see(pose, key) -> (noisy pixels (N, 2), visible (N,)) of the object's features at ``pose``.
    """

    def see(pose, key):
        px, vis = project(
            p.camera, object_features_world(pose, p.box, settings.feature_kind, settings.feature_count, settings.polygon)
        )
        return add_pixel_noise(key, px, p.noise_px), vis

    return see


def still(see: Eye, n: int) -> Eye:
    """The camera over a scene at rest: the mean of ``n`` frames (``vision.still_frames``; 1: one frame, the paper).

    The target image, the calibration views and the first image are taken with nothing moving: averaging
    their frames divides the detector's noise by sqrt(n), and every later frame is measured against them.
    """
    if n == 1:
        return see

    def see_n(pose, key):
        px, vis = jax.vmap(lambda k: see(pose, k))(jax.random.split(key, n))
        return jnp.mean(px, axis=0), jnp.all(vis, axis=0)

    return see_n


def calibrate(see: Eye, tq, nrm, key, settings: LoopSettings, dtype) -> RectifierState:
    """The rectifier before the run: views of the object at a few orientations, fused (held and fused modes).

    Args:
      see: the camera (``make_eye``).
      tq, nrm: the normalised target image and its normaliser.
      key: the calibration views' noise key.
      settings: the settings (``calibration_views``, ``mode``).
      dtype: the rollout's floating type.

    Returns:
      The initial RectifierState (the uncalibrated one if there are no views or none is usable).
    """
    rect = initial_rectifier_state(dtype)
    if settings.calibration_views == 0 or settings.mode == RectifierMode.PER_FRAME:
        return rect
    see = still(see, settings.still_frames)
    poses = calibration_poses(settings.calibration_views, dtype)
    keys = jax.random.split(key, settings.calibration_views)

    def calib_frame(pose, key):
        px, vis = see(pose, key)
        hom = estimate_homography(tq, normalise_points(nrm, jnp.where(jnp.isfinite(px), px, 0.0)))
        fr = rectify_frame(hom.H, outline_of(tq, settings))
        usable = (hom.status == 0) & jnp.all(vis)
        return fr._replace(level=jnp.where(usable, fr.level, RectifierLevel.NONE).astype(jnp.int32))

    frames = jax.vmap(calib_frame)(poses, keys)
    T_c, _, ok_c = fuse_rectifiers(frames, outline_of(tq, settings))
    rect_c = initial_rectifier_state(dtype, T_c, weight=float(settings.calibration_views))
    return jax.tree.map(lambda a, b: jnp.where(ok_c, a, b), rect_c, rect)


def _choose(p: RolloutParams, s0: ImageState, poly_bar, settings: LoopSettings, dtype) -> Choice:
    """Eq. (22) under the friction cones (kept a safety angle inside: the polygon is an estimate)."""
    # A cone narrower than the safety angle admits no direction at all.
    half_angle = jnp.arctan(p.mu_c) - jnp.deg2rad(settings.cone_safety_deg)
    mu_safe = jnp.tan(jnp.maximum(half_angle, 0.0))
    if settings.pushing_points == PushingRule.MARGIN:
        return _choose_margin(p, s0, poly_bar, settings, dtype, mu_safe, half_angle > 0)

    def gated(margin_fn, **kw):  # no direction at all where the cone is narrower than the safety angle
        return lambda d: jnp.where(
            half_angle > 0, margin_fn(poly_bar, d, mu_safe, width_fraction=settings.offset_fraction, **kw), -1.0
        )

    unroll = settings.direction_search == DirectionSearch.UNROLLED
    cones = GridConstraint(at=gated(cone_margin), over=gated(cone_margins, unroll=unroll))
    constraints: tuple[GridConstraint, ...] = (cones,) if settings.friction_cones else ()
    if settings.choose_direction and settings.direction_set == DirectionSet.FACE_NORMALS:
        choice = choose_face_direction(
            p.gains, s0.rho_bar, s0.alpha_bar, s0.phi_bar, poly_bar, constraints, settings.max_curvature
        )
        return Choice(choice.delta, choice.feasible, None, None)
    if settings.choose_direction:
        choice = choose_direction(p.gains, s0.rho_bar, s0.alpha_bar, s0.phi_bar, constraints)
        return Choice(choice.delta, choice.feasible, None, None)
    delta = jnp.zeros((), dtype)
    return Choice(delta, jnp.min(jnp.stack([c(delta) for c in constraints])) >= 0 if constraints else jnp.array(True), None, None)


def _choose_margin(p: RolloutParams, s0: ImageState, poly_bar, settings: LoopSettings, dtype, mu_safe, cone_ok) -> Choice:
    """``pushing_points = "margin"``: the direction and the offset together (``control.choose_pushing``)."""
    choice = choose_pushing(
        p.gains,
        s0.rho_bar,
        s0.alpha_bar,
        s0.phi_bar,
        poly_bar,
        mu_safe,
        directions=_margin_directions(poly_bar, settings, dtype),
        cones=settings.friction_cones,
        min_offset=settings.min_offset,
        min_margin=settings.min_margin,
        widest=settings.offset_fraction if settings.margin_stance == MarginStance.WIDE else None,
    )
    feasible = choice.feasible & cone_ok if settings.friction_cones else choice.feasible
    return Choice(choice.delta, feasible, choice.w, choice.width_fraction)


def _margin_directions(poly_bar, settings: LoopSettings, dtype):
    """The directions the margin rule scores: the 0.25 deg grid (None), the face normals, or delta = 0 alone."""
    if not settings.choose_direction:
        return jnp.zeros((1,), dtype)
    if settings.direction_set == DirectionSet.FACE_NORMALS:
        return face_normal_directions(poly_bar)
    return None


def place_contacts(p: RolloutParams, poly_bar, choice: Choice, settings: LoopSettings, dtype):
    """The pushing points on the controller's polygon and, at the same offset fraction, on the true object.

    Returns:
      (PushingPoints on poly_bar, PushingPoints on the true polygon, the true polygon, the true direction).
    """
    if choice.w is None:
        pp_bar = pushing_points(poly_bar, choice.delta, p.mu_c, width_fraction=settings.offset_fraction)
        fraction: float | jax.Array | None = settings.offset_fraction
    else:  # "margin": the offset the selection scored (a candidate it checked, so pushing_points keeps it)
        pp_bar = pushing_points(poly_bar, choice.delta, p.mu_c, w=choice.w)
        fraction = choice.fraction
    # The simulator puts the robots on the true object's boundary at the same pushing points.
    poly_true = jnp.asarray(settings.polygon, dtype) if settings.polygon else box_features(p.box, "corners")
    delta_body = true_delta(choice.delta, settings)
    pp_true = pushing_points(poly_true, delta_body, p.mu_c, width_fraction=fraction)
    return pp_bar, pp_true, poly_true, delta_body


def initial_view(p: RolloutParams, settings: LoopSettings, see: Eye, keys, dtype):
    """The target image, the calibration and the first image: the controller's model and the true contacts.

    Args:
      keys: the pixel-noise keys of the target image, the calibration views and the first image.

    Returns:
      (ControllerModel, the rectifier after the first image, TrueContacts).
    """
    k_target, k_calib, k0 = keys
    at_rest = still(see, settings.still_frames)
    target_px, target_vis = at_rest(jnp.zeros(3, dtype), k_target)  # the object at rest at the target pose
    nrm = normaliser(target_px)
    tq = normalise_points(nrm, target_px)
    rect = calibrate(see, tq, nrm, k_calib, settings, dtype)
    # The first image: the state for delta = 0, then the direction choice (22).
    px0, vis0 = at_rest(p.start, k0)
    px0, w0 = detect(p, px0, vis0, k0)
    out0 = observe(
        target_px,
        px0,
        rect,
        settings.mode,
        0.0,
        w0,
        frame_gate=settings.frame_gate,
        hold_gate=settings.hold_gate,
        front=front_of(settings),
    )
    s0 = out0.state
    poly_bar = target_polygon(outline_of(tq, settings), out0.rectifier.T)  # the controller's model of the object (units of L)
    if settings.feature_kind == FeatureKind.CORNERS_MIDPOINTS:
        poly_bar = poly_bar[0::2]
    choice = _choose(p, s0, poly_bar, settings, dtype)
    delta, dir_ok = choice.delta, choice.feasible
    pp_bar, pp_true, poly_true, delta_body = place_contacts(p, poly_bar, choice, settings, dtype)
    # The law's reference point on the object, P = G + r_cy d (motion frame, units of L): 0 is G.
    r_cy = jnp.mean(pp_bar.r[:, 1]) if settings.reference_point != ReferencePoint.CENTROID else jnp.zeros((), dtype)
    # "estimated": least-squares sums (sum u dphi, sum dphi^2) of the object's sideways motion u against its turn,
    # started at the contact line with the weight of pivot_prior rad of turning (law.update_pivot_estimate).
    wp = jnp.asarray(settings.pivot_prior**2, dtype)
    e_hat, d_hat = motion_frame(delta)
    sigma_pos, sigma_phi = measurement_noise(outline_of(target_px, settings), jnp.asarray(settings.filter_sigma_px, dtype))
    a = lambda x: jnp.asarray(x, dtype)
    noise = FilterNoise(
        sigma_pos, sigma_phi, a(settings.filter_process), a(FILTER_FLOORS[0]), a(FILTER_FLOORS[1]), a(FILTER_FLOORS[2])
    )
    pose0, _ = filter_update(
        filter_init(a(LOG_K_PRIOR[0]), a(LOG_K_PRIOR[1]), dtype),
        s0.position,
        s0.phi_bar,
        out0.status != VisionStatus.DEGENERATE,
        frame_noise(noise, out0.anisotropy, settings.still_frames),
    )
    model = ControllerModel(
        target_px=target_px,
        nrm=nrm,
        tq=tq,
        delta=delta,
        choice=choice,
        feasible=dir_ok & pp_bar.feasible & pp_true.feasible,
        pp=pp_bar,
        n=jnp.stack([pp_bar.normals @ e_hat, pp_bar.normals @ d_hat], axis=1),
        r_norm=jnp.sqrt(jnp.sum(pp_bar.r**2, axis=1)),
        r_cy=r_cy,
        piv0=jnp.stack([r_cy * wp, wp]),
        visible=jnp.all(target_vis) & jnp.all(vis0),
        noise=noise,
        pose0=pose0,
    )
    return model, out0.rectifier, TrueContacts(pp_true, faces_of(poly_true, pp_true.edges, delta_body), delta_body)


def detect(p: RolloutParams, px, vis, key):
    """The feature detector's faults (``camera.dropout``, ``outlier_prob``): (pixels, weights (N,) or None).

    None when the detector has no faults (the paper's camera: the program is the one without them).  Their
    random draws come from a key folded from the frame's, so the Gaussian noise's stream stays as it was.
    """
    if p.dropout is None and p.outlier_prob is None:
        return px, None
    zero = jnp.zeros((), px.dtype)
    drop = zero if p.dropout is None else p.dropout
    outl = zero if p.outlier_prob is None else p.outlier_prob
    reach = jnp.asarray(paper.OUTLIER_PX, px.dtype) if p.outlier_px is None else p.outlier_px
    return corrupt_features(jax.random.fold_in(key, 7), px, vis, drop, outl, reach)


class Measurement(NamedTuple):
    """One camera frame as the controller sees it."""

    out: VisionOutput
    state: ImageState  # the controller's estimate at the law's reference point (this frame's, or the filter's)
    law: ImageState  # what the law (17)-(18) steers: ``state``, or with the bearing held in the endgame
    alpha_robots: jax.Array  # (2,) the robots' heading errors against the object's motion direction
    pivot_sums: jax.Array  # (2,) the "estimated" reference point's sums after this frame
    features_px: jax.Array
    marker_px: jax.Array  # (4, 2) rear markers, then front markers
    visible: jax.Array  # every feature and marker in the image
    tracked: jax.Array  # the law has a state this frame: the vision's, or the filter's prediction through a bad frame
    track: TrackMemory  # the filter after this frame, the endgame's bearing


def measure(
    c: FrameCarry, see: Eye, pose, robots, key, model: ControllerModel, p: RolloutParams, settings: LoopSettings
) -> Measurement:
    """Camera and vision: the image state (at the law's reference point) and the robots' headings.

    Args:
      c: the carry (rectifier, pivot memory).
      see: the camera (``make_eye``).
      pose, robots: the true object pose (3,) and robot poses (2, 3), seen through the camera only.
      key: this frame's noise key.
      model: the controller's model.
      p, settings: the rollout's parameters and settings.

    Returns:
      The frame's Measurement.
    """
    ko, km = jax.random.split(key)
    px, vis = see(pose, ko)
    px, weights = detect(p, px, vis, ko)
    rear, front = robot_markers_world(robots, settings.marker_height, settings.marker_spacing)
    mpx, mvis = project(p.camera, jnp.concatenate([rear, front]))
    mpx = add_pixel_noise(km, mpx, p.noise_px if p.marker_noise_px is None else p.marker_noise_px)
    delta = model.delta
    out = observe(
        model.target_px,
        px,
        c.rectifier,
        settings.mode,
        delta,
        weights,
        frame_gate=settings.frame_gate,
        hold_gate=settings.hold_gate,
        front=front_of(settings),
    )
    st = out.state
    tracked = out.status != VisionStatus.DEGENERATE
    flt = c.track.filter
    if settings.vision_filter == VisionFilter.EKF:
        # Predict with the twist the robots were commanded over the last frame, correct with this frame's state
        # (any rectified frame: similarity or, before one exists, affine, as the law itself would use); through a
        # frame without a state the prediction carries the law.
        flt = filter_predict(flt, c.track.twist[0], c.track.twist[1], settings.camera_dt, delta, model.noise)
        flt, _ = filter_update(flt, st.position, st.phi_bar, tracked, frame_noise(model.noise, out.anisotropy))
        st = filtered_state(flt, delta, st.scale)
        tracked = flt.initialised
    sums = c.pivot.sums
    if settings.reference_point == ReferencePoint.ESTIMATED:
        ok_prev = c.pivot.have_prev & (out.status == VisionStatus.OK)
        sums = jnp.where(
            ok_prev,
            update_pivot_estimate(
                sums, c.pivot.prev_pos, c.pivot.prev_phi, st.position, st.phi_bar, delta, settings.pivot_forget, model.piv0
            ),
            sums,
        )
        p_cy = pivot_estimate(sums)
    else:
        p_cy = model.r_cy
    if settings.reference_point != ReferencePoint.CENTROID:
        rho_p, alpha_p, phi_p, psi_p = reference_point_state(st.position, st.phi_bar, delta, p_cy)
        st = st._replace(rho_bar=rho_p, alpha_bar=alpha_p, phi_bar=phi_p, psi_bar=psi_p)
    law, holding, beta = st, c.track.holding, c.track.beta
    if settings.endgame_law == Endgame.HOLD_BEARING:
        law, holding, beta = hold_bearing(st, c.track, delta, flt, tracked, settings)
    mq = normalise_points(model.nrm, jnp.where(jnp.isfinite(mpx), mpx, 0.0))
    heading_bar = heading_from_markers(outline_of(model.tq, settings), out.rectifier.T, mq[:2], mq[2:])
    headings = c.track.headings
    if settings.vision_filter == VisionFilter.EKF:
        ok_h = jnp.all(jnp.isfinite(mpx), axis=1)[:2] & jnp.all(jnp.isfinite(mpx), axis=1)[2:] & (out.status == VisionStatus.OK)
        sig_h = heading_sigma(mpx[:2], mpx[2:], jnp.asarray(settings.filter_sigma_px, mpx.dtype))
        headings = heading_filter_step(headings, c.track.turn, settings.camera_dt, heading_bar, sig_h, ok_h)
        heading_bar = jnp.where(headings.initialised, headings.angle, heading_bar)
    theta_bar = st.phi_bar + delta
    alpha_robots = jnp.stack([wrap(heading_bar[0] - theta_bar), wrap(heading_bar[1] - theta_bar)])
    return Measurement(
        out=out,
        state=st,
        law=law,
        alpha_robots=alpha_robots,
        pivot_sums=sums,
        features_px=px,
        marker_px=mpx,
        visible=jnp.all(vis) & jnp.all(mvis),
        tracked=tracked,
        track=c.track._replace(filter=flt, holding=holding, beta=beta, headings=headings),
    )


def hold_bearing(st: ImageState, track: TrackMemory, delta, flt, tracked, settings: LoopSettings):
    """``control.endgame = "hold_bearing"``: near the target the bearing beta of the target is noise (the
    direction of a vector of a few pixels); the law (18) then turns on it, and (17) pulls when cos(alpha_bar) < 0.
    Below ``endgame_rho`` (with the filter, also below 3 standard deviations of its position) the bearing is held
    at its value on entry: alpha_bar = theta - beta_held, and rho_bar is the distance left along the held bearing
    (never negative: no pull once past the target).  It lets go above twice the threshold (the object was pushed
    away).

    Its limit (docs/robust.md): with beta held, alpha and phi turn together (psi = phi - alpha stays at its value
    on entry), and (18) drives phi to k_alpha * psi / (k_alpha - k_phi) rather than to 0: harmless when psi is
    about 0 on entry (the paper's law brings it there), an orientation error when the bearing on entry was off.
    A law on phi_bar alone (omega = k_phi phi_bar) avoids that but asks the robots to turn the object nearly in
    place, which they can only do by pulling: it lost contact in the noise-free paper pushes.

    Returns:
      (the law's state, holding, the held bearing).
    """
    thr = jnp.asarray(settings.endgame_rho, st.rho_bar.dtype)
    if settings.vision_filter == VisionFilter.EKF:
        thr = jnp.maximum(thr, 3.0 * position_sigma(flt))
    theta = st.phi_bar + delta
    beta_now = wrap(theta - st.alpha_bar)
    enter = ~track.holding & tracked & (st.rho_bar < thr)
    leave = track.holding & (st.rho_bar > 2.0 * thr)
    holding = (track.holding | enter) & ~leave
    beta = jnp.where(enter, beta_now, track.beta)
    alpha = wrap(theta - beta)
    rho = jnp.maximum(st.rho_bar * jnp.cos(beta_now - beta), 0.0)  # the distance left along the held bearing
    held = st._replace(rho_bar=rho, alpha_bar=alpha, psi_bar=wrap(st.phi_bar - alpha))
    return jax.tree.map(lambda a, b: jnp.where(holding, a, b), held, st), holding, beta


def command(m: Measurement, c: FrameCarry, model: ControllerModel, p: RolloutParams, settings: LoopSettings):
    """The law: the object's twist (17)-(18), the robots' speeds (27) and turn rates (28), saturated.

    Returns:
      (v, w, speed (2,), turn (2,), the saturation's factor on v and w).
    """
    st = m.law
    v, w = object_command(p.gains, st.rho_bar, st.alpha_bar, st.phi_bar)
    if settings.max_curvature > 0:
        w = limit_curvature(w, v, settings.max_curvature)
    if settings.contact_speeds == ContactSpeeds.NORMAL:
        vL, vR = contact_keeping_speeds(v, w, model.pp.r[0], model.pp.r[1], model.n[0], model.n[1])
    else:
        vL, vR = robot_speeds(v, w, model.pp.r[0, 0], model.pp.r[1, 0])
    if settings.feedforward_rate == FeedforwardRate.MEASURED:
        # The object's turn over the last frame, from two images: what the robots' heading must follow, whatever
        # the robots' speed limits and ramps did to the commanded twist.
        ok = c.feedforward.have & (m.out.status == VisionStatus.OK)
        w_ff = jnp.where(ok, wrap(st.phi_bar - c.feedforward.prev_phi) / settings.camera_dt, 0.0)
    else:
        w_ff = w
    wL, wR = robot_turn_rates(p.gains, m.alpha_robots[0], m.alpha_robots[1], w_ff, settings.feedforward)
    # Saturate both speeds by one factor: their ratio sets the object's turn (27).
    speed = jnp.stack([vL, vR])
    sat = jnp.minimum(1.0, p.max_speed / jnp.maximum(jnp.max(jnp.abs(speed)), 1e-12))
    turn = jnp.clip(jnp.stack([wL, wR]), -p.max_turn, p.max_turn)
    return v, w, speed * sat, turn, sat


class FrameJudgement(NamedTuple):
    """What the controller's own signals say of one frame, before the plant moves."""

    degenerate: jax.Array  # the law has no state this frame (``Measurement.tracked`` false)
    n_degen: jax.Array  # consecutive degenerate frames
    pulling: jax.Array  # a robot was asked to pull (it backs off, "regain", or stops at the face, "strict")
    n_pull: jax.Array  # consecutive pulling frames
    viol21: jax.Array  # condition (21) violated: |alpha_bar| or |psi_bar| beyond pi/2
    viol23: jax.Array  # condition (23) violated: the angular-speed margin is negative
    code: jax.Array  # the first terminal Failure of the frame under ``settings.contact_semantics`` (NONE if none)
    strict_code: jax.Array  # the same under the strict semantics (the strict grade)


def judge(c: FrameCarry, m: Measurement, v, w, speed, pose, model: ControllerModel, settings: LoopSettings) -> FrameJudgement:
    """The frame's controller-side events and the first failure among them (failures.first_failure).

    Under both semantics a NaN, a feature out of view, a vision degenerate beyond its grace time (and, with
    ``strict_angular_speed``, (23)) end the rollout; under "strict" also a pull longer than ``pull_grace``
    (CONTACT_LOST) and v < 0 (FORWARD_MOTION).  Under "regain" those two are counted, not terminal.
    """
    st = m.state
    # No state for the law this frame (with the filter: not yet initialised; it predicts through bad frames) ...
    degenerate = ~m.tracked
    # ... and the vision's own count of frames without a state, which fails the rollout beyond its grace time.
    n_degen = jnp.where(m.out.status == VisionStatus.DEGENERATE, c.n_degen + 1, 0)
    pulling = (jnp.min(speed) < 0) & ~degenerate
    n_pull = jnp.where(pulling, c.n_pull + 1, 0)
    viol21 = (jnp.abs(st.alpha_bar) > jnp.pi / 2) | (jnp.abs(st.psi_bar) > jnp.pi / 2)
    viol23 = angular_speed_margin(v, w, model.r_norm[0], model.r_norm[1]) < 0
    finite = jnp.all(jnp.isfinite(jnp.stack([st.rho_bar, st.alpha_bar, st.phi_bar, v, w]))) & jnp.all(jnp.isfinite(pose))
    both = {
        Failure.NUMERICAL: ~finite,
        Failure.OUT_OF_VIEW: ~m.visible,
        Failure.VISION_DEGENERATE: n_degen > settings.degenerate_grace,
        Failure.ANGULAR_SPEED: viol23 & ~degenerate & jnp.array(settings.strict_angular_speed),
    }
    strict = {**both, Failure.FORWARD_MOTION: (v < 0) & ~degenerate, Failure.CONTACT_LOST: n_pull > settings.pull_grace}
    strict_code = first_failure(strict)
    code = strict_code if settings.contact_semantics == ContactSemantics.STRICT else first_failure(both)
    return FrameJudgement(degenerate, n_degen, pulling, n_pull, viol21, viol23, code, strict_code)


def accumulate(acc: Accumulators, j: FrameJudgement, m: Measurement, act, min_speed_cmd, drift, t) -> Accumulators:
    """The summary's running extremes and counts, after one frame (``act``: the robots acted in it; ``t``: its time)."""
    return Accumulators(
        min_speed=jnp.where(act & ~j.degenerate, jnp.minimum(acc.min_speed, min_speed_cmd), acc.min_speed),
        max_alpha=jnp.where(act, jnp.maximum(acc.max_alpha, jnp.abs(m.state.alpha_bar)), acc.max_alpha),
        max_drift=jnp.maximum(acc.max_drift, drift),
        n21=acc.n21 + (act & j.viol21),
        n23=acc.n23 + (act & j.viol23),
        naff=acc.naff + (act & (m.out.status == VisionStatus.AFFINE_ONLY)),
        npull=acc.npull + (act & j.pulling),
        t21=jnp.where(jnp.isnan(acc.t21) & act & j.viol21, t, acc.t21),
    )


def frame_record(t, pose, pose_next, robots, m: Measurement, cmd, on_face, act, delta_body, dt) -> FrameRecord:
    """What the trajectory keeps of one frame (``cmd``: the law's (v, omega), the robots' speeds and turn rates;
    ``delta_body``: the motion direction on the true object, ``true_delta``)."""
    st = m.state
    v, w, speed, turn = cmd
    # The object's actual twist over the frame: G's displacement along the motion direction, and its turn.
    dtheta = wrap(pose_next[2] - pose[2])
    _, d_mid = motion_frame(pose[2] + delta_body + 0.5 * dtheta)
    return FrameRecord(
        t=t,
        object_pose=pose,
        robot_pose=robots,
        est_state=jnp.stack([st.rho_bar, st.alpha_bar, st.phi_bar]),
        true_state=polar_state(pose, delta_body),
        cmd=jnp.stack([v, w]),
        robot_cmd=jnp.stack([speed, turn], axis=1),
        contact=jnp.stack([on_face[0], on_face[1]]) & act,
        valid=act,
        features_px=m.features_px,
        marker_px=jnp.stack([m.marker_px[:2], m.marker_px[2:]], axis=1),
        object_vel=jnp.stack([jnp.dot(pose_next[:2] - pose[:2], d_mid), dtheta]) / dt,
        vision_status=m.out.status.astype(jnp.int32),
    )


def strict_grade(s: StrictGrade, running, j: FrameJudgement, lost, moved, reached, t, dt) -> StrictGrade:
    """The strict grade after one frame (``running``: the rollout ran into this frame; ``lost``: the plant lost a
    contact; ``moved``: the robots moved; ``reached``: the true pose after the frame meets rho_frac and phi_tol)."""
    live = s.alive & running
    fail = live & (j.strict_code != Failure.NONE)
    lost = live & ~fail & lost
    conv = live & ~fail & ~lost & moved & reached
    return StrictGrade(
        alive=s.alive & ~fail & ~lost & ~conv,
        failure=jnp.where(fail, j.strict_code, jnp.where(lost, jnp.int32(Failure.CONTACT_LOST), s.failure)),
        t_fail=jnp.where(fail, t, jnp.where(lost, t + dt, s.t_fail)),
        converged=s.converged | conv,
        t_conv=jnp.where(conv, t + dt, s.t_conv),
    )


def image_stop(c: FrameCarry, m: Measurement, settings: LoopSettings) -> tuple[jax.Array, jax.Array]:
    """The controller's own stop rule: (frames in a row with the vision OK and rho_bar < stop_rho and
    |phi_bar| < stop_phi, or rho_bar < stop_rho_min; whether that reaches ``stop_frames``).  Never with ``stop_rule = "ground_truth"`` or ``smooth``."""
    near = (m.state.rho_bar < settings.stop_rho) & (jnp.abs(m.state.phi_bar) < settings.stop_phi)
    near = (near | (m.state.rho_bar < settings.stop_rho_min)) & (m.out.status == VisionStatus.OK)
    n_near = jnp.where(near, c.n_near + 1, 0)
    on = settings.stop_rule == StopRule.IMAGE and not settings.smooth
    return n_near, (n_near >= settings.stop_frames) & jnp.array(on)


def frame_step(
    c: FrameCarry, key, see: Eye, model: ControllerModel, plant: Plant, p: RolloutParams, rho0, settings: LoopSettings
) -> tuple[FrameCarry, tuple[FrameRecord, SmoothSignals | None]]:
    """One camera frame: see, decide, check the failures and the stop rule, and move the plant ``substeps`` steps.

    Args:
      c: the carry from the previous frame.
      key: this frame's noise key.
      see, model, plant, p: the camera, the controller's model, the plant and the rollout's parameters.
      rho0: the start distance (m).
      settings: the settings.

    Returns:
      (the next carry, (this frame's FrameRecord, its SmoothSignals or None)).
    """
    dtype, dt = settings.float_dtype, settings.camera_dt
    t = c.frame.astype(dtype) * dt
    pose, robots = plant.object_pose(c.plant), plant.robot_poses(c.plant)
    m = measure(c, see, pose, robots, key, model, p, settings)
    v, w, speed, turn, sat = command(m, c, model, p, settings)
    j = judge(c, m, v, w, speed, pose, model, settings)
    n_near, stop_now = image_stop(c, m, settings)
    fail_now = c.alive & (j.code != Failure.NONE)
    act = c.alive if settings.smooth else c.alive & ~fail_now
    stop_now = act & stop_now
    move = act & ~stop_now & ~j.degenerate  # no state (within the grace time) or stopped: the robots stand still
    min_speed_cmd = jnp.min(speed)
    floor = 0.0 if settings.contact_semantics == ContactSemantics.STRICT else -jnp.inf  # "strict": stop at the face
    speed = jnp.where(move, jnp.maximum(speed, floor), 0.0)
    turn = jnp.where(move, turn, 0.0)
    pstate_n, on_face, plant_code = plant.step(c.plant, speed, turn)
    pstate_n = jax.tree.map(lambda a, b: jnp.where(act & ~stop_now, a, b), pstate_n, c.plant)
    lost = act & ~stop_now & (plant_code != Failure.NONE)
    failure = jnp.where(fail_now, j.code, jnp.where(lost, plant_code, c.failure))
    t_fail = jnp.where(fail_now, t, jnp.where(lost, t + dt, c.t_fail))
    pose_n = plant.object_pose(pstate_n)
    drift_n = plant.drift(pstate_n)
    ts = polar_state(pose_n, model.delta)
    reached = (ts[0] < settings.rho_frac * rho0) & (jnp.abs(ts[2]) < settings.phi_tol)
    gt_stop = act & ~stop_now & ~lost & reached & (settings.stop_rule == StopRule.GROUND_TRUTH) & (not settings.smooth)
    rec = frame_record(t, pose, pose_n, robots, m, (v, w, speed, turn), on_face, act, true_delta(model.delta, settings), dt)
    # What study.optimize builds its smooth objective from: the true state after the frame's motion,
    # the smallest commanded robot speed (before the robots refuse to pull) and the commands.
    sig = (
        SmoothSignals(true_state=ts, min_speed=min_speed_cmd, cmd=jnp.stack([v, w]), valid=act, drift=drift_n)
        if settings.smooth
        else None
    )
    # "estimated": only frames in which the robots pushed count: the next frame's motion is theirs.
    pivot = (
        PivotMemory(m.pivot_sums, m.state.position, m.state.phi_bar, move)
        if settings.reference_point == ReferencePoint.ESTIMATED
        else c.pivot
    )
    carry = FrameCarry(
        plant=pstate_n,
        rectifier=m.out.rectifier,
        alive=act if settings.smooth else act & ~stop_now & ~lost & ~gt_stop,
        failure=failure,
        t_fail=t_fail,
        stopped=c.stopped | stop_now | gt_stop,
        t_stop=jnp.where(stop_now, t, jnp.where(gt_stop, t + dt, c.t_stop)),
        n_near=n_near,
        strict=strict_grade(c.strict, c.alive, j, plant_code != Failure.NONE, act & ~stop_now, reached, t, dt),
        acc=accumulate(c.acc, j, m, act, min_speed_cmd, drift_n, t),
        n_degen=j.n_degen,
        n_pull=j.n_pull,
        frame=c.frame + 1,
        pivot=pivot,
        feedforward=FeedforwardMemory(m.state.phi_bar, m.out.status == VisionStatus.OK),
        track=m.track._replace(twist=jnp.where(move, sat, 0.0) * jnp.stack([v, w]), turn=turn),
    )
    return carry, (rec, sig)


def initial_carry(p: RolloutParams, model: ControllerModel, rect: RectifierState, plant: Plant, dtype) -> FrameCarry:
    """The carry before the first frame: a failure already if the start cannot be pushed, seen or computed.

    Args:
      p: the rollout's parameters.
      model: the controller's model (feasibility, visibility, the pivot prior).
      rect: the rectifier after the first image.
      plant: the plant (its initial state).
      dtype: the rollout's floating type.

    Returns:
      The FrameCarry of frame 0.
    """
    nan = jnp.array(jnp.nan, dtype)
    fail0 = jnp.where(model.feasible, Failure.NONE, Failure.NO_FEASIBLE_PUSHING_POINTS).astype(jnp.int32)
    fail0 = jnp.where(model.visible, fail0, jnp.int32(Failure.OUT_OF_VIEW))
    fail0 = jnp.where(jnp.all(jnp.isfinite(p.start)), fail0, jnp.int32(Failure.NUMERICAL))
    t_fail0 = jnp.where(fail0 == Failure.NONE, nan, 0.0)
    return FrameCarry(
        plant=plant.state0,
        rectifier=rect,
        alive=fail0 == Failure.NONE,
        failure=fail0,
        t_fail=t_fail0,
        stopped=jnp.array(False),
        t_stop=nan,
        n_near=jnp.int32(0),
        strict=StrictGrade(alive=fail0 == Failure.NONE, failure=fail0, t_fail=t_fail0, converged=jnp.array(False), t_conv=nan),
        acc=Accumulators.zeros(dtype),
        n_degen=jnp.int32(0),
        n_pull=jnp.int32(0),
        frame=jnp.int32(0),
        pivot=PivotMemory(model.piv0, jnp.zeros(2, dtype), jnp.zeros((), dtype), jnp.array(False)),
        feedforward=FeedforwardMemory(jnp.zeros((), dtype), jnp.array(False)),
        track=TrackMemory(
            filter=model.pose0,
            twist=jnp.zeros(2, dtype),
            headings=heading_filter_init(2, dtype),
            turn=jnp.zeros(2, dtype),
            holding=jnp.array(False),
            beta=jnp.zeros((), dtype),
        ),
    )


def summarise(c: FrameCarry, plant: Plant, model: ControllerModel, rho0, settings: LoopSettings) -> Summary:
    """The Summary of a rollout from its last carry: the true final errors graded against the user's tolerance
    (failures.Outcome), the failure and its phase, and the strict grade.

    Args:
      c: the last carry.
      plant: the plant (the final object pose).
      model: the controller's model (the chosen direction).
      rho0: the start distance (m).
      settings: the settings (the tolerance, the endgame distance).

    Returns:
      The rollout's Summary.
    """
    nan = jnp.array(jnp.nan, c.t_stop.dtype)
    ts = polar_state(plant.object_pose(c.plant), model.delta)
    ended = c.failure != Failure.NONE
    within = (ts[0] < settings.pos_tol) & (jnp.abs(ts[2]) < settings.ori_tol)
    outcome = jnp.where(
        within, Outcome.CONVERGED, jnp.where(c.stopped & ~ended, Outcome.STOPPED_OUTSIDE_TOLERANCE, Outcome.FAILED)
    ).astype(jnp.int32)
    failed = outcome == Outcome.FAILED
    failure = jnp.where(failed, jnp.where(ended, c.failure, jnp.int32(Failure.NOT_CONVERGED)), jnp.int32(Failure.NONE))
    phase = jnp.where(failed, jnp.where(ts[0] < settings.endgame, Phase.ENDGAME, Phase.EARLY), Phase.NONE)
    strict_failure = jnp.where(
        (c.strict.failure == Failure.NONE) & ~c.strict.converged, jnp.int32(Failure.NOT_CONVERGED), c.strict.failure
    )
    converged = outcome == Outcome.CONVERGED
    a = c.acc
    return Summary(
        converged=converged,
        t_converge=jnp.where(converged & c.stopped, c.t_stop, nan),
        final_pos_err=ts[0],
        final_ori_err=jnp.abs(ts[2]),
        min_push_speed=a.min_speed,
        max_abs_alpha=a.max_alpha,
        max_drift=a.max_drift,
        n_viol_21=a.n21,
        n_viol_23=a.n23,
        n_affine=a.naff,
        n_pull=a.npull,
        failure=failure,
        t_failure=jnp.where(failed & ended, c.t_fail, nan),
        delta=model.delta,
        rho0=rho0,
        outcome=outcome,
        t_stop=c.t_stop,
        failure_phase=phase.astype(jnp.int32),
        ended_by=c.failure,
        t_viol_21=a.t21,
        strict_converged=c.strict.converged & (strict_failure == Failure.NONE),
        t_strict_converge=c.strict.t_conv,
        strict_failure=strict_failure,
        t_strict_failure=c.strict.t_fail,
    )


def batched_like(tree, ref: jax.Array):
    """``tree`` unchanged, bit for bit, but under ``vmap`` batched wherever ``ref`` is: a ``where`` whose two
    branches are the same leaf.  For the scan's initial carry: constants in it (zeros, flags) are otherwise
    unbatched, and the scan's batching rule then traces the whole frame a second time once it finds the frame
    makes them batched (on a 2-core CPU: the MJX loop's tracing 10.4-11.2 s without, 9.3 s with it,
    `benchmarks/trace_time.py`; the ideal plant's carry is batched already)."""
    tie = jnp.isfinite(jnp.ravel(ref)[0])
    return jax.tree.map(lambda x: jnp.where(tie, x, x), tree)


def _scan_frames(step, carry0: FrameCarry, keys, settings: LoopSettings):
    """Run every frame: (last carry, records decimated by ``record_every`` or None, smooth signals or None)."""
    R = settings.record_every
    if settings.smooth:
        # Every frame's smooth signals (for the objective), the decimated trajectory only if asked for.
        carry, (recs, sig) = jax.lax.scan(step, carry0, keys)
        n_rec = settings.n_frames // R if R > 0 else 0
        return carry, (jax.tree.map(lambda x: x[: n_rec * R : R], recs) if R > 0 else None), sig
    if R > 0:
        n_rec = settings.n_frames // R
        blocks = keys[: n_rec * R].reshape(n_rec, R, *keys.shape[1:])

        def block(c, ks):
            c, (recs, _) = jax.lax.scan(step, c, ks)
            return c, jax.tree.map(lambda x: x[0], recs)

        carry, recs = jax.lax.scan(block, carry0, blocks)
        return carry, recs, None
    if settings.frame_kernel == FrameKernel.LANES:
        return scan_as_lanes(lambda c, k: step(c, k)[0], carry0, keys), None, None
    if settings.frame_kernel == FrameKernel.PALLAS:
        return pallas_frames(lambda c, k: step(c, k)[0], carry0, keys), None, None
    carry, _ = jax.lax.scan(lambda c, k: (step(c, k)[0], None), carry0, keys)
    return carry, None, None


def _in_dtype(params: RolloutParams, dtype) -> RolloutParams:
    return jax.tree.map(lambda x: jnp.asarray(x, dtype) if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating) else x, params)


def _begin(p: RolloutParams, settings: LoopSettings, see: Eye, dtype):
    """The rollout's keys and ``initial_view``: (model, rectifier, true contacts, the key of the frames)."""
    k_target, k_calib, k_run = jax.random.split(p.key, 3)
    k0, k_run = jax.random.split(k_run)
    model, rect, contacts = initial_view(p, settings, see, (k_target, k_calib, k0), dtype)
    return model, rect, contacts, k_run


def start_view(params: RolloutParams, settings: LoopSettings) -> tuple[ControllerModel, TrueContacts]:
    """The start of :func:`rollout` alone: what the controller chose from its first image, and where the robots stand.

    The same program as the rollout's start (its noise keys, its kernels), so the choice is the one the rollout
    made: for asking why a rollout failed (``sweeps/margin_offsets.py``).  One rollout (no batch axis).
    """
    with kernel_style(settings.vision_kernels):
        dtype = settings.float_dtype
        p = _in_dtype(params, dtype)
        model, _, contacts, _ = _begin(p, settings, make_eye(p, settings), dtype)
        return model, contacts


def rollout(params: RolloutParams, settings: LoopSettings) -> RolloutOutput:
    """One closed-loop rollout on the plant ``settings.backend``.

    Args:
      params: one rollout's RolloutParams (no batch axis).
      settings: the static LoopSettings.

    Returns:
      RolloutOutput(summary, trajectory (``record_every`` > 0, else None), smooth signals (``smooth``, else None)).
    """
    with kernel_style(settings.vision_kernels):
        start = loop_start(params, settings)
        carry, recs, sig = _scan_frames(start.step, start.carry, start.keys, settings)
        traj = None if recs is None else Trajectory(**recs._asdict(), target_px=start.model.target_px)
        summary = summarise(carry, start.plant, start.model, start.rho0, settings)
        return RolloutOutput(summary=summary, trajectory=traj, signals=sig)


class LoopStart(NamedTuple):
    """What a rollout's frames start from (``loop_start``).

    step: one camera frame, ``(FrameCarry, key) -> (FrameCarry, (FrameRecord, signals))`` (``frame_step`` bound
      to this rollout's eye, model, plant and parameters).
    carry: the first frame's FrameCarry.  keys: (n_frames, ...) each frame's key.
    plant, model, rho0: the plant, the controller's model from the first image, the start distance (m).
    """

    step: Callable
    carry: FrameCarry
    keys: jax.Array
    plant: Plant
    model: ControllerModel
    rho0: jax.Array


def loop_start(params: RolloutParams, settings: LoopSettings) -> LoopStart:
    """The start of :func:`rollout`: the first image, the plant, the first carry and the frame to scan.

    Trace it (and call its ``step``) inside ``vision.kernel_style(settings.vision_kernels)``, as ``rollout``
    does; one rollout (no batch axis).  For measuring one frame alone (``benchmarks/frame_roofline.py``).
    """
    dtype = settings.float_dtype
    p = _in_dtype(params, dtype)
    see = make_eye(p, settings)
    model, rect, contacts, k_run = _begin(p, settings, see, dtype)
    plant = get_plant(settings.backend)(p, settings, p.start, contacts.delta, contacts.pp, contacts.faces)
    rho0 = jnp.sqrt(jnp.sum(p.start[:2] ** 2))
    carry0 = batched_like(initial_carry(p, model, rect, plant, dtype), p.start)
    keys = jax.random.split(k_run, settings.n_frames)
    step = functools.partial(frame_step, see=see, model=model, plant=plant, p=p, rho0=rho0, settings=settings)
    return LoopStart(step=step, carry=carry0, keys=keys, plant=plant, model=model, rho0=rho0)


@functools.cache
def batched_rollout(settings: LoopSettings):
    """The jitted rollout over a batch of RolloutParams (leading axis on every leaf); one per settings.

    The rollout is traced unbatched (an inner ``jax.jit``) and the batch axis is added to its program, rather
    than its Python traced under ``vmap``: the functions it calls several times
    (``vision.kernels.traced_once``) are then traced once and batched once.  XLA inlines the inner call: the
    compiled program is the same.
    """
    return jax.jit(jax.vmap(jax.jit(functools.partial(rollout, settings=settings))))
