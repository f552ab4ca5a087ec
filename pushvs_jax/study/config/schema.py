"""The experiment schema: one frozen pydantic dataclass per TOML section.

Each field carries its constraints in its type (``Pos`` = a number > 0, ...)
and, in its metadata, its unit and a one-line doc (docs/config.md lists them);
``sweepable`` marks the values a sweep may vary per rollout (``study.build``
maps them to RolloutParams) and ``late`` the keys added after the config
hash's format was fixed (left out of the hash while they hold their default).
Cross-field rules are ``model_validator(mode="after")``. Defaults come from
``pushvs_jax.paper``. A section built in Python is validated like one read
from a file; its errors name the file ``<python>``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
from typing import Annotated, Any, ClassVar, Literal

from pydantic import AfterValidator, BeforeValidator, ConfigDict, Field, ValidationError, model_validator
from pydantic.dataclasses import dataclass

from ... import paper as P
from ...geometry import polygon_problem
from ...loop import (
    ContactSemantics,
    ContactSpeeds,
    DirectionSet,
    DType,
    FeatureKind,
    FeedforwardRate,
    IdealPivot,
    ReferencePoint,
    StopRule,
)
from ...loop.settings import DirectionSearch, FrameKernel
from ...vision.kernels import KernelStyle
from .axes import check_axes
from .errors import ConfigError, Invalid, from_validation, g, got, show
from .sweep import full_table, sweep_axes, variants_table

__all__ = [
    "FIGURE_KINDS",
    "PAPER_CASES",
    "PARALLEL_TOL",
    "PRESETS",
    "ROBUST_PRESET",
    "SECTIONS",
    "STICKING_PRESET",
    "SWEEP_FIELDS",
    "SWEEP_KEYS",
    "CameraConfig",
    "CaseConfig",
    "Config",
    "ControlConfig",
    "ConvergenceConfig",
    "GainsConfig",
    "ObjectConfig",
    "OptimizeConfig",
    "RectifierConfig",
    "RobotsConfig",
    "RunConfig",
    "SweepConfig",
]

_STRICT = ConfigDict(extra="forbid", allow_inf_nan=False)

# Sine of the angle between up and the view direction below which they count as
# parallel: the simulator camera's tolerance (pushvs_jax.sim.camera, look_at).
PARALLEL_TOL = 1e-6


def _number(v: Any) -> float:
    if not isinstance(v, numbers.Real) or isinstance(v, bool) or type(v).__name__ == "bool_":
        raise Invalid(f"expected a number, got {got(v)}")
    return float(v)


def _integer(v: Any) -> int:
    if not isinstance(v, numbers.Integral) or isinstance(v, bool) or type(v).__name__ == "bool_":
        raise Invalid(f"expected an integer, got {got(v)}")
    return int(v)


def _boolean(v: Any) -> bool:
    if not isinstance(v, bool):
        raise Invalid(f"expected true or false, got {got(v)}")
    return v


def _name(v: Any) -> Any:
    if v is not None and not isinstance(v, str):
        raise Invalid(f"expected a string, got {got(v)}")
    if v == "":
        raise Invalid("must not be empty")
    return v


def _vector(n: int):
    def check(v: Any) -> tuple:
        if not isinstance(v, (list, tuple)):
            raise Invalid(f"expected a list of {n} numbers, got {got(v)}")
        if len(v) != n:
            raise Invalid(f"expected a list of {n} numbers, got a list of {len(v)}: {show(v)}")
        return tuple(v)

    return BeforeValidator(check)


def _polygon(v: Any) -> tuple[tuple[float, float], ...]:
    """object.polygon: [] (the box), or a convex polygon counter-clockwise (geometry.polygon_problem says why not)."""
    if not isinstance(v, (list, tuple)):
        raise Invalid(f"expected a list of [x, y] vertices (m), got {got(v)}")
    if len(v) == 0:
        return ()
    if not all(
        isinstance(p, (list, tuple)) and all(isinstance(c, numbers.Real) and not isinstance(c, bool) for c in p) for p in v
    ):
        raise Invalid(f"each vertex must be a pair [x, y] of numbers (m), got {show(v)}")
    reason = polygon_problem(v)
    if reason:
        raise Invalid(f"{reason}; got {show(v)}")
    return tuple((float(p[0]), float(p[1])) for p in v)


def _optional(parse):
    return BeforeValidator(lambda v: None if v is None else parse(v))


Num = Annotated[float, BeforeValidator(_number)]
Pos = Annotated[float, BeforeValidator(_number), Field(gt=0)]
NonNeg = Annotated[float, BeforeValidator(_number), Field(ge=0)]
Fraction = Annotated[float, BeforeValidator(_number), Field(gt=0, le=1)]
Int = Annotated[int, BeforeValidator(_integer)]
Bool = Annotated[bool, BeforeValidator(_boolean)]
Vec3 = Annotated[tuple[Num, Num, Num], _vector(3)]
OptNum = Annotated[float | None, _optional(_number)]
OptNonNeg = Annotated[Annotated[float, Field(ge=0)] | None, _optional(_number)]


def _f(default: Any, unit: str, doc: str, **meta: Any) -> Any:
    """A config field: default, unit ("" if dimensionless), one-line doc, more metadata."""
    return dataclasses.field(default=default, metadata={"unit": unit, "doc": doc, **meta})


def _python_errors(name: str):
    """Class decorator: a section built in code raises ConfigError (file ``<python>``) instead of ValidationError."""

    def wrap(cls):
        init = cls.__init__

        @functools.wraps(init)
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            raw = dict(zip([f.name for f in dataclasses.fields(cls)], args, strict=False)) | kwargs
            try:
                init(self, **raw)
            except ValidationError as e:
                raise from_validation(e, "<python>", cls, raw, name) from None

        cls.__init__ = __init__
        return cls

    return wrap


def _ratio_is_integer(num: float, den: float) -> bool:
    r = num / den
    return abs(r - round(r)) <= 1e-9


def _rate_rule(fast: float, slow: float, fast_key: str, slow_key: str) -> None:
    """slow <= fast and fast / slow an integer (run.plant_hz / camera_hz / record_hz)."""
    if slow > fast:
        raise Invalid(f"must be <= run.{fast_key} ({g(fast)}), got {g(slow)}", slow_key, (fast_key,))
    if not _ratio_is_integer(fast, slow):
        raise Invalid(
            f"run.{fast_key} / run.{slow_key} must be an integer, got {g(fast)} / {g(slow)} = {fast / slow:.6g}",
            slow_key,
            (fast_key,),
        )


@_python_errors("run")
@dataclass(frozen=True, config=_STRICT)
class RunConfig:
    """``[run]``: simulation length and rates."""

    backend: Literal["ideal", "mjx"] = _f(P.BACKEND, "", "plant: 'ideal' (kinematic pushing) or 'mjx' (MuJoCo MJX physics)")
    horizon_s: Pos = _f(P.HORIZON_S, "s", "simulated time per rollout")
    plant_hz: Pos = _f(P.PLANT_HZ, "Hz", "plant (physics / integration) rate")
    camera_hz: Pos = _f(P.CAMERA_HZ, "Hz", "camera frame and control rate; plant_hz / camera_hz must be an integer")
    record_hz: Pos = _f(P.RECORD_HZ, "Hz", "trajectory recording rate; camera_hz / record_hz must be an integer")
    seed: Annotated[Int, Field(ge=0)] = _f(P.SEED, "", "base random seed (pixel noise, sampled cases)")
    dtype: DType = _f(DType(P.DTYPE), "", "floating-point precision of the simulation")
    vision_kernels: KernelStyle = _f(
        KernelStyle.AUTO,
        "",
        "how the vision's linear algebra is written: 'fused' "
        "(unrolled closed forms; four points' homography exactly in closed form), 'fused-dlt' ('fused' with "
        "four points too through the DLT and its Gauss-Newton steps, as before), 'library' (jnp.linalg), "
        "'fused-barrier' ('fused-dlt' with the small solves behind an optimization barrier: faster at large "
        "GPU batches, opt-in, vision.kernels) or 'auto' "
        "('library' on a CPU, 'fused' on an accelerator); the results agree to rounding",
        late=True,
    )
    frame_kernel: FrameKernel = _f(
        FrameKernel.XLA,
        "",
        "how the horizon's frames are compiled: 'xla' (the frame over arrays of the batch, the reference), "
        "'lanes' (every scalar of a rollout its own array over the batch, elementwise work that XLA fuses) or "
        "'pallas' (the whole horizon one Pallas kernel per block of rollouts; a GPU's Triton, interpreted "
        "elsewhere); the ideal plant without trajectory or gradient only; the results agree to rounding "
        "(docs/performance.md, 'The ideal loop as one kernel')",
        late=True,
    )
    direction_search: DirectionSearch = _f(
        DirectionSearch.LOOP,
        "",
        "how eq. (22)'s direction search evaluates the friction cones over its grid: 'loop' (one loop trip per "
        "candidate offset, the reference) or 'unrolled' (the loop written out: on a CPU a rollout's start 3-5x "
        "faster, on a GPU 15x slower; BENCHMARKS.md); the values agree to an ulp",
        late=True,
    )

    @model_validator(mode="after")
    def _rates(self) -> RunConfig:
        _rate_rule(self.plant_hz, self.camera_hz, "plant_hz", "camera_hz")
        _rate_rule(self.camera_hz, self.record_hz, "camera_hz", "record_hz")
        return self


def _unit(v: tuple[float, ...]) -> list[float]:
    n = math.sqrt(sum(x * x for x in v))
    return [x / n for x in v] if n else [0.0 for _ in v]


@_python_errors("camera")
@dataclass(frozen=True, config=_STRICT)
class CameraConfig:
    """``[camera]``: the fixed pinhole camera (the simulator's; the controller never sees it)."""

    eye: Vec3 = _f(
        P.CAMERA_EYE,
        "m",
        "camera centre in world coordinates; above the object's top face (z > object.size height)",
        sweepable=True,
    )
    target: Vec3 = _f(P.CAMERA_TARGET, "m", "world point on the optical axis", sweepable=True)
    up: Vec3 = _f(P.CAMERA_UP, "", "world direction shown upwards in the image; not parallel to target - eye")
    focal_px: Pos = _f(P.CAMERA_FOCAL_PX, "px", "focal length (fx = fy)", sweepable=True)
    width: Annotated[Int, Field(gt=0)] = _f(P.CAMERA_WIDTH, "px", "image width")
    height: Annotated[Int, Field(gt=0)] = _f(P.CAMERA_HEIGHT, "px", "image height")
    cx: OptNum = _f(None, "px", "principal point u; default width / 2; inside the image", sweepable=True)
    cy: OptNum = _f(None, "px", "principal point v; default height / 2; inside the image", sweepable=True)
    skew: Num = _f(P.CAMERA_SKEW, "px", "skew (multiplies y/z in u)")
    k1: Num = _f(P.CAMERA_K1, "", "radial distortion coefficient of r^2", sweepable=True)
    k2: Num = _f(P.CAMERA_K2, "", "radial distortion coefficient of r^4", sweepable=True)
    noise_px: NonNeg = _f(P.NOISE_PX, "px", "standard deviation of Gaussian pixel noise", sweepable=True)
    marker_noise_px: OptNonNeg = _f(None, "px", "pixel noise of the robots' markers alone (default: noise_px)", sweepable=True)
    dropout: Annotated[float, BeforeValidator(_number), Field(ge=0, lt=1)] = _f(
        P.DROPOUT, "", "probability that an object feature goes undetected in a frame, in [0, 1)", sweepable=True, late=True
    )
    outlier_prob: Annotated[float, BeforeValidator(_number), Field(ge=0, lt=1)] = _f(
        P.OUTLIER_PROB,
        "",
        "probability that a detected object feature is a false match, in [0, 1)",
        sweepable=True,
        late=True,
    )
    outlier_px: Pos = _f(
        P.OUTLIER_PX, "px", "a false match lies uniformly within this distance of the true feature", sweepable=True, late=True
    )

    @property
    def cx_px(self) -> float:
        """Principal point u [px], resolved (width / 2 when cx is unset)."""
        return self.width / 2 if self.cx is None else self.cx

    @property
    def cy_px(self) -> float:
        """Principal point v [px], resolved (height / 2 when cy is unset)."""
        return self.height / 2 if self.cy is None else self.cy

    @model_validator(mode="after")
    def _geometry(self) -> CameraConfig:
        if not self.eye[2] > 0:
            raise Invalid(f"the camera must be above the floor (eye z > 0), got eye = {show(list(self.eye))}", "eye")
        for name, size in (("cx", "width"), ("cy", "height")):
            v, n = getattr(self, name), getattr(self, size)
            if v is not None and not 0 <= v <= n:
                raise Invalid(f"must lie inside the image, in [0, {n}] (camera.{size}), got {g(v)}", name, (size,))
        d = tuple(t - e for t, e in zip(self.target, self.eye, strict=True))
        if not any(d):
            raise Invalid(f"equals camera.eye ({show(list(self.eye))}); the camera needs a viewing direction", "target", ("eye",))
        if not any(self.up):
            raise Invalid("must be a non-zero vector, got [0, 0, 0]", "up")
        f, u = _unit(d), _unit(self.up)
        cross = (f[1] * u[2] - f[2] * u[1], f[2] * u[0] - f[0] * u[2], f[0] * u[1] - f[1] * u[0])
        if math.sqrt(sum(x * x for x in cross)) <= PARALLEL_TOL:
            view = "[" + ", ".join(f"{x:.3g}" for x in f) + "]"
            raise Invalid(
                f"is parallel to the viewing direction (camera.target - camera.eye ~ {view}), got {show(list(self.up))}; "
                "choose an up not parallel to it (for a camera looking straight down, e.g. [0, 1, 0])",
                "up",
                ("eye", "target"),
            )
        return self


@_python_errors("object")
@dataclass(frozen=True, config=_STRICT)
class ObjectConfig:
    """``[object]``: the pushed box."""

    size: Annotated[tuple[Pos, Pos, Pos], _vector(3)] = _f(
        P.BOX_SIZE,
        "m",
        "extent along body x (rear face width), along body y (pushing direction), height; all > 0",
        sweepable=True,
    )
    mu_c: Pos = _f(P.MU_C, "", "robot-object friction coefficient", sweepable=True)
    mu_f: Pos = _f(P.MU_F, "", "object-floor friction coefficient", sweepable=True)
    mass: Pos = _f(P.MASS, "kg", "object mass", sweepable=True)
    features: FeatureKind = _f(
        FeatureKind(P.FEATURES),
        "",
        'image features on the top face: "corners"; "corners+midpoints" (8 on the outline); "texture" = the corners and feature_count - 4 points inside the face',
    )
    feature_count: Annotated[Int, Field(ge=4, le=64)] = _f(
        P.FEATURE_COUNT, "", 'features of "texture" (the 4 corners first), in [4, 64]', late=True
    )
    polygon: Annotated[tuple[tuple[float, float], ...], BeforeValidator(_polygon)] = _f(
        (),
        "m",
        "the top face of a convex prism instead of the box: vertices [[x, y], ...] counter-clockwise, at least 3, "
        "taken about their area centroid G; object.size then gives only its height (its third value); "
        "[] = the box; on the MJX plant a convex mesh of that prism",
        late=True,
    )
    support: Literal["corners", "distributed"] = _f(
        P.SUPPORT,
        "",
        'the MJX plant\'s floor friction: "corners" = at MJX\'s 4 corner contacts; "distributed" = over a grid of the bottom face under the same load (the limit surface\'s support; docs/mjx_plant.md)',
        late=True,
    )
    support_grid: Annotated[Int, Field(ge=2)] = _f(
        P.SUPPORT_GRID, "", 'points per side of the "distributed" support (>= 2)', late=True
    )


@_python_errors("robots")
@dataclass(frozen=True, config=_STRICT)
class RobotsConfig:
    """``[robots]``: the two pushing robots (identical)."""

    radius: Pos = _f(P.ROBOT_RADIUS, "m", "robot body radius")
    marker_height: Pos = _f(P.MARKER_HEIGHT, "m", "height of the robot's image markers")
    marker_spacing: Pos = _f(P.MARKER_SPACING, "m", "distance between a robot's two markers")
    max_speed: Pos = _f(P.MAX_SPEED, "m/s", "linear speed limit", sweepable=True)
    max_turn_rate: Pos = _f(P.MAX_TURN_RATE, "rad/s", "turn rate limit", sweepable=True)
    offset_fraction: Fraction = _f(
        P.OFFSET_FRACTION, "", "pushing-point lateral offset as a fraction of the available half-width, in (0, 1]"
    )
    mjx_max_speed: Pos = _f(
        P.MJX_SPEED_CAP,
        "m/s",
        "speed cap of the MJX plant's robots (quasi-static pushing: "
        "inertia stays negligible); the lower of it and max_speed applies there",
        late=True,
    )


@_python_errors("gains")
@dataclass(frozen=True, config=_STRICT)
class GainsConfig:
    """``[gains]``: control law gains (17), (18), (28)."""

    k_rho: Pos = _f(P.K_RHO, "1/s", "distance gain k_rho of (17)", sweepable=True)
    k_alpha: Pos = _f(P.K_ALPHA, "1/s", "bearing gain k_alpha of (18)", sweepable=True)
    k_phi: Pos = _f(P.K_PHI, "1/s", "orientation gain k_phi of (18)", sweepable=True)
    k_omega: Pos = _f(P.K_OMEGA, "1/s", "robot heading gain k_omega of (28)", sweepable=True)
    feedforward: Bool = _f(
        P.FEEDFORWARD, "", "add the object's omega to the robots' turn rates (28) (removes the heading lag omega / k_omega)"
    )


@_python_errors("rectifier")
@dataclass(frozen=True, config=_STRICT)
class RectifierConfig:
    """``[rectifier]``: how the image is rectified to the similarity plane."""

    mode: Literal["per_frame", "held", "fused"] = _f(P.RECTIFIER_MODE, "", "rectifier mode (README: the vision front-end)")
    calibration_views: Annotated[Int, Field(ge=0)] = _f(
        P.CALIBRATION_VIEWS, "", "views of the object at a few orientations fused into a rectifier before the run; 0 = none"
    )
    frame_gate: Fraction = _f(P.FRAME_GATE, "", "|sin theta| a frame needs for per_frame mode to use its rectifier, in (0, 1]")
    hold_gate: Fraction = _f(P.HOLD_GATE, "", "|sin theta| a frame needs to be held or fused, in (0, 1]")


@_python_errors("control")
@dataclass(frozen=True, config=_STRICT)
class ControlConfig:
    """``[control]``: pushing-point and direction logic."""

    preset: Literal["paper", "sticking", "robust", "sticking+robust"] = _f(
        P.PRESET,
        "",
        'defaults for the keys below (and [vision]) not set in the file or by --set: "paper" = the paper\'s law; "sticking" = the law for sticking contacts on the MJX plant (STICKING_PRESET: face-normal pushes, estimated pivot, curvature bound 0.4, measured feed-forward, wide pushing points, the ideal plant\'s pivot on the contact line; docs/mjx_plant.md); "robust" = the paper\'s law on a real camera (ROBUST_PRESET: images at rest averaged, a rectifier calibrated from 32 views and held, filtered image state, robust homographies, the bearing held in the endgame; docs/robust.md); "sticking+robust" = both',
    )
    choose_direction: Bool = _f(P.CHOOSE_DIRECTION, "", "choose the pushing direction by eq. (22); false: delta = 0")
    direction_set: DirectionSet = _f(
        DirectionSet(P.DIRECTION_SET),
        "",
        'the directions (22) chooses from: "any" (the paper); "face_normals" = only pushes along a face\'s inward normal, the directions two non-holonomic robots can turn the object along (with max_curvature > 0: the one whose initial command respects the bound, else needs the least curvature)',
    )
    friction_cones: Bool = _f(P.FRICTION_CONES, "", "keep pushing points inside their friction cones")
    k_min: Pos = _f(P.K_MIN, "", "lower bound of the unknown scale k of (16); 0 < k_min <= k_max")
    k_max: Pos = _f(P.K_MAX, "", "upper bound of the unknown scale k of (16)")
    eps_alpha: Annotated[float, BeforeValidator(_number), Field(gt=0, lt=math.pi / 2)] = _f(
        P.EPS_ALPHA, "rad", "margin eps_alpha of (23)/(25), in (0, pi/2)", hi_label="pi/2"
    )
    strict_angular_speed: Bool = _f(
        P.STRICT_ANGULAR_SPEED,
        "",
        "enforce the angular-speed condition (23), |omega| <= v / r, at every step (false: only monitor it)",
    )
    cone_safety_deg: Annotated[float, BeforeValidator(_number), Field(ge=0, lt=90)] = _f(
        P.CONE_SAFETY_DEG, "deg", "the direction choice keeps this far inside the contacts' friction cones, in [0, 90)"
    )
    max_curvature: NonNeg = _f(
        P.MAX_CURVATURE,
        "rad/L",
        "clip the object's turn rate to |omega| <= max_curvature * v (per object size L); 0 = off, the paper's law",
    )
    contact_speeds: ContactSpeeds = _f(
        ContactSpeeds(P.CONTACT_SPEEDS),
        "",
        'robot speeds: "paper" = (27); "normal" = match each contact\'s normal velocity (keeps off-normal pushes in contact)',
    )
    feedforward_rate: FeedforwardRate = _f(
        FeedforwardRate(P.FEEDFORWARD_RATE),
        "",
        "the object's turn rate that gains.feedforward adds to (28): \"command\" = the law's omega (18); \"measured\" = the object's turn over the last camera frame, from two images (what the robots' headings must follow when speed limits or ramps keep the commanded twist from being realised)",
    )
    reference_point: ReferencePoint = _f(
        ReferencePoint(P.REFERENCE_POINT),
        "",
        'the object point the law (17)-(18) steers: "centroid" = G (the paper); "contact_line" = on the line of the two pushing points; "estimated" = the point without sideways motion, estimated from the image (starts at the contact line)',
    )
    contact_semantics: ContactSemantics = _f(
        ContactSemantics(P.CONTACT_SEMANTICS),
        "",
        'a robot asked to pull: "regain" = it backs off, re-approaches and pushes again when its command turns positive; contact_lost only when it slid off its face or stayed separated beyond convergence.max_gap_m / max_gap_s; v < 0 and (21) are counted, not terminal. "strict" = the paper\'s reading: a pull longer than convergence.contact_loss_s is contact_lost, v < 0 is forward_motion, both terminal',
    )
    endgame: Literal["paper", "hold_bearing"] = _f(
        P.ENDGAME,
        "",
        'near the target: "paper" = the law (17)-(18) as it is; "hold_bearing" = below endgame_rho the target\'s bearing is held at its last value (it is noise there), so the law neither pulls (v >= 0) nor spins on a noisy alpha_bar (docs/robust.md)',
        late=True,
    )
    endgame_rho: Pos = _f(
        P.ENDGAME_RHO,
        "L",
        '"hold_bearing": below this rho_bar (units of the object size L; with vision.filter, also below 3 standard deviations of the filtered position)',
        late=True,
    )
    pushing_points: Literal["offset", "margin"] = _f(
        P.PUSHING_POINTS,
        "",
        'how the pushing points are chosen: "offset" = (22) chooses the direction, then the contacts sit at robots.offset_fraction of the available half-width (the paper\'s setup); "margin" = the direction, the face and both contacts together, per rollout from the first image, by the friction cones, the turning rate (23) and the face room the start\'s turn needs, then (22)\'s V (control.selection; docs/shapes.md); with direction_set = "face_normals" over the face normals only (max_curvature is then not applied: the turning-rate margin stands for it)',
        late=True,
    )
    min_offset: NonNeg = _f(
        P.MIN_OFFSET,
        "L",
        '"margin": the least lateral offset of each contact from the line through G along d (units of the object size L): two robots of finite width side by side',
        late=True,
    )
    min_margin: Annotated[float, BeforeValidator(_number), Field(ge=0, lt=1)] = _f(
        P.MIN_MARGIN,
        "",
        '"margin": the margin (the least of the cone, turning-rate and face-room fractions) a pair needs before V of (22) ranks it, in [0, 1)',
        late=True,
    )
    margin_stance: Literal["margin", "wide"] = _f(
        P.MARGIN_STANCE,
        "",
        '"margin": the offset taken at the chosen direction: "margin" = the one of largest margin (the narrowest as a rule: the turning-rate and face-room margins grow toward the centre line); "wide" = the widest admissible one (the cones, the vertex clearance, min_offset, (21)) up to robots.offset_fraction of the half-width, its margins not applied (the long lever sticking contacts need on the MJX plant; docs/shapes.md)',
        late=True,
    )
    ideal_pivot: IdealPivot = _f(
        IdealPivot(P.IDEAL_PIVOT),
        "",
        'the ideal plant\'s non-holonomic point: "centroid" = G (the paper\'s (15)); "contact_line" = on the line of the two contacts (as sticking contacts make it)',
    )

    @model_validator(mode="after")
    def _k_range(self) -> ControlConfig:
        if self.k_min > self.k_max:
            raise Invalid(f"must be <= control.k_max ({g(self.k_max)}), got {g(self.k_min)}", "k_min", ("k_max",))
        return self


@_python_errors("convergence")
@dataclass(frozen=True, config=_STRICT)
class ConvergenceConfig:
    """``[convergence]``: when a rollout counts as done or failed."""

    rho_frac: Annotated[float, BeforeValidator(_number), Field(gt=0, lt=1)] = _f(
        P.RHO_FRAC, "", "converged when rho < rho_frac * rho_0, in (0, 1)"
    )
    phi_deg: Pos = _f(P.PHI_DEG, "deg", "converged when |phi| < phi_deg")
    degenerate_grace_s: NonNeg = _f(P.DEGENERATE_GRACE_S, "s", "how long the vision may stay degenerate before the rollout fails")
    contact_loss_s: NonNeg = _f(
        P.CONTACT_LOSS_S,
        "s",
        'control.contact_semantics = "strict": how long a robot may be asked to pull before the rollout fails as contact_lost',
    )
    stop: StopRule = _f(
        StopRule(P.STOP),
        "",
        'what stops the robots: "image" = the controller, when its own rho_bar < stop_rho and |phi_bar| < stop_phi_deg for stop_hold_s; "ground_truth" = the true pose meeting rho_frac and phi_deg (the evaluation of earlier versions, which no real robot could run)',
    )
    stop_rho: Pos = _f(P.STOP_RHO, "L", "the controller stops when rho_bar (units of the object size L) < stop_rho ...")
    stop_phi_deg: Pos = _f(P.STOP_PHI_DEG, "deg", "... and |phi_bar| < stop_phi_deg ...")
    stop_hold_s: Pos = _f(P.STOP_HOLD_S, "s", "... in every camera frame (vision OK) for this long")
    stop_rho_min: Pos = _f(
        P.STOP_RHO_MIN,
        "L",
        "the controller also stops when rho_bar < stop_rho_min for stop_hold_s, whatever phi_bar: at rho = 0 the angle alpha is undefined and the law (18) commands arbitrary turns",
    )
    pos_tol_m: Pos = _f(P.POS_TOL_M, "m", "the user's tolerance: converged when the true final position error < pos_tol_m ...")
    ori_tol_deg: Pos = _f(P.ORI_TOL_DEG, "deg", "... and the true final orientation error < ori_tol_deg")
    endgame_m: Pos = _f(P.ENDGAME_M, "m", 'a failure within this distance of the target is an "endgame" failure, else "early"')
    max_gap_m: Pos = _f(
        P.MAX_GAP_M, "m", 'control.contact_semantics = "regain": a robot farther than this behind its face has lost contact ...'
    )
    max_gap_s: Pos = _f(P.MAX_GAP_S, "s", "... and so has one separated from its face for longer than this")


@_python_errors("vision")
@dataclass(frozen=True, config=_STRICT)
class VisionConfig:
    """``[vision]``: the image front-end beyond the paper (docs/robust.md); the defaults are the paper's per-frame state."""

    late: ClassVar[bool] = True  # added after the hash's format was fixed: left out while at its defaults
    filter: Literal["none", "ekf"] = _f(
        P.FILTER,
        "",
        '"none" = each frame\'s state alone (the paper); "ekf" = an extended Kalman filter over the object\'s pose in the similarity plane, the commanded twist as its input and the unknown scale k as a state (uncalibrated: it sees image points and commands only)',
    )
    filter_sigma_px: Pos = _f(
        P.FILTER_SIGMA_PX,
        "px",
        "the feature detector's pixel noise the filter assumes (a property of the detector, not a calibration)",
    )
    filter_process: Pos = _f(P.FILTER_PROCESS, "", "the filter's process noise per frame, as a fraction of the predicted motion")
    homography: Literal["dlt", "irls", "hypotheses"] = _f(
        P.HOMOGRAPHY,
        "",
        '"dlt" = the normalised DLT (the paper); "irls" = reweighted by a robust loss; "hypotheses" = minimal 4-point hypotheses scored on the device (fixed count, no host loop), then IRLS on the inliers',
    )
    loss: Literal["huber", "cauchy"] = _f(P.ROBUST_LOSS, "", "the robust loss of irls and hypotheses")
    inlier_px: Pos = _f(P.INLIER_PX, "px", "a feature farther than this from the fitted homography's prediction is an outlier")
    still_frames: Annotated[Int, Field(ge=1, le=100)] = _f(
        P.STILL_FRAMES,
        "",
        "frames averaged for each image of the scene at rest: the target image, the calibration views and the first image (1 = one frame, the paper); the noise of those images falls as 1/sqrt(still_frames)",
    )
    hypotheses: Annotated[Int, Field(ge=1, le=512)] = _f(P.HYPOTHESES, "", 'minimal-set hypotheses per frame of "hypotheses"')


FIGURE_KINDS = ("auto", "pose_region", "camera", "friction", "gains", "rectifier", "noise")


@_python_errors("sweep")
@dataclass(frozen=True, config=_STRICT)
class SweepConfig:
    """``[sweep]``: the rollouts of ``pushvs run``: every case times the grid of the grid axes times ``samples`` draws."""

    seed: Annotated[Int, Field(ge=0)] = _f(0, "", "seed of the distribution axes' draws")
    samples: Annotated[Int, Field(gt=0)] = _f(1, "", "draws of the distribution axes per grid point and case")
    chunk: Annotated[Int, Field(gt=0)] = _f(256, "", "rollouts per chunk (one compiled call, one result file)")
    axes: Annotated[tuple, BeforeValidator(lambda v: sweep_axes(v, SWEEP_KEYS))] = _f(
        (), "", "the swept keys: KEY = [values] | {linspace = [lo, hi, n]} | {uniform = [lo, hi]} | {normal = [mean, std]}"
    )
    figures: Literal[FIGURE_KINDS] = _f(  # type: ignore[valid-type]
        "auto", "", "the figures `pushvs run` and `pushvs plot` draw: " + " | ".join(FIGURE_KINDS)
    )
    variants: Annotated[tuple, BeforeValidator(lambda v: variants_table(v, (*SECTIONS, "cases")))] = _f(
        (), "", "[sweep.variants.NAME]: the sweep run again with these KEY = value changes, into OUT/NAME"
    )
    full: Annotated[tuple, BeforeValidator(lambda v: full_table(v, SWEEP_KEYS))] = _f(
        (), "", "[sweep.full]: samples / chunk / axes of the full-size sweep (`pushvs run --full`)"
    )


def _ordered(v: tuple[float, float]) -> tuple[float, float]:
    if not v[0] < v[1]:
        raise Invalid(f"expected [lo, hi] with lo < hi, got {show(list(v))}")
    return v


Range = Annotated[tuple[Pos, Pos], _vector(2), AfterValidator(_ordered)]


@_python_errors("optimize")
@dataclass(frozen=True, config=_STRICT)
class OptimizeConfig:
    """``[optimize]``: gradient-based gain tuning of ``pushvs optimize`` (docs/optimize.md)."""

    late: ClassVar[bool] = True  # added after the hash's format was fixed: left out while at its defaults
    steps: Annotated[Int, Field(gt=0)] = _f(30, "", "optimiser steps (each runs the training batch once)")
    learning_rate: Pos = _f(0.1, "", "optax learning rate on the unconstrained parameters u")
    optimizer: Literal["adam", "sgd"] = _f("adam", "", "optax optimiser")
    clip_norm: NonNeg = _f(1.0, "", "clip the gradient's global norm to this (0 = no clipping)")
    gradient: Literal["auto", "reverse", "forward"] = _f(
        "auto",
        "",
        "gradient route: reverse (jax.grad), forward (jax.jacfwd over the 4 parameters); auto = reverse on the ideal plant, forward on MJX",
    )
    batch: Annotated[Int, Field(gt=0)] = _f(8, "", "training draws per case and grid point of [sweep.axes] (the sweep's samples)")
    seed: Annotated[Int, Field(ge=0)] = _f(1, "", "seed of the training batch's draws of [sweep.axes] (replaces sweep.seed)")
    heldout: Annotated[Int, Field(gt=0)] = _f(8, "", "held-out draws per case and grid point")
    heldout_seed: Annotated[Int, Field(ge=0)] = _f(2, "", "seed of the held-out draws; must differ from seed")
    k_rho_range: Range = _f((0.01, 1.0), "1/s", "bounds of k_rho")
    k_phi_range: Range = _f((0.01, 1.0), "1/s", "bounds of k_phi")
    k_omega_range: Range = _f((0.2, 5.0), "1/s", "bounds of k_omega")
    k_alpha_excess_range: Range = _f(
        (0.001, 2.0), "1/s", "bounds of k_alpha above the floor k_phi + max(k_phi, max(k_max, 1) k_rho) that (19) and (20) need"
    )
    softness: Pos = _f(0.5, "", "tau of the soft convergence indicator sigmoid(ln e / tau) (docs/optimize.md)")
    w_final: NonNeg = _f(10.0, "s", "weight of the final error term ln(1 + e(T))")
    w_pull: NonNeg = _f(100.0, "s/m", "weight of the commanded pulling, integral of softplus-smoothed max(0, -min_i v_i) dt")
    w_drift: NonNeg = _f(
        0.0,
        "1/m",
        "weight of the contacts' slide along their faces, integral of the largest slide so far dt (0 = not in the objective)",
    )
    w_conditions: NonNeg = _f(
        100.0, "s^2", "weight of the smoothed violations of (25), (26) and the ordering condition (corrected margins)"
    )
    search: Bool = _f(True, "", "also run random search with the same rollout budget and print the comparison table")
    plot_cases: Annotated[Int, Field(ge=0)] = _f(2, "", "held-out rollouts drawn before / after (0 = no trajectory figure)")

    @model_validator(mode="after")
    def _seeds(self) -> OptimizeConfig:
        if self.heldout_seed == self.seed:
            raise Invalid(
                f"must differ from optimize.seed ({self.seed}): the held-out poses must not be the training poses",
                "heldout_seed",
                ("seed",),
            )
        return self


@_python_errors("case")
@dataclass(frozen=True, config=_STRICT)
class CaseConfig:
    """One ``[[cases]]`` entry: a start pose pushed to the target (0, 0, 0).

    Attributes:
        start: (x [m], y [m], theta [deg]); theta as in the README (motion
            direction from world +y, counter-clockwise).
        name: label; ``None`` becomes ``"case{i}"`` inside a Config.
    """

    start: Vec3 = dataclasses.field(
        metadata={
            "unit": "m, m, deg",
            "doc": "start pose",
            "sweepable": True,
            "components": ("x", "y", "theta_deg"),
            "missing": "every case needs start = [x_m, y_m, theta_deg]",
        }
    )
    name: Annotated[str | None, BeforeValidator(_name)] = None


PAPER_CASES = tuple(CaseConfig(start, name) for name, start in P.CASES)


def _cases(v: Any) -> Any:
    if not isinstance(v, (list, tuple)):
        raise Invalid(f"expected an array of tables [[cases]] or a list of [x_m, y_m, theta_deg] triples, got {got(v)}")
    out = []
    for i, c in enumerate(v):
        if isinstance(c, (list, tuple)):
            c = {"start": c}
        if not isinstance(c, (dict, CaseConfig)):
            raise Invalid(
                "expected a table with start = [x_m, y_m, theta_deg] (and optionally name), "
                f"or a list [x_m, y_m, theta_deg], got {got(c)}",
                f"[{i}]",
            )
        out.append(c)
    return tuple(out)


@_python_errors("")
@dataclass(frozen=True, config=_STRICT)
class Config:
    """A whole experiment. Sections are attributes: ``cfg.run.horizon_s``, ``cfg.cases[0].start``."""

    TOP: ClassVar[bool] = True  # its fields are the file's sections
    run: RunConfig = dataclasses.field(default_factory=RunConfig)
    camera: CameraConfig = dataclasses.field(default_factory=CameraConfig)
    object: ObjectConfig = dataclasses.field(default_factory=ObjectConfig)
    robots: RobotsConfig = dataclasses.field(default_factory=RobotsConfig)
    gains: GainsConfig = dataclasses.field(default_factory=GainsConfig)
    rectifier: RectifierConfig = dataclasses.field(default_factory=RectifierConfig)
    control: ControlConfig = dataclasses.field(default_factory=ControlConfig)
    vision: VisionConfig = dataclasses.field(default_factory=VisionConfig)
    convergence: ConvergenceConfig = dataclasses.field(default_factory=ConvergenceConfig)
    sweep: SweepConfig = dataclasses.field(default_factory=SweepConfig)
    optimize: OptimizeConfig = dataclasses.field(default_factory=OptimizeConfig)
    cases: Annotated[tuple[CaseConfig, ...], BeforeValidator(_cases)] = PAPER_CASES

    @model_validator(mode="after")
    def _name_cases(self) -> Config:
        if not self.cases:
            raise Invalid("at least one case is required", "cases")
        seen: dict[str, int] = {}
        named = []
        for i, c in enumerate(self.cases):
            name = c.name or f"case{i}"
            if name in seen:
                j = seen[name]
                raise Invalid(f"duplicate case name {name!r} (also cases[{j}].name)", f"cases[{i}].name", (f"cases[{j}].name",))
            seen[name] = i
            named.append(c if c.name else CaseConfig(c.start, name))
        object.__setattr__(self, "cases", tuple(named))
        return self

    @model_validator(mode="after")
    def _prism(self) -> Config:
        n = len(self.object.polygon)
        if not n:
            return self
        _prism_axes(self)
        feats = {FeatureKind.CORNERS: n, FeatureKind.CORNERS_MIDPOINTS: 2 * n}.get(self.object.features)
        if feats is not None and feats < 4:
            raise Invalid(
                f"a homography needs 4 image features; the {n} vertices give {feats}: set object.features = "
                '"corners+midpoints" or "texture"',
                "object.features",
                ("object.polygon",),
            )
        if self.object.features == FeatureKind.TEXTURE and self.object.feature_count < max(n, 4):
            raise Invalid(
                f"a texture on a polygon of {n} vertices has them first: object.feature_count must be >= {max(n, 4)}, "
                f"got {self.object.feature_count}",
                "object.feature_count",
                ("object.polygon",),
            )
        return self

    @model_validator(mode="after")
    def _scene(self) -> Config:
        reason = above_box(self.camera.eye, self.object.size)
        if reason:
            raise Invalid(reason, "camera.eye", ("object.size",))
        full = dict(self.sweep.full).get("axes", ())
        for prefix, axes in (("sweep.axes", self.sweep.axes), ("sweep.full.axes", full)):
            check_axes(self, axes, SWEEP_FIELDS, prefix, _swept_above_box)
        return self

    def replace(self, **changes: Any) -> Config:
        """``dataclasses.replace`` on the whole config (sections are replaced whole)."""
        return dataclasses.replace(self, **changes)


def _prism_axes(cfg: Config) -> None:
    """A prism's size is its polygon and its height: no sweep may vary object.size's width or depth (they have no
    effect), nor, on the MJX plant, its height (the scene's mesh is built once, from object.size's height)."""
    full = dict(cfg.sweep.full).get("axes", ())
    fixed = ("object.size.x", "object.size.y") + (("object.size.z",) if cfg.run.backend == "mjx" else ())
    for prefix, axes in (("sweep.axes", cfg.sweep.axes), ("sweep.full.axes", full)):
        for key, _, _ in axes:
            if key in fixed:
                why = (
                    "the MJX plant builds the prism's mesh once, from object.size's height"
                    if key == "object.size.z"
                    else "a prism's footprint is object.polygon; object.size gives only its height"
                )
                raise Invalid(f"{key} cannot be swept with a polygon: {why}", f'{prefix}."{key}"', ("object.polygon",))


def above_box(eye: tuple[float, ...], size: tuple[float, ...]) -> str | None:
    """Why the camera cannot see the box's top face (the feature plane) from above it, or None."""
    if eye[2] > size[2]:
        return None
    return (
        f"the camera must be above the object's top face, the plane of the image features "
        f"(camera.eye z > object.size height {g(size[2])} m), got eye = {show(list(eye))}"
    )


def _swept_above_box(cfg: Config, sections: dict[str, dict[str, Any]]) -> None:
    reason = above_box(sections["camera"]["eye"], sections["object"]["size"])
    if reason:
        raise ConfigError("<python>", "camera.eye", reason, ("object.size",))


# The TOML sections: name -> class.
SECTIONS: dict[str, Any] = {
    "run": RunConfig,
    "camera": CameraConfig,
    "object": ObjectConfig,
    "robots": RobotsConfig,
    "gains": GainsConfig,
    "rectifier": RectifierConfig,
    "control": ControlConfig,
    "vision": VisionConfig,
    "convergence": ConvergenceConfig,
    "sweep": SweepConfig,
    "optimize": OptimizeConfig,
}


def _sweep_fields() -> dict[str, tuple[str, int | None]]:
    """{sweep key: (config field, component)} of every sweepable field: ``"camera.eye.x": ("camera.eye", 0)``."""
    out: dict[str, tuple[str, int | None]] = {}
    for section, cls in [("cases", CaseConfig), *SECTIONS.items()]:
        for f in dataclasses.fields(cls):
            if not f.metadata.get("sweepable"):
                continue
            key = f.name if section == "cases" else f"{section}.{f.name}"
            if isinstance(f.default, tuple) or "components" in f.metadata:
                for j, comp in enumerate(f.metadata.get("components", ("x", "y", "z"))):
                    out[f"{key}.{comp}"] = (f"{section}.{f.name}", j)
            else:
                out[key] = (f"{section}.{f.name}", None)
    return out


# Keys a sweep may vary per rollout (everything else shapes the compiled program).
SWEEP_FIELDS = _sweep_fields()
SWEEP_KEYS = tuple(SWEEP_FIELDS)

# control.preset = "sticking": the values its keys take unless the file or --set gives them.
# With them the paper's three pushes converge on the MJX plant, both robots in contact
# throughout (docs/mjx_plant.md, "Face-normal pushes under a curvature bound").
STICKING_PRESET: dict[str, dict[str, Any]] = {
    "control": {
        "direction_set": "face_normals",
        "reference_point": "estimated",
        "max_curvature": 0.4,
        "feedforward_rate": "measured",
        "ideal_pivot": "contact_line",
    },
    "gains": {"feedforward": True},
    "robots": {"offset_fraction": 0.9},
}

# control.preset = "robust": the paper's law on a real camera (docs/robust.md): the images at rest averaged over
# 30 frames, a rectifier calibrated from 32 views and held (fusing the run's noisy frames into it biased phi_bar
# by degrees at 1 px: benchmarks/rectifier_bias.py), a filtered image state whose process noise (1.0) keeps its lag
# off the final orientation (sweeps/robust_process.toml), robust homographies and the target's bearing held in the
# endgame.  Its keys take these values unless the file or --set gives them; "sticking+robust" applies
# STICKING_PRESET and then these.
ROBUST_PRESET: dict[str, dict[str, Any]] = {
    "vision": {"filter": "ekf", "filter_process": 1.0, "homography": "hypotheses", "still_frames": 30},
    "rectifier": {"mode": "held", "calibration_views": 32},
    "control": {"endgame": "hold_bearing"},
}

# Each preset's tables, applied in order.
PRESETS: dict[str, tuple[dict[str, dict[str, Any]], ...]] = {
    "paper": (),
    "sticking": (STICKING_PRESET,),
    "robust": (ROBUST_PRESET,),
    "sticking+robust": (STICKING_PRESET, ROBUST_PRESET),
}
