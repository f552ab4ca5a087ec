"""What a rollout takes and gives: static settings, per-rollout parameters, and the outputs.

``LoopSettings`` shapes the compiled program (static: hashable, one compilation
per value); its string options are ``enum.StrEnum`` members, converted and
checked once, at construction, so a typo fails before any tracing with the
allowed values in the message.  ``RolloutParams`` are the per-rollout arrays
(vmap over any leaf).  ``rollout`` returns a ``RolloutOutput``.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .. import paper
from ..control import Gains
from ..sim.camera import Camera, look_at
from ..sim.plant import plant_names
from ..vision import KernelStyle, RectifierMode


class FeatureKind(enum.StrEnum):
    """The image features on the object's top face."""

    CORNERS = "corners"
    CORNERS_MIDPOINTS = "corners+midpoints"
    TEXTURE = "texture"  # the corners, then feature_count - 4 points inside the face


class DirectionSet(enum.StrEnum):
    """The directions eq. (22) chooses from: "any" (the paper) or the faces' inward normals only."""

    ANY = "any"
    FACE_NORMALS = "face_normals"


class PushingRule(enum.StrEnum):
    """How the pushing points are chosen: at a fixed fraction of the half-width after (22) ("offset", the paper's
    setup), or together with the direction by a margin ("margin", ``control.selection``)."""

    OFFSET = "offset"
    MARGIN = "margin"


class MarginStance(enum.StrEnum):
    """The "margin" rule's offset at the chosen direction: the one of largest margin ("margin", the narrowest as a
    rule: the turning-rate and face-room margins grow as the contacts near the centre line), or the widest
    admissible one up to robots.offset_fraction of the half-width ("wide": the long lever sticking contacts need,
    docs/shapes.md)."""

    MARGIN = "margin"
    WIDE = "wide"


class FeedforwardRate(enum.StrEnum):
    """The omega fed forward into (28): the law's (18), or the object's measured turn over the last frame."""

    COMMAND = "command"
    MEASURED = "measured"


class ContactSpeeds(enum.StrEnum):
    """The robots' speeds: the paper's (27), or each contact's normal velocity (law.contact_keeping_speeds)."""

    PAPER = "paper"
    NORMAL = "normal"


class ReferencePoint(enum.StrEnum):
    """The point the law steers: G (the paper), on the contact line, or estimated from the image."""

    CENTROID = "centroid"
    CONTACT_LINE = "contact_line"
    ESTIMATED = "estimated"


class IdealPivot(enum.StrEnum):
    """The ideal plant's non-holonomic point: G (the paper's (15)) or on the line of the contacts."""

    CENTROID = "centroid"
    CONTACT_LINE = "contact_line"


class StopRule(enum.StrEnum):
    """What stops the robots: the controller's image state ("image") or the true pose ("ground_truth", the
    evaluation of earlier versions, which no real robot could run)."""

    IMAGE = "image"
    GROUND_TRUTH = "ground_truth"


class ContactSemantics(enum.StrEnum):
    """A robot asked to pull: "regain" = it backs off and pushes again when its command turns positive (a contact
    is lost only when it cannot be regained); "strict" = the paper's reading (pulling, or v < 0, ends the rollout)."""

    REGAIN = "regain"
    STRICT = "strict"


class VisionFilter(enum.StrEnum):
    """The image state the law uses: each frame's alone ("none", the paper) or an EKF over frames ("ekf")."""

    NONE = "none"
    EKF = "ekf"


class HomographyMethod(enum.StrEnum):
    """How each frame's homography is estimated (vision.homography)."""

    DLT = "dlt"  # the normalised DLT (the paper)
    IRLS = "irls"  # reweighted by a robust loss
    HYPOTHESES = "hypotheses"  # minimal-set hypotheses scored on the device, then IRLS on the inliers


class Endgame(enum.StrEnum):
    """The law near the target: as it is ("paper") or with the target's bearing held ("hold_bearing")."""

    PAPER = "paper"
    HOLD_BEARING = "hold_bearing"


class FrameKernel(enum.StrEnum):
    """How the horizon's frames are compiled (loop.lanes, loop.kernel): "xla" (the frame over arrays of the batch,
    the reference), "lanes" (every scalar of a rollout one array over the batch: elementwise work XLA fuses) or
    "pallas" (the whole horizon one Pallas kernel per block of rollouts; interpreted off a GPU)."""

    XLA = "xla"
    LANES = "lanes"
    PALLAS = "pallas"


class DirectionSearch(enum.StrEnum):
    """How eq. (22)'s search evaluates the friction cones over its grid (``control.cone_margins``): "loop" (its
    offsets one loop trip each, the reference) or "unrolled" (the loop written out: on a CPU the start 3-5x
    faster; on a GPU 15x slower, BENCHMARKS.md).  The same operations, the values to an ulp."""

    LOOP = "loop"
    UNROLLED = "unrolled"


class DType(enum.StrEnum):
    """The rollout's floating-point type."""

    FLOAT32 = "float32"
    FLOAT64 = "float64"


def _as_enum(name: str, cls: type[enum.StrEnum], value) -> enum.StrEnum:
    try:
        return cls(value)
    except ValueError:
        raise ValueError(f"unknown {name} {value!r}; choose one of {[m.value for m in cls]}") from None


_ENUM_FIELDS = {
    "feature_kind": FeatureKind,
    "direction_set": DirectionSet,
    "feedforward_rate": FeedforwardRate,
    "contact_speeds": ContactSpeeds,
    "reference_point": ReferencePoint,
    "ideal_pivot": IdealPivot,
    "dtype": DType,
    "vision_kernels": KernelStyle,
    "frame_kernel": FrameKernel,
    "direction_search": DirectionSearch,
    "stop_rule": StopRule,
    "contact_semantics": ContactSemantics,
    "vision_filter": VisionFilter,
    "homography": HomographyMethod,
    "endgame_law": Endgame,
    "pushing_points": PushingRule,
    "margin_stance": MarginStance,
}


@dataclasses.dataclass(frozen=True)
class LoopSettings:
    """Options that shape the compiled program (static).  Times in frames of the camera.

    The defaults are the paper's experiment (``pushvs_jax.paper``) at the config's default rates.
    """

    backend: str = paper.BACKEND  # a registered plant (sim.plant.plant_names()): "ideal" | "mjx"
    n_frames: int = 1200  # camera frames in the horizon
    substeps: int = 5  # plant steps per camera frame
    dt: float = 0.02  # plant time step (s)
    record_every: int = 0  # camera frames per trajectory sample (0: summary only)
    mode: RectifierMode = RectifierMode.FUSED
    calibration_views: int = paper.CALIBRATION_VIEWS  # views of the object turned in place, fused before the run (held/fused)
    feature_kind: FeatureKind = FeatureKind.CORNERS
    choose_direction: bool = paper.CHOOSE_DIRECTION  # eq. (22); False: delta = 0
    direction_set: DirectionSet = DirectionSet.ANY  # (22) over "any" direction or the "face_normals" only
    friction_cones: bool = paper.FRICTION_CONES  # add the pushing points' friction cones to (22)
    strict_angular_speed: bool = paper.STRICT_ANGULAR_SPEED  # (23) violated is a failure, not only counted
    feedforward: bool = paper.FEEDFORWARD  # the object's omega fed forward into (28)
    feedforward_rate: FeedforwardRate = FeedforwardRate.COMMAND
    max_curvature: float = paper.MAX_CURVATURE  # rad per object size L: |omega| <= max_curvature * v (0: off)
    contact_speeds: ContactSpeeds = ContactSpeeds.PAPER
    reference_point: ReferencePoint = ReferencePoint.CENTROID
    pivot_prior: float = paper.PIVOT_PRIOR  # rad: "estimated" starts at the contact line with this much turning
    pivot_forget: float = paper.PIVOT_FORGET  # per camera frame: "estimated" forgets older motion
    ideal_pivot: IdealPivot = IdealPivot.CENTROID
    frame_gate: float = paper.FRAME_GATE
    hold_gate: float = paper.HOLD_GATE
    rho_frac: float = paper.RHO_FRAC  # converged: rho < rho_frac * rho_0 ...
    phi_tol: float = paper.PHI_TOL  # ... and |phi| < phi_tol (rad)
    degenerate_grace: int = 20  # camera frames of "vision degenerate" tolerated
    pull_grace: int = 5  # camera frames a robot may be asked to pull (it stops instead) before contact counts as lost
    offset_fraction: float = paper.OFFSET_FRACTION  # pushing points' lateral offset, fraction of the half-width
    cone_safety_deg: float = paper.CONE_SAFETY_DEG  # the direction choice keeps this far inside the friction cones
    robot_radius: float = paper.ROBOT_RADIUS
    marker_height: float = paper.MARKER_HEIGHT
    marker_spacing: float = paper.MARKER_SPACING
    dtype: DType = DType.FLOAT32
    smooth: bool = False  # differentiable mode (study.optimize): no event stops the rollout; per-frame signals returned
    vision_kernels: KernelStyle = KernelStyle.AUTO  # how the vision's linear algebra is written (vision.kernels)
    frame_kernel: FrameKernel = FrameKernel.XLA  # how the horizon's frames are compiled (FrameKernel)
    direction_search: DirectionSearch = DirectionSearch.LOOP  # how (22)'s cone margins are evaluated (DirectionSearch)
    mjx_speed_cap: float = paper.MJX_SPEED_CAP  # m/s: the MJX plant's robots never exceed this (quasi-static)
    stop_rule: StopRule = StopRule.IMAGE  # paper.STOP
    stop_rho: float = paper.STOP_RHO  # units of L: "image" stops when rho_bar < stop_rho ...
    stop_phi: float = math.radians(paper.STOP_PHI_DEG)  # rad ... and |phi_bar| < stop_phi ...
    stop_frames: int = 10  # ... in this many consecutive frames with the vision OK
    stop_rho_min: float = paper.STOP_RHO_MIN  # units of L: ... or rho_bar < stop_rho_min as long, whatever phi_bar
    pos_tol: float = paper.POS_TOL_M  # m: the user's tolerance on the final position error ...
    ori_tol: float = math.radians(paper.ORI_TOL_DEG)  # rad ... and on the final orientation error
    endgame: float = paper.ENDGAME_M  # m: failures within this distance of the target are "endgame" failures
    contact_semantics: ContactSemantics = ContactSemantics.REGAIN  # paper.CONTACT_SEMANTICS
    max_gap: float = paper.MAX_GAP_M  # m: "regain": a robot farther than this behind its face has lost contact ...
    max_gap_frames: int = 50  # ... or one separated for more than this many camera frames
    mjx_support: str = paper.SUPPORT  # the MJX plant's floor friction: "corners" | "distributed" (sim.mjx_plant.Support)
    mjx_support_grid: int = paper.SUPPORT_GRID  # points per side of the "distributed" support
    feature_count: int = paper.FEATURE_COUNT  # features of feature_kind "texture"
    # The object's top face, body frame centred at its area centroid G (m), counter-clockwise; () = the box of
    # the rollout's ``box`` size (geometry.centred_polygon, object.polygon).  Static: a new polygon recompiles.
    polygon: tuple[tuple[float, float], ...] = ()
    # m: the prism's height (object.size's third value), static: the MJX scene's mesh is built from it (the ideal
    # plant and the camera take the rollout's ``box`` height); unused without a polygon.
    polygon_height: float = 0.0
    vision_filter: VisionFilter = VisionFilter.NONE  # paper.FILTER
    filter_sigma_px: float = paper.FILTER_SIGMA_PX  # px: the detector noise the filter assumes
    filter_process: float = paper.FILTER_PROCESS  # the filter's process noise, fraction of the predicted motion
    homography: HomographyMethod = HomographyMethod.DLT  # paper.HOMOGRAPHY
    robust_loss: str = paper.ROBUST_LOSS  # "huber" | "cauchy"
    inlier_px: float = paper.INLIER_PX  # px
    hypotheses: int = paper.HYPOTHESES
    still_frames: int = paper.STILL_FRAMES  # frames averaged for each image of the scene at rest (target, calibration, first)
    endgame_law: Endgame = Endgame.PAPER  # paper.ENDGAME
    endgame_rho: float = paper.ENDGAME_RHO  # units of L: "hold_bearing" below this rho_bar
    pushing_points: PushingRule = PushingRule.OFFSET  # paper.PUSHING_POINTS
    min_offset: float = paper.MIN_OFFSET  # units of L: "margin": the least lateral offset of the two contacts
    min_margin: float = paper.MIN_MARGIN  # "margin": the margin a pair needs before (22)'s V ranks it
    margin_stance: MarginStance = MarginStance.MARGIN  # paper.MARGIN_STANCE: "margin": the offset taken at the chosen delta

    @property
    def n_vertices(self) -> int:
        """The top face's vertices: the polygon's, or the box's 4 corners."""
        return len(self.polygon) if self.polygon else 4

    @property
    def frame_angle(self) -> float:
        """The controller's object frame in the body frame (rad, measured like theta): the vision's target frame
        lays its x axis along the outline's first edge (vertex 0 to 1; ``vision.state.target_frame``), the body
        x axis of the box, of a polygon the direction of its first edge.  A direction delta of the controller is
        delta + frame_angle on the true object."""
        if not self.polygon:
            return 0.0
        (x0, y0), (x1, y1) = self.polygon[0], self.polygon[1]
        return math.atan2(y1 - y0, x1 - x0)

    @property
    def n_features(self) -> int:
        """The number of object features in each image."""
        n = self.n_vertices
        return {FeatureKind.CORNERS: n, FeatureKind.CORNERS_MIDPOINTS: 2 * n}.get(self.feature_kind, int(self.feature_count))

    @property
    def outline(self) -> int | None:
        """How many leading features form the object's outline polygon (None: all of them, in boundary order)."""
        return self.n_vertices if self.feature_kind == FeatureKind.TEXTURE else None

    def _check_frame_kernel(self) -> None:
        """A frame kernel other than "xla" runs the ideal, summary-only loop with the closed forms ("auto": "fused")."""
        if self.frame_kernel != FrameKernel.XLA:
            culprit = [
                why
                for why, bad in (
                    (f"backend {self.backend!r} (the ideal plant only)", self.backend != "ideal"),
                    ("record_every > 0 (no trajectory)", int(self.record_every) > 0),
                    ("smooth (no gradient)", bool(self.smooth)),
                )
                if bad
            ]
            if self.vision_kernels == KernelStyle.LIBRARY:
                culprit.append("vision_kernels 'library' (jnp.linalg's solvers are no elementwise work)")
            if culprit:
                raise ValueError(
                    f"frame_kernel {self.frame_kernel.value!r} runs the summary-only ideal loop; not with {', '.join(culprit)}"
                )
            if self.vision_kernels == KernelStyle.AUTO:  # the closed forms, on every platform
                object.__setattr__(self, "vision_kernels", KernelStyle.FUSED)

    def __post_init__(self):
        for name, cls in _ENUM_FIELDS.items():
            object.__setattr__(self, name, _as_enum(name, cls, getattr(self, name)))
        if isinstance(self.mode, str) and not isinstance(self.mode, RectifierMode):
            object.__setattr__(self, "mode", RectifierMode.parse(self.mode))
        else:
            object.__setattr__(self, "mode", RectifierMode(self.mode))
        if self.backend not in plant_names():
            raise ValueError(f"unknown backend {self.backend!r}; choose one of {plant_names()}")
        for name in ("n_frames", "substeps"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)!r}")
        for name in ("record_every", "calibration_views", "degenerate_grace", "pull_grace", "max_gap_frames"):
            if int(getattr(self, name)) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        self._check_frame_kernel()
        if self.mjx_support not in ("corners", "distributed"):
            raise ValueError(f"unknown mjx_support {self.mjx_support!r}; choose one of ['corners', 'distributed']")
        if int(self.mjx_support_grid) < 2:
            raise ValueError(f"mjx_support_grid must be >= 2, got {self.mjx_support_grid!r}")
        if self.robust_loss not in ("huber", "cauchy"):
            raise ValueError(f"unknown robust_loss {self.robust_loss!r}; choose one of ['huber', 'cauchy']")
        if not 4 <= int(self.feature_count) <= 64:
            raise ValueError(f"feature_count must be in [4, 64], got {self.feature_count!r}")
        if int(self.still_frames) < 1:
            raise ValueError(f"still_frames must be >= 1, got {self.still_frames!r}")
        if self.polygon:
            object.__setattr__(self, "polygon", tuple((float(x), float(y)) for x, y in self.polygon))
            if self.backend == "mjx" and not float(self.polygon_height) > 0:
                raise ValueError(f"polygon_height must be > 0 for the MJX plant's prism, got {self.polygon_height!r}")
            if self.feature_kind == FeatureKind.TEXTURE and int(self.feature_count) < self.n_vertices:
                raise ValueError(f"feature_count must be >= the polygon's {self.n_vertices} vertices, got {self.feature_count}")
            if self.n_features < 4:
                raise ValueError(f"a homography needs 4 features; the polygon's {self.feature_kind.value} give {self.n_features}")
        if int(self.hypotheses) < 1:
            raise ValueError(f"hypotheses must be >= 1, got {self.hypotheses!r}")
        for name in ("filter_sigma_px", "filter_process", "inlier_px", "endgame_rho"):
            if not (math.isfinite(float(getattr(self, name))) and float(getattr(self, name)) > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {getattr(self, name)!r}")
        if int(self.stop_frames) < 1:
            raise ValueError(f"stop_frames must be >= 1, got {self.stop_frames!r}")
        for name in ("dt", "robot_radius", "marker_height", "marker_spacing", "mjx_speed_cap"):
            if not float(getattr(self, name)) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not (math.isfinite(self.max_curvature) and self.max_curvature >= 0):  # NaN fails every comparison
            raise ValueError(f"max_curvature must be a finite number >= 0, got {self.max_curvature!r}")
        for name in ("frame_gate", "hold_gate", "offset_fraction", "pivot_forget"):
            if not 0 < float(getattr(self, name)) <= 1:
                raise ValueError(f"{name} must be in (0, 1], got {getattr(self, name)!r}")
        if not 0 < self.rho_frac < 1:
            raise ValueError(f"rho_frac must be in (0, 1), got {self.rho_frac!r}")
        for name in ("dt", "phi_tol", "stop_rho", "stop_rho_min", "stop_phi", "pos_tol", "ori_tol", "endgame", "max_gap"):
            if not math.isfinite(float(getattr(self, name))):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)!r}")
            if name != "dt" and not float(getattr(self, name)) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not 0 <= self.cone_safety_deg < 90:
            raise ValueError(f"cone_safety_deg must be in [0, 90), got {self.cone_safety_deg!r}")
        if not (math.isfinite(self.min_offset) and self.min_offset >= 0):
            raise ValueError(f"min_offset must be a finite number >= 0, got {self.min_offset!r}")
        if not 0 <= self.min_margin < 1:
            raise ValueError(f"min_margin must be in [0, 1), got {self.min_margin!r}")
        if not (math.isfinite(self.pivot_prior) and self.pivot_prior >= 0):
            raise ValueError(f"pivot_prior must be a finite number >= 0, got {self.pivot_prior!r}")

    @property
    def camera_dt(self) -> float:
        return self.substeps * self.dt

    @property
    def float_dtype(self):
        """The jnp floating type of ``dtype``."""
        return jnp.float32 if self.dtype == DType.FLOAT32 else jnp.float64

    @classmethod
    def paper(cls, **changes) -> LoopSettings:
        """The paper's experiment: the config's default rates (50 Hz plant, 10 Hz camera, 120 s), summary only.

        Args:
          **changes: any field to change, e.g. ``record_every=2`` or ``backend="mjx"``.
        """
        substeps = round(paper.PLANT_HZ / paper.CAMERA_HZ)
        camera_dt = 1.0 / paper.CAMERA_HZ
        base = {
            "n_frames": round(paper.HORIZON_S * paper.CAMERA_HZ),
            "substeps": substeps,
            "dt": 1.0 / paper.PLANT_HZ,
            "mode": RectifierMode.parse(paper.RECTIFIER_MODE),
            "degenerate_grace": round(paper.DEGENERATE_GRACE_S / camera_dt),
            "pull_grace": round(paper.CONTACT_LOSS_S / camera_dt),
            "stop_frames": max(1, round(paper.STOP_HOLD_S / camera_dt)),
            "max_gap_frames": round(paper.MAX_GAP_S / camera_dt),
            "dtype": paper.DTYPE,
        }
        return cls(**{**base, **changes})


class RolloutParams(NamedTuple):
    """Per-rollout inputs (all leaves arrays: vmap over any of them)."""

    start: jax.Array  # (3,) x, y (m), body angle (rad)
    camera: Camera
    gains: Gains
    key: jax.Array  # PRNG key for pixel noise
    noise_px: jax.Array  # pixel noise std (px)
    mu_c: jax.Array  # robot-object friction
    mu_f: jax.Array  # object-floor friction (MJX plant)
    mass: jax.Array  # object mass (kg, MJX plant)
    box: jax.Array  # (3,) box size (m): width (body x), depth (body y), height
    max_speed: jax.Array  # robots' speed limit (m/s)
    max_turn: jax.Array  # robots' turn-rate limit (rad/s)
    marker_noise_px: jax.Array | None = None  # pixel noise std of the robots' markers (px); None: noise_px
    dropout: jax.Array | None = None  # probability that a feature goes undetected in a frame; None: 0
    outlier_prob: jax.Array | None = None  # probability that a detected feature is a false match; None: 0
    outlier_px: jax.Array | None = None  # px: a false match's distance bound; None: paper.OUTLIER_PX

    @classmethod
    def paper(cls, starts=None, seed: int = paper.SEED, dtype=jnp.float32) -> RolloutParams:
        """The paper's camera, box, friction, gains and limits for each start, stacked along axis 0.

        Args:
          starts: (N, 3) x (m), y (m), theta (rad); None: the paper's three cases.
          seed: the base seed (one noise key per start, split from it).
          dtype: the floating type of every leaf.
        """
        if starts is None:
            starts = [(x, y, math.radians(th)) for _, (x, y, th) in paper.CASES]
        start = jnp.asarray(starts, dtype).reshape(-1, 3)
        n = start.shape[0]
        a = lambda x: jnp.asarray(x, dtype)
        stack = lambda x: jnp.broadcast_to(a(x), (n, *jnp.shape(x)))
        cam = look_at(
            a(paper.CAMERA_EYE),
            a(paper.CAMERA_TARGET),
            a(paper.CAMERA_UP),
            focal_px=a(paper.CAMERA_FOCAL_PX),
            width=paper.CAMERA_WIDTH,
            height=paper.CAMERA_HEIGHT,
            skew=a(paper.CAMERA_SKEW),
            k1=a(paper.CAMERA_K1),
            k2=a(paper.CAMERA_K2),
        )
        gains = Gains(a(paper.K_RHO), a(paper.K_ALPHA), a(paper.K_PHI), a(paper.K_OMEGA))
        return cls(
            start=start,
            camera=jax.tree.map(stack, cam),
            gains=jax.tree.map(stack, gains),
            key=jax.random.split(jax.random.PRNGKey(seed), n),
            noise_px=stack(paper.NOISE_PX),
            mu_c=stack(paper.MU_C),
            mu_f=stack(paper.MU_F),
            mass=stack(paper.MASS),
            box=stack(jnp.asarray(paper.BOX_SIZE)),
            max_speed=stack(paper.MAX_SPEED),
            max_turn=stack(paper.MAX_TURN_RATE),
        )


class Summary(NamedTuple):
    """Per-rollout results, reduced on the device inside the scan."""

    converged: jax.Array
    t_converge: jax.Array  # s (NaN if never)
    final_pos_err: jax.Array  # m
    final_ori_err: jax.Array  # rad
    min_push_speed: jax.Array  # m/s, min over both robots and time of the commanded speed (27)
    max_abs_alpha: jax.Array  # rad, the controller's |alpha_bar|
    max_drift: jax.Array  # m, largest contact slide along its face
    n_viol_21: jax.Array  # camera frames violating (21)
    n_viol_23: jax.Array  # camera frames violating (23)
    n_affine: jax.Array  # camera frames on an affine-only rectifier
    n_pull: jax.Array  # camera frames in which a robot was asked to pull (and stopped)
    failure: jax.Array  # Failure code
    t_failure: jax.Array  # s (NaN if none)
    delta: jax.Array  # chosen motion direction (rad)
    rho0: jax.Array  # initial distance (m)
    outcome: jax.Array  # failures.Outcome code: converged, stopped_outside_tolerance, failed
    t_stop: jax.Array  # s: when the stop rule stopped the robots (NaN if never)
    failure_phase: jax.Array  # failures.Phase code: none, early, endgame
    ended_by: jax.Array  # Failure code of the event that ended the rollout early (NONE: the stop or the horizon)
    t_viol_21: jax.Array  # s: the first frame violating (21) (NaN if none)
    strict_converged: jax.Array  # the strict grade (the earlier evaluation): converged ...
    t_strict_converge: jax.Array  # s ... at (NaN if not)
    strict_failure: jax.Array  # ... or its Failure code (NONE if it converged)
    t_strict_failure: jax.Array  # s (NaN if none)


class FrameRecord(NamedTuple):
    """One camera frame as recorded (the trajectory's samples; batched: leading axes (batch, sample))."""

    t: jax.Array  # s
    object_pose: jax.Array  # (3,) x, y (m), body angle (rad)
    robot_pose: jax.Array  # (2, 3) each robot's x, y (m), heading (rad)
    est_state: jax.Array  # (3,) the controller's rho_bar, alpha_bar, phi_bar
    true_state: jax.Array  # (3,) rho (m), alpha, phi (rad): ``geometry.polar_state``
    cmd: jax.Array  # (2,) the law's v, omega
    robot_cmd: jax.Array  # (2, 2) each robot's speed, turn rate (as applied)
    contact: jax.Array  # (2,) both contacts kept
    valid: jax.Array  # the rollout was still running
    features_px: jax.Array  # (N, 2) the object's features in the image
    marker_px: jax.Array  # (2, 2, 2) the robots' rear and front markers in the image
    object_vel: jax.Array  # (2,) the object's actual v (m/s, G along d) and omega (rad/s) over the frame (plant)
    vision_status: jax.Array  # the frame's vision.VisionStatus (int)


class Trajectory(NamedTuple):
    """The decimated frames of a rollout (``FrameRecord`` fields) and the target image."""

    t: jax.Array
    object_pose: jax.Array
    robot_pose: jax.Array
    est_state: jax.Array
    true_state: jax.Array
    cmd: jax.Array
    robot_cmd: jax.Array
    contact: jax.Array
    valid: jax.Array
    features_px: jax.Array
    marker_px: jax.Array
    object_vel: jax.Array
    vision_status: jax.Array
    target_px: jax.Array  # (N, 2) the object at the target, in the image


class SmoothSignals(NamedTuple):
    """Every frame's signals of the smooth objective (``settings.smooth``; study.optimize)."""

    true_state: jax.Array  # (3,) after the frame's motion
    min_speed: jax.Array  # the smallest commanded robot speed (before the robots refuse to pull)
    cmd: jax.Array  # (2,) v, omega
    valid: jax.Array
    drift: jax.Array  # m, the contacts' largest slide along their faces since the start (the plant's ``drift``)


class RolloutOutput(NamedTuple):
    """What ``rollout`` returns, always: the summary, the trajectory (``record_every`` > 0) and the smooth signals
    (``smooth``), each None when not asked for."""

    summary: Summary
    trajectory: Trajectory | None
    signals: SmoothSignals | None
