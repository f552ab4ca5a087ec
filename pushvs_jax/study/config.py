"""Typed experiment configuration: TOML in, frozen validated dataclasses out.

One schema serves ``pushvs reproduce-paper``, ``pushvs run`` and
``pushvs optimize``. Keys, units and defaults: ``docs/config.md``; the
documented default file is ``experiments/paper.toml``.

Design
------
* Each section is a frozen dataclass. Every field carries, in its dataclass
  metadata, a ``parse`` function ``value -> normalised value`` that raises
  ``_Invalid`` with a reason (e.g. int -> float for numbers, list -> tuple for
  vectors), plus its unit and a one-line doc. Cross-field rules live in the
  section's ``_check``. ``__post_init__`` runs both, so a section built in
  Python (or through ``dataclasses.replace``) is validated exactly like one
  read from a file.
* Only fixed values exist today. Sweep axes (grids, distributions) will be a
  TOML table in place of a value, e.g. ``focal_px = {grid = [800, 1000]}``;
  each sample is then validated by the same per-field ``parse`` and section
  ``_check``, so nothing here needs to change shape.
* Loading is: TOML -> raw dict -> ``--set`` overrides applied to the raw dict
  -> sections built and validated -> ``check_camera_sees``. Errors say which
  source (the file, ``--set`` or ``<defaults>``) the offending key came from.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import numbers
import os
import re
import tomllib
from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar, Iterable, Sequence

__all__ = [
    "ConfigError",
    "Config",
    "RunConfig",
    "CameraConfig",
    "ObjectConfig",
    "RobotsConfig",
    "GainsConfig",
    "RectifierConfig",
    "ControlConfig",
    "ConvergenceConfig",
    "OptimizeConfig",
    "CaseConfig",
    "load_config",
    "variant_configs",
    "STICKING_PRESET",
    "config_from_dict",
    "full_size",
    "FIGURE_KINDS",
    "loads_config",
    "default_config",
    "apply_overrides",
    "config_to_dict",
    "dump_toml",
    "config_hash",
    "check_camera_sees",
]


# --------------------------------------------------------------------------
# Errors


class ConfigError(Exception):
    """A configuration problem: ``str()`` is ``"{file}: {key}: {reason}"``.

    Attributes:
        file: where the value came from: a path, ``"<defaults>"``, ``"--set"``,
            ``"<string>"`` or ``"<python>"`` (a dataclass built in code).
        key: the full dotted key, e.g. ``camera.focal_px``, ``cases[1].start``;
            ``"<syntax>"`` for a TOML syntax error, ``"camera"`` for the
            visibility check.
        reason: what was expected and what was found.
        related: other keys that the rule involves (for cross-field rules).
    """

    def __init__(self, file: str, key: str, reason: str, related: Sequence[str] = ()):
        self.file = file
        self.key = key
        self.reason = reason
        self.related = tuple(related)
        super().__init__(f"{file}: {key}: {reason}")

    def __reduce__(self):
        return (type(self), (self.file, self.key, self.reason, self.related))


class _Invalid(Exception):
    """Internal: a rule failed; key is relative to the section being built."""

    def __init__(self, reason: str, key: str = "", related: Sequence[str] = ()):
        super().__init__(reason)
        self.reason = reason
        self.key = key
        self.related = tuple(related)


# --------------------------------------------------------------------------
# Showing values in messages


def _show(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return repr(v)
    if isinstance(v, numbers.Integral):
        return str(int(v))
    if isinstance(v, numbers.Real):
        return repr(float(v))
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_show(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_show(x)}" for k, x in v.items()) + "}"
    if v is None:
        return "nothing"
    return str(v)


def _kind(v: Any) -> str:
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, numbers.Integral):
        return "an integer"
    if isinstance(v, numbers.Real):
        return "a float"
    if isinstance(v, (list, tuple)):
        return "a list"
    if isinstance(v, dict):
        return "a table"
    return f"a {type(v).__name__}"


def _got(v: Any) -> str:
    return f"{_show(v)} ({_kind(v)})"


def _g(x: float) -> str:
    """Compact number for messages: 2 rather than 2.0."""
    return f"{x:g}"


# --------------------------------------------------------------------------
# Value parsers (one per field; reused later for sweep samples)

Parser = Callable[[Any], Any]


def _is_number(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and not _is_np_bool(v)


def _is_np_bool(v: Any) -> bool:
    return type(v).__name__ == "bool_"


def _bounds_text(gt, ge, lt, le, lo_label=None, hi_label=None) -> str:
    lo = gt if gt is not None else ge
    hi = lt if lt is not None else le
    lo_s = lo_label or (None if lo is None else _g(lo))
    hi_s = hi_label or (None if hi is None else _g(hi))
    if lo is not None and hi is not None:
        left = "(" if gt is not None else "["
        right = ")" if lt is not None else "]"
        return f"must be in {left}{lo_s}, {hi_s}{right}"
    if lo is not None:
        return f"must be {'>' if gt is not None else '>='} {lo_s}"
    return f"must be {'<' if lt is not None else '<='} {hi_s}"


def _check_bounds(x, gt, ge, lt, le, lo_label=None, hi_label=None):
    ok = (
        (gt is None or x > gt)
        and (ge is None or x >= ge)
        and (lt is None or x < lt)
        and (le is None or x <= le)
    )
    if not ok:
        raise _Invalid(f"{_bounds_text(gt, ge, lt, le, lo_label, hi_label)}, got {_show(x)}")


def _number(gt=None, ge=None, lt=None, le=None, *, lo_label=None, hi_label=None) -> Parser:
    """A finite int or float, returned as float, within the given bounds."""

    def parse(v):
        if not _is_number(v):
            raise _Invalid(f"expected a number, got {_got(v)}")
        x = float(v)
        if not math.isfinite(x):
            raise _Invalid(f"must be a finite number, got {_show(x)}")
        _check_bounds(x, gt, ge, lt, le, lo_label, hi_label)
        return x

    parse.expects = "a number"
    return parse


def _integer(gt=None, ge=None) -> Parser:
    """An int (not a float, not a bool) within the given bounds."""

    def parse(v):
        if not isinstance(v, numbers.Integral) or isinstance(v, bool) or _is_np_bool(v):
            raise _Invalid(f"expected an integer, got {_got(v)}")
        x = int(v)
        _check_bounds(x, gt, ge, None, None)
        return x

    parse.expects = "an integer"
    return parse


def _boolean() -> Parser:
    def parse(v):
        if not isinstance(v, bool):
            raise _Invalid(f"expected true or false, got {_got(v)}")
        return v

    parse.expects = "true or false"
    return parse


def _choice(*options: str) -> Parser:
    def parse(v):
        if not isinstance(v, str) or v not in options:
            opts = ", ".join(repr(o) for o in options)
            raise _Invalid(f"expected one of {opts}, got {_got(v)}")
        return v

    parse.expects = "one of " + ", ".join(repr(o) for o in options)
    return parse


def _string() -> Parser:
    def parse(v):
        if not isinstance(v, str):
            raise _Invalid(f"expected a string, got {_got(v)}")
        return v

    parse.expects = "a string"
    return parse


def _vector(n: int, item: Parser | None = None) -> Parser:
    """A list of exactly n numbers (each parsed by item), returned as a tuple."""
    item = item or _number()

    def parse(v):
        want = f"expected a list of {n} numbers"
        if not isinstance(v, (list, tuple)):
            raise _Invalid(f"{want}, got {_got(v)}")
        if len(v) != n:
            raise _Invalid(f"{want}, got a list of {len(v)}: {_show(v)}")
        out = []
        for i, x in enumerate(v):
            try:
                out.append(item(x))
            except _Invalid as e:
                raise _Invalid(f"{want}, got {_show(v)} (element {i}: {e.reason})") from None
        return tuple(out)

    parse.expects = f"a list of {n} numbers"
    return parse


def _optional(inner: Parser) -> Parser:
    def parse(v):
        return None if v is None else inner(v)

    parse.expects = getattr(inner, "expects", "a value") + " (optional)"
    return parse


def _f(default, parse: Parser, unit: str, doc: str):
    """A config field: default, parser, unit ("" if dimensionless) and doc."""
    return field(default=default, metadata={"parse": parse, "unit": unit, "doc": doc})


# --------------------------------------------------------------------------
# Sections


class _Section:
    """Mixin: parse every field and run the section's cross-field checks."""

    _name: ClassVar[str] = ""

    def __post_init__(self):
        try:
            for f in dataclasses.fields(self):
                try:
                    object.__setattr__(self, f.name, f.metadata["parse"](getattr(self, f.name)))
                except _Invalid as e:
                    sub = e.key if e.key == f.name or e.key.startswith(f.name + ".") else f.name
                    raise _Invalid(e.reason, sub) from None
            self._check()
        except _Invalid as e:
            p = f"{self._name}."
            raise ConfigError("<python>", p + e.key, e.reason, tuple(p + r for r in e.related)) from None

    def _check(self) -> None:
        pass


def _ratio_is_integer(num: float, den: float) -> bool:
    r = num / den
    return abs(r - round(r)) <= 1e-9


@dataclass(frozen=True)
class RunConfig(_Section):
    """``[run]``: simulation length and rates."""

    _name: ClassVar[str] = "run"
    backend: str = _f("ideal", _choice("ideal", "mjx"), "", "plant: 'ideal' (kinematic pushing) or 'mjx' (MuJoCo MJX physics)")
    horizon_s: float = _f(120.0, _number(gt=0), "s", "simulated time per rollout")
    plant_hz: float = _f(50.0, _number(gt=0), "Hz", "plant (physics / integration) rate")
    camera_hz: float = _f(10.0, _number(gt=0), "Hz", "camera frame and control rate; plant_hz / camera_hz must be an integer")
    record_hz: float = _f(5.0, _number(gt=0), "Hz", "trajectory recording rate; camera_hz / record_hz must be an integer")
    seed: int = _f(0, _integer(ge=0), "", "base random seed (pixel noise, sampled cases)")
    dtype: str = _f("float32", _choice("float32", "float64"), "", "floating-point precision of the simulation")

    def _check(self):
        if self.camera_hz > self.plant_hz:
            raise _Invalid(f"must be <= run.plant_hz ({_g(self.plant_hz)}), got {_g(self.camera_hz)}", "camera_hz", ("plant_hz",))
        if not _ratio_is_integer(self.plant_hz, self.camera_hz):
            raise _Invalid(
                f"run.plant_hz / run.camera_hz must be an integer, got {_g(self.plant_hz)} / {_g(self.camera_hz)} = {self.plant_hz / self.camera_hz:.6g}",
                "camera_hz",
                ("plant_hz",),
            )
        if self.record_hz > self.camera_hz:
            raise _Invalid(f"must be <= run.camera_hz ({_g(self.camera_hz)}), got {_g(self.record_hz)}", "record_hz", ("camera_hz",))
        if not _ratio_is_integer(self.camera_hz, self.record_hz):
            raise _Invalid(
                f"run.camera_hz / run.record_hz must be an integer, got {_g(self.camera_hz)} / {_g(self.record_hz)} = {self.camera_hz / self.record_hz:.6g}",
                "record_hz",
                ("camera_hz",),
            )


# Sine of the angle between up and the view direction below which they count
# as parallel (the camera module's tolerance).
_PARALLEL_TOL = 1e-6


@dataclass(frozen=True)
class CameraConfig(_Section):
    """``[camera]``: the fixed pinhole camera (the simulator's; the controller never sees it)."""

    _name: ClassVar[str] = "camera"
    eye: tuple[float, float, float] = _f((6.0, -18.0, 10.0), _vector(3), "m", "camera centre in world coordinates; z > 0 (above the floor)")
    target: tuple[float, float, float] = _f((0.0, -4.0, 0.0), _vector(3), "m", "world point on the optical axis")
    up: tuple[float, float, float] = _f((0.0, 0.0, 1.0), _vector(3), "", "world direction shown upwards in the image; not parallel to target - eye")
    focal_px: float = _f(1000.0, _number(gt=0), "px", "focal length (fx = fy)")
    width: int = _f(1280, _integer(gt=0), "px", "image width")
    height: int = _f(960, _integer(gt=0), "px", "image height")
    cx: float | None = _f(None, _optional(_number()), "px", "principal point u; default width / 2; inside the image")
    cy: float | None = _f(None, _optional(_number()), "px", "principal point v; default height / 2; inside the image")
    skew: float = _f(0.0, _number(), "px", "skew (multiplies y/z in u)")
    k1: float = _f(0.0, _number(), "", "radial distortion coefficient of r^2")
    k2: float = _f(0.0, _number(), "", "radial distortion coefficient of r^4")
    noise_px: float = _f(0.0, _number(ge=0), "px", "standard deviation of Gaussian pixel noise")
    marker_noise_px: float | None = _f(None, _optional(_number(ge=0)), "px",
                                       "pixel noise of the robots' markers alone (default: noise_px)")

    @property
    def cx_px(self) -> float:
        """Principal point u [px], resolved (width / 2 when cx is unset)."""
        return self.width / 2 if self.cx is None else self.cx

    @property
    def cy_px(self) -> float:
        """Principal point v [px], resolved (height / 2 when cy is unset)."""
        return self.height / 2 if self.cy is None else self.cy

    def _check(self):
        if not self.eye[2] > 0:
            raise _Invalid(f"the camera must be above the floor (eye z > 0), got eye = {_show(list(self.eye))}", "eye")
        if self.cx is not None and not 0 <= self.cx <= self.width:
            raise _Invalid(f"must lie inside the image, in [0, {self.width}] (camera.width), got {_g(self.cx)}", "cx", ("width",))
        if self.cy is not None and not 0 <= self.cy <= self.height:
            raise _Invalid(f"must lie inside the image, in [0, {self.height}] (camera.height), got {_g(self.cy)}", "cy", ("height",))
        d = [t - e for t, e in zip(self.target, self.eye)]
        dn = math.sqrt(sum(x * x for x in d))
        if dn == 0:
            raise _Invalid(f"equals camera.eye ({_show(list(self.eye))}); the camera needs a viewing direction", "target", ("eye",))
        un = math.sqrt(sum(x * x for x in self.up))
        if un == 0:
            raise _Invalid("must be a non-zero vector, got [0, 0, 0]", "up")
        f = [x / dn for x in d]
        u = [x / un for x in self.up]
        cross = (f[1] * u[2] - f[2] * u[1], f[2] * u[0] - f[0] * u[2], f[0] * u[1] - f[1] * u[0])
        if math.sqrt(sum(x * x for x in cross)) <= _PARALLEL_TOL:
            view = "[" + ", ".join(f"{x:.3g}" for x in f) + "]"
            raise _Invalid(
                f"is parallel to the viewing direction (camera.target - camera.eye ~ {view}), got {_show(list(self.up))}; "
                "choose an up not parallel to it (for a camera looking straight down, e.g. [0, 1, 0])",
                "up",
                ("eye", "target"),
            )


@dataclass(frozen=True)
class ObjectConfig(_Section):
    """``[object]``: the pushed box."""

    _name: ClassVar[str] = "object"
    size: tuple[float, float, float] = _f(
        (1.0, 0.8, 0.5),
        _vector(3, _number(gt=0)),
        "m",
        "extent along body x (rear face width), along body y (pushing direction), height; all > 0",
    )
    mu_c: float = _f(0.6, _number(gt=0), "", "robot-object friction coefficient")
    mu_f: float = _f(0.5, _number(gt=0), "", "object-floor friction coefficient")
    mass: float = _f(10.0, _number(gt=0), "kg", "object mass")
    features: str = _f("corners", _choice("corners", "corners+midpoints"), "", "image features on the top face")


@dataclass(frozen=True)
class RobotsConfig(_Section):
    """``[robots]``: the two pushing robots (identical)."""

    _name: ClassVar[str] = "robots"
    radius: float = _f(0.15, _number(gt=0), "m", "robot body radius")
    marker_height: float = _f(0.3, _number(gt=0), "m", "height of the robot's image markers")
    marker_spacing: float = _f(0.2, _number(gt=0), "m", "distance between a robot's two markers")
    max_speed: float = _f(2.0, _number(gt=0), "m/s", "linear speed limit")
    max_turn_rate: float = _f(3.0, _number(gt=0), "rad/s", "turn rate limit")
    offset_fraction: float = _f(
        0.5, _number(gt=0, le=1), "", "pushing-point lateral offset as a fraction of the available half-width, in (0, 1]"
    )


@dataclass(frozen=True)
class GainsConfig(_Section):
    """``[gains]``: control law gains (17), (18), (28)."""

    _name: ClassVar[str] = "gains"
    k_rho: float = _f(0.1, _number(gt=0), "1/s", "distance gain k_rho of (17)")
    k_alpha: float = _f(0.65, _number(gt=0), "1/s", "bearing gain k_alpha of (18)")
    k_phi: float = _f(0.3, _number(gt=0), "1/s", "orientation gain k_phi of (18)")
    k_omega: float = _f(2.0, _number(gt=0), "1/s", "robot heading gain k_omega of (28)")
    feedforward: bool = _f(False, _boolean(), "", "add the object's omega to the robots' turn rates (28) (removes the heading lag omega / k_omega)")


@dataclass(frozen=True)
class RectifierConfig(_Section):
    """``[rectifier]``: how the image is rectified to the similarity plane."""

    _name: ClassVar[str] = "rectifier"
    mode: str = _f("fused", _choice("per_frame", "held", "fused"), "", "rectifier mode (README: the vision front-end)")
    calibration_views: int = _f(
        8, _integer(ge=0), "", "views of the object at a few orientations fused into a rectifier before the run; 0 = none"
    )
    frame_gate: float = _f(0.2, _number(gt=0, le=1), "", "|sin theta| a frame needs for per_frame mode to use its rectifier, in (0, 1]")
    hold_gate: float = _f(0.5, _number(gt=0, le=1), "", "|sin theta| a frame needs to be held or fused, in (0, 1]")


@dataclass(frozen=True)
class ControlConfig(_Section):
    """``[control]``: pushing-point and direction logic."""

    _name: ClassVar[str] = "control"
    preset: str = _f("paper", _choice("paper", "sticking"), "", "defaults for the keys below not set in the file or by --set: \"paper\" = the paper's law; \"sticking\" = the law for sticking contacts on the MJX plant (STICKING_PRESET: face-normal pushes, estimated pivot, curvature bound 0.4, measured feed-forward, wide pushing points, the ideal plant's pivot on the contact line; docs/mjx_plant.md)")
    choose_direction: bool = _f(True, _boolean(), "", "choose the pushing direction by eq. (22); false: delta = 0")
    direction_set: str = _f("any", _choice("any", "face_normals"), "", "the directions (22) chooses from: \"any\" (the paper); \"face_normals\" = only pushes along a face's inward normal, the directions two non-holonomic robots can turn the object along (with max_curvature > 0: the one whose initial command respects the bound, else needs the least curvature)")
    friction_cones: bool = _f(True, _boolean(), "", "keep pushing points inside their friction cones")
    k_min: float = _f(0.8, _number(gt=0), "", "lower bound of the unknown scale k of (16); 0 < k_min <= k_max")
    k_max: float = _f(1.4, _number(gt=0), "", "upper bound of the unknown scale k of (16)")
    eps_alpha: float = _f(0.7, _number(gt=0, lt=math.pi / 2, hi_label="pi/2"), "rad", "margin eps_alpha of (23)/(25), in (0, pi/2)")
    strict_angular_speed: bool = _f(False, _boolean(), "", "enforce the angular-speed condition (23), |omega| <= v / r, at every step (false: only monitor it)")
    cone_safety_deg: float = _f(2.0, _number(ge=0, lt=90), "deg", "the direction choice keeps this far inside the contacts' friction cones, in [0, 90)")
    max_curvature: float = _f(0.0, _number(ge=0), "rad/L", "clip the object's turn rate to |omega| <= max_curvature * v (per object size L); 0 = off, the paper's law")
    contact_speeds: str = _f("paper", _choice("paper", "normal"), "", "robot speeds: \"paper\" = (27); \"normal\" = match each contact's normal velocity (keeps off-normal pushes in contact)")
    feedforward_rate: str = _f("command", _choice("command", "measured"), "", "the object's turn rate that gains.feedforward adds to (28): \"command\" = the law's omega (18); \"measured\" = the object's turn over the last camera frame, from two images (what the robots' headings must follow when speed limits or ramps keep the commanded twist from being realised)")
    reference_point: str = _f("centroid", _choice("centroid", "contact_line", "estimated"), "", "the object point the law (17)-(18) steers: \"centroid\" = G (the paper); \"contact_line\" = on the line of the two pushing points; \"estimated\" = the point without sideways motion, estimated from the image (starts at the contact line)")
    ideal_pivot: str = _f("centroid", _choice("centroid", "contact_line"), "", "the ideal plant's non-holonomic point: \"centroid\" = G (the paper's (15)); \"contact_line\" = on the line of the two contacts (as sticking contacts make it)")

    def _check(self):
        if self.k_min > self.k_max:
            raise _Invalid(f"must be <= control.k_max ({_g(self.k_max)}), got {_g(self.k_min)}", "k_min", ("k_max",))


@dataclass(frozen=True)
class ConvergenceConfig(_Section):
    """``[convergence]``: when a rollout counts as done or failed."""

    _name: ClassVar[str] = "convergence"
    rho_frac: float = _f(0.01, _number(gt=0, lt=1), "", "converged when rho < rho_frac * rho_0, in (0, 1)")
    phi_deg: float = _f(0.5, _number(gt=0), "deg", "converged when |phi| < phi_deg")
    degenerate_grace_s: float = _f(2.0, _number(ge=0), "s", "how long the vision may stay degenerate before the rollout fails")
    contact_loss_s: float = _f(0.5, _number(ge=0), "s", "how long a robot may lose contact before the rollout fails")


# Keys a sweep may vary per rollout (everything else shapes the compiled program).
SWEEP_KEYS = (
    "start.x", "start.y", "start.theta_deg",
    "camera.eye.x", "camera.eye.y", "camera.eye.z", "camera.target.x", "camera.target.y", "camera.target.z",
    "camera.focal_px", "camera.cx", "camera.cy", "camera.k1", "camera.k2", "camera.noise_px", "camera.marker_noise_px",
    "object.mu_c", "object.mu_f", "object.mass", "object.size.x", "object.size.y", "object.size.z",
    "gains.k_rho", "gains.k_alpha", "gains.k_phi", "gains.k_omega",
    "robots.max_speed", "robots.max_turn_rate",
)
_AXIS_KINDS = ("values", "linspace", "uniform", "normal")


def _axes() -> Parser:
    """``[sweep.axes]``: KEY = [v, ...] | {values = [...]} | {linspace = [lo, hi, n]} | {uniform = [lo, hi]} | {normal = [mean, std]}.

    Returned as a tuple of (key, kind, args) sorted by key (a canonical form)."""

    def parse(v):
        if isinstance(v, tuple) and all(isinstance(a, tuple) and len(a) == 3 for a in v):
            v = {k: {kind: list(args)} for k, kind, args in v}
        if not isinstance(v, dict):
            raise _Invalid(f"expected a table of axes (KEY = spec), got {_got(v)}")
        out = []
        for key, spec in v.items():
            if key not in SWEEP_KEYS:
                raise _Invalid(f"{key!r} cannot be swept (sweepable: {_known(SWEEP_KEYS)})", f"axes.{key}")
            if isinstance(spec, (list, tuple)):
                spec = {"values": list(spec)}
            if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in _AXIS_KINDS:
                raise _Invalid(f"expected a list of values or a table with one of {_known(_AXIS_KINDS)}, got {_show(spec)}", f"axes.{key}")
            kind, args = next(iter(spec.items()))
            if not isinstance(args, (list, tuple)) or not all(_is_number(a) for a in args):
                raise _Invalid(f"{kind}: expected a list of numbers, got {_show(args)}", f"axes.{key}")
            args = tuple(float(a) for a in args)
            need = {"linspace": 3, "uniform": 2, "normal": 2}.get(kind)
            if kind == "values" and len(args) == 0:
                raise _Invalid("values: at least one value is required", f"axes.{key}")
            if need is not None and len(args) != need:
                raise _Invalid(f"{kind}: expected {need} numbers, got {len(args)}", f"axes.{key}")
            if kind == "linspace" and (args[2] < 1 or args[2] != int(args[2])):
                raise _Invalid(f"linspace: the count must be an integer >= 1, got {_g(args[2])}", f"axes.{key}")
            if kind == "uniform" and not args[0] < args[1]:
                raise _Invalid(f"uniform: needs lo < hi, got {_show(list(args))}", f"axes.{key}")
            if kind == "normal" and not args[1] >= 0:
                raise _Invalid(f"normal: the standard deviation must be >= 0, got {_g(args[1])}", f"axes.{key}")
            out.append((key, kind, args))
        return tuple(sorted(out))

    parse.expects = "a table of axes"
    return parse


FIGURE_KINDS = ("auto", "pose_region", "camera", "friction", "gains", "rectifier", "noise")
_VARIANT_NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_+-]*$")


def _frozen(v: Any) -> Any:
    """TOML value with lists as tuples (a frozen config holds no mutable values)."""
    if isinstance(v, (list, tuple)):
        return tuple(_frozen(x) for x in v)
    if isinstance(v, dict):
        return tuple((k, _frozen(x)) for k, x in v.items())
    return v


def _variants() -> Parser:
    """``[sweep.variants]``: NAME = { "section.key" = value, ... }: each variant is the whole sweep
    with these keys changed (non-sweepable keys too: rectifier.mode, control.choose_direction, ...).

    Returned as a tuple of (name, ((key, value), ...)) in file order.  The keys
    are checked here for shape; the values when the variant's config is built
    (``variant_configs``), before any rollout runs."""

    def parse(v):
        if isinstance(v, tuple) and all(isinstance(a, tuple) and len(a) == 2 for a in v):
            return v
        if not isinstance(v, dict):
            raise _Invalid(f"expected a table of variants (NAME = {{KEY = value, ...}}), got {_got(v)}")
        out = []
        for name, sets in v.items():
            if not _VARIANT_NAME_RE.match(name):
                raise _Invalid("a variant name is used as a directory name: letters, digits, _ + - only (no dots: TOML would read a.b as a table in a table)", f"variants.{name}")
            if not isinstance(sets, dict):
                raise _Invalid(f"expected a table of KEY = value overrides, got {_got(sets)}", f"variants.{name}")
            items = []
            for key, val in sets.items():
                if isinstance(val, dict):
                    raise _Invalid("expected a value (a number, string, boolean or list), got a table", f"variants.{name}.{key}")
                head = key.split(".", 1)[0].split("[", 1)[0]
                if head == "sweep":
                    raise _Invalid("a variant cannot change the sweep itself (its axes, samples or variants)", f"variants.{name}.{key}")
                if head not in _TOP_KEYS or (head != "cases" and "." not in key):
                    raise _Invalid(f"expected a key like section.key (sections: {_known(k for k in _TOP_KEYS if k != 'sweep')})",
                                   f"variants.{name}.{key}")
                items.append((key, _frozen(val)))
            out.append((name, tuple(items)))
        return tuple(out)

    parse.expects = "a table of variants"
    return parse


_FULL_KEYS = ("samples", "chunk", "axes")


def _full() -> Parser:
    """``[sweep.full]``: the sweep at full (GPU) size, selected by ``pushvs run --full``: any of
    samples, chunk and axes (axes given here replace the same keys' axes and add new ones)."""
    samples, chunk, axes = _integer(gt=0), _integer(gt=0), _axes()

    def parse(v):
        if isinstance(v, tuple) and all(isinstance(a, tuple) and len(a) == 2 for a in v):
            v = {k: (x if k != "axes" else x) for k, x in v}
        if not isinstance(v, dict):
            raise _Invalid(f"expected a table with any of {_known(_FULL_KEYS)}, got {_got(v)}")
        out = []
        for k in v:
            if k not in _FULL_KEYS:
                raise _Invalid(f"unknown key (known: {_known(_FULL_KEYS)})", f"full.{k}")
        for k, p in (("samples", samples), ("chunk", chunk), ("axes", axes)):
            if k in v:
                try:
                    out.append((k, p(v[k])))
                except _Invalid as e:
                    raise _Invalid(e.reason, f"full.{e.key}" if e.key else f"full.{k}") from None
        return tuple(out)

    parse.expects = "a table"
    return parse


@dataclass(frozen=True)
class SweepConfig(_Section):
    """``[sweep]``: the rollouts of ``pushvs run``: every case times the grid of the grid axes times ``samples`` draws."""

    _name: ClassVar[str] = "sweep"
    seed: int = _f(0, _integer(ge=0), "", "seed of the distribution axes' draws")
    samples: int = _f(1, _integer(gt=0), "", "draws of the distribution axes per grid point and case")
    chunk: int = _f(256, _integer(gt=0), "", "rollouts per chunk (one compiled call, one result file)")
    axes: tuple = _f((), _axes(), "", "the swept keys: KEY = [values] | {linspace = [lo, hi, n]} | {uniform = [lo, hi]} | {normal = [mean, std]}")
    figures: str = _f("auto", _choice(*FIGURE_KINDS), "", "the figures `pushvs run` and `pushvs plot` draw: " + " | ".join(FIGURE_KINDS))
    variants: tuple = _f((), _variants(), "", "[sweep.variants.NAME]: the sweep run again with these KEY = value changes, into OUT/NAME")
    full: tuple = _f((), _full(), "", "[sweep.full]: samples / chunk / axes of the full-size sweep (`pushvs run --full`)")


def _range(gt=None, ge=None) -> Parser:
    """[lo, hi] with lo < hi, both within the bounds."""
    vec = _vector(2, _number(gt=gt, ge=ge))

    def parse(v):
        lo, hi = vec(v)
        if not lo < hi:
            raise _Invalid(f"expected [lo, hi] with lo < hi, got {_show(list(v))}")
        return (lo, hi)

    parse.expects = "[lo, hi]"
    return parse


@dataclass(frozen=True)
class OptimizeConfig(_Section):
    """``[optimize]``: gradient-based gain tuning of ``pushvs optimize`` (docs/optimize.md)."""

    _name: ClassVar[str] = "optimize"
    steps: int = _f(30, _integer(gt=0), "", "optimiser steps (each runs the training batch once)")
    learning_rate: float = _f(0.1, _number(gt=0), "", "optax learning rate on the unconstrained parameters u")
    optimizer: str = _f("adam", _choice("adam", "sgd"), "", "optax optimiser")
    clip_norm: float = _f(1.0, _number(ge=0), "", "clip the gradient's global norm to this (0 = no clipping)")
    gradient: str = _f("auto", _choice("auto", "reverse", "forward"), "",
                       "gradient route: reverse (jax.grad), forward (jax.jacfwd over the 4 parameters); auto = reverse on the ideal plant, forward on MJX")
    batch: int = _f(8, _integer(gt=0), "", "training draws per case and grid point of [sweep.axes] (the sweep's samples)")
    seed: int = _f(1, _integer(ge=0), "", "seed of the training batch's draws of [sweep.axes] (replaces sweep.seed)")
    heldout: int = _f(8, _integer(gt=0), "", "held-out draws per case and grid point")
    heldout_seed: int = _f(2, _integer(ge=0), "", "seed of the held-out draws; must differ from seed")
    k_rho_range: tuple = _f((0.01, 1.0), _range(gt=0), "1/s", "bounds of k_rho")
    k_phi_range: tuple = _f((0.01, 1.0), _range(gt=0), "1/s", "bounds of k_phi")
    k_omega_range: tuple = _f((0.2, 5.0), _range(gt=0), "1/s", "bounds of k_omega")
    k_alpha_excess_range: tuple = _f((0.001, 2.0), _range(gt=0), "1/s",
                                     "bounds of k_alpha above the floor k_phi + max(k_phi, max(k_max, 1) k_rho) that (19) and (20) need")
    softness: float = _f(0.5, _number(gt=0), "", "tau of the soft convergence indicator sigmoid(ln e / tau) (docs/optimize.md)")
    w_final: float = _f(10.0, _number(ge=0), "s", "weight of the final error term ln(1 + e(T))")
    w_pull: float = _f(100.0, _number(ge=0), "s/m", "weight of the commanded pulling, integral of softplus-smoothed max(0, -min_i v_i) dt")
    w_conditions: float = _f(100.0, _number(ge=0), "s^2", "weight of the smoothed violations of (25), (26) and the ordering condition (corrected margins)")
    search: bool = _f(True, _boolean(), "", "also run random search with the same rollout budget and print the comparison table")
    plot_cases: int = _f(2, _integer(ge=0), "", "held-out rollouts drawn before / after (0 = no trajectory figure)")

    def _check(self):
        if self.heldout_seed == self.seed:
            raise _Invalid(f"must differ from optimize.seed ({self.seed}): the held-out poses must not be the training poses",
                           "heldout_seed", ("seed",))


@dataclass(frozen=True)
class CaseConfig:
    """One ``[[cases]]`` entry: a start pose pushed to the target (0, 0, 0).

    Attributes:
        start: (x [m], y [m], theta [deg]); theta as in the README (motion
            direction from world +y, counter-clockwise).
        name: label; ``None`` becomes ``"case{i}"`` inside a Config.
    """

    start: tuple[float, float, float]
    name: str | None = None

    _parse_start: ClassVar[Parser] = staticmethod(_vector(3))
    _parse_name: ClassVar[Parser] = staticmethod(_optional(_string()))

    def __post_init__(self):
        for key, parse in (("start", self._parse_start), ("name", self._parse_name)):
            try:
                object.__setattr__(self, key, parse(getattr(self, key)))
            except _Invalid as e:
                raise ConfigError("<python>", f"case.{key}", e.reason) from None
        if self.name == "":
            raise ConfigError("<python>", "case.name", "must not be empty")


_PAPER_CASES = (
    CaseConfig((4.0, -6.0, -50.0), "case0"),
    CaseConfig((2.0, -11.0, 0.0), "case1"),
    CaseConfig((-3.0, -8.0, 40.0), "case2"),
)


@dataclass(frozen=True)
class Config:
    """A whole experiment. Sections are attributes: ``cfg.run.horizon_s``, ``cfg.cases[0].start``."""

    run: RunConfig = field(default_factory=RunConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    object: ObjectConfig = field(default_factory=ObjectConfig)
    robots: RobotsConfig = field(default_factory=RobotsConfig)
    gains: GainsConfig = field(default_factory=GainsConfig)
    rectifier: RectifierConfig = field(default_factory=RectifierConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    convergence: ConvergenceConfig = field(default_factory=ConvergenceConfig)
    sweep: SweepConfig = field(default_factory=SweepConfig)
    optimize: OptimizeConfig = field(default_factory=OptimizeConfig)
    cases: tuple[CaseConfig, ...] = _PAPER_CASES

    def __post_init__(self):
        for name, cls in _SECTIONS.items():
            v = getattr(self, name)
            if not isinstance(v, cls):
                raise ConfigError("<python>", name, f"expected a {cls.__name__}, got {type(v).__name__}")
        cases = self.cases
        if not isinstance(cases, (list, tuple)):
            raise ConfigError("<python>", "cases", f"expected a tuple of CaseConfig, got {type(cases).__name__}")
        if len(cases) == 0:
            raise ConfigError("<python>", "cases", "at least one case is required")
        out = []
        seen: dict[str, int] = {}
        for i, c in enumerate(cases):
            if not isinstance(c, CaseConfig):
                raise ConfigError("<python>", f"cases[{i}]", f"expected a CaseConfig, got {type(c).__name__}")
            if c.name is None:
                c = CaseConfig(c.start, f"case{i}")
            if c.name in seen:
                j = seen[c.name]
                raise ConfigError(
                    "<python>", f"cases[{i}].name", f"duplicate case name {c.name!r} (also cases[{j}].name)", (f"cases[{j}].name",)
                )
            seen[c.name] = i
            out.append(c)
        object.__setattr__(self, "cases", tuple(out))

    def replace(self, **changes) -> "Config":
        """``dataclasses.replace`` on the whole config (sections are replaced whole)."""
        return dataclasses.replace(self, **changes)


_SECTIONS: dict[str, type] = {
    "run": RunConfig,
    "camera": CameraConfig,
    "object": ObjectConfig,
    "robots": RobotsConfig,
    "gains": GainsConfig,
    "rectifier": RectifierConfig,
    "control": ControlConfig,
    "convergence": ConvergenceConfig,
    "sweep": SweepConfig,
    "optimize": OptimizeConfig,
}
_TOP_KEYS = tuple(_SECTIONS) + ("cases",)
_CASE_KEYS = ("start", "name")


def _field_names(cls) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]


def default_config() -> Config:
    """The paper's configuration (equal to ``experiments/paper.toml``)."""
    return Config()


# --------------------------------------------------------------------------
# Building a Config from a raw (TOML-shaped) dict


def _known(names: Iterable[str]) -> str:
    return ", ".join(names)


def _build_case(i: int, v: Any) -> CaseConfig:
    key = f"cases[{i}]"
    if isinstance(v, (list, tuple)):
        v = {"start": v}
    if not isinstance(v, dict):
        raise _Invalid(
            f"expected a table with start = [x_m, y_m, theta_deg] (and optionally name), or a list [x_m, y_m, theta_deg], got {_got(v)}",
            key,
        )
    for k in v:
        if k not in _CASE_KEYS:
            raise _Invalid(f"unknown key (known: {_known(_CASE_KEYS)})", f"{key}.{k}")
    if "start" not in v:
        raise _Invalid("missing: every case needs start = [x_m, y_m, theta_deg]", f"{key}.start")
    try:
        return CaseConfig(v["start"], v.get("name"))
    except ConfigError as e:
        raise _Invalid(e.reason, key + e.key[len("case") :]) from None


def _build(raw: dict) -> Config:
    """raw dict -> Config; raises _Invalid with full dotted keys."""
    for name in raw:
        if name not in _TOP_KEYS:
            raise _Invalid(f"unknown section (known: {_known(_TOP_KEYS)})", name)
    sections = {}
    for name, cls in _SECTIONS.items():
        table = raw.get(name, {})
        if not isinstance(table, dict):
            raise _Invalid(f"expected a table [{name}], got {_got(table)}", name)
        names = _field_names(cls)
        for k in table:
            if k not in names:
                raise _Invalid(f"unknown key (known: {_known(names)})", f"{name}.{k}")
        try:
            sections[name] = cls(**table)
        except ConfigError as e:
            raise _Invalid(e.reason, e.key, e.related) from None
    if "cases" in raw:
        cases = raw["cases"]
        if not isinstance(cases, (list, tuple)):
            raise _Invalid(f"expected an array of tables [[cases]] or a list of [x_m, y_m, theta_deg] triples, got {_got(cases)}", "cases")
        sections["cases"] = tuple(_build_case(i, c) for i, c in enumerate(cases))
    try:
        return Config(**sections)
    except ConfigError as e:
        raise _Invalid(e.reason, e.key, e.related) from None


# --------------------------------------------------------------------------
# --set overrides

_KEY_RE = re.compile(r"^(?P<head>[A-Za-z_][A-Za-z0-9_]*)(?:\[(?P<index>-?\d+)\])?(?:\.(?P<tail>[A-Za-z_][A-Za-z0-9_+-]*))?$")


def _parse_override_value(text: str) -> Any:
    """A TOML value; anything that is not one is taken as a bare string."""
    try:
        doc = tomllib.loads(f"v = {text}")
    except tomllib.TOMLDecodeError:
        return text
    if list(doc) != ["v"]:
        return text
    return doc["v"]


def _case_as_table(v: Any) -> Any:
    return {"start": v} if isinstance(v, (list, tuple)) else v


def _apply_override(raw: dict, item: str) -> str:
    """Apply one "KEY=VALUE" to raw in place; return the normalised key."""
    if not isinstance(item, str) or "=" not in item:
        raise ConfigError("--set", str(item), "expected KEY=VALUE (e.g. camera.focal_px=1200)")
    key, _, text = item.partition("=")
    key, text = key.strip(), text.strip()
    value = _parse_override_value(text)
    m = _KEY_RE.match(key)
    if not m:
        raise ConfigError("--set", key, "expected a key like section.key, cases or cases[i].start")
    head, index, tail = m["head"], m["index"], m["tail"]
    if head not in _TOP_KEYS:
        raise ConfigError("--set", key, f"unknown section {head!r} (known: {_known(_TOP_KEYS)})")
    if head == "cases":
        if index is None:
            if tail is not None:
                raise ConfigError("--set", key, "expected cases (the whole list) or cases[i].start / cases[i].name")
            raw["cases"] = value
            return "cases"
        if "cases" not in raw:
            raw["cases"] = [{"start": list(c.start), "name": c.name} for c in _PAPER_CASES]
        cases = raw["cases"]
        if not isinstance(cases, list):
            raise ConfigError("--set", key, f"cases is not a list here, got {_got(cases)}")
        i = int(index)
        if not 0 <= i < len(cases):
            raise ConfigError("--set", key, f"no such case: there are {len(cases)} (cases[0] .. cases[{len(cases) - 1}])")
        if tail is None:
            cases[i] = value
            return f"cases[{i}]"
        if tail not in _CASE_KEYS:
            raise ConfigError("--set", key, f"unknown key (known: {_known(_CASE_KEYS)})")
        c = _case_as_table(cases[i])
        if not isinstance(c, dict):
            raise ConfigError("--set", key, f"cases[{i}] is not a table here, got {_got(c)}")
        c = dict(c)
        c[tail] = value
        cases[i] = c
        return f"cases[{i}].{tail}"
    if index is not None:
        raise ConfigError("--set", key, f"{head} is a section, not a list; expected {head}.key")
    names = _field_names(_SECTIONS[head])
    if tail is None:
        raise ConfigError("--set", key, f"expected {head}.key (keys: {_known(names)})")
    if tail not in names:
        raise ConfigError("--set", key, f"unknown key (known: {_known(names)})")
    table = raw.setdefault(head, {})
    if not isinstance(table, dict):
        raise ConfigError("--set", key, f"{head} is not a table here, got {_got(table)}")
    table[tail] = value
    return key


def _covers(override_key: str, key: str) -> bool:
    """Whether a value at key was (part of) what override_key set, or contains it."""
    a, b = override_key, key
    return a == b or b.startswith(a + ".") or b.startswith(a + "[") or a.startswith(b + ".") or a.startswith(b + "[")


def _source(file: str, overridden: Sequence[str], keys: Sequence[str]) -> str:
    return "--set" if any(_covers(o, k) for o in overridden for k in keys) else file


# Keys whose values decide what the camera sees.
_VISIBILITY_KEYS = ("camera", "object.size", "object.features", "cases")


# control.preset = "sticking": the values its keys take unless the file or --set gives them.
# With them the paper's three pushes converge on the MJX plant, both robots in contact
# throughout (docs/mjx_plant.md, "Face-normal pushes under a curvature bound").
STICKING_PRESET = {
    "control": {"direction_set": "face_normals", "reference_point": "estimated", "max_curvature": 0.4,
                "feedforward_rate": "measured", "ideal_pivot": "contact_line"},
    "gains": {"feedforward": True},
    "robots": {"offset_fraction": 0.9},
}


def _apply_preset(raw: dict) -> None:
    control = raw.get("control")
    if not isinstance(control, dict) or control.get("preset") != "sticking":
        return
    for section, values in STICKING_PRESET.items():
        table = raw.setdefault(section, {})
        if isinstance(table, dict):
            for k, v in values.items():
                table.setdefault(k, v)


def _finish(raw: dict, file: str, overrides: Sequence[str], validate: bool) -> Config:
    if isinstance(overrides, str):
        overrides = (overrides,)
    for name in raw:
        if name not in _TOP_KEYS:
            raise ConfigError(file, name, f"unknown section (known: {_known(_TOP_KEYS)})")
    overridden = [_apply_override(raw, item) for item in overrides]
    _apply_preset(raw)
    try:
        cfg = _build(raw)
    except _Invalid as e:
        raise ConfigError(_source(file, overridden, (e.key,) + e.related), e.key, e.reason, e.related) from None
    if validate:
        check_camera_sees(cfg, file=_source(file, overridden, _VISIBILITY_KEYS))
    return cfg


def loads_config(text: str, file: str = "<string>", overrides: Sequence[str] = (), *, validate: bool = True) -> Config:
    """Parse TOML text into a Config.

    Args:
        text: TOML document.
        file: name used in error messages.
        overrides: ``"KEY=VALUE"`` strings applied after the text (see load_config).
        validate: run check_camera_sees at the end.

    Raises:
        ConfigError: syntax errors (key ``"<syntax>"``), unknown sections or
            keys, wrong types, out-of-range values, a camera that cannot see
            the object.
    """
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(file, "<syntax>", str(e)) from None
    return _finish(raw, file, overrides, validate)


def load_config(path: str | os.PathLike | None = None, overrides: Sequence[str] = (), *, validate: bool = True) -> Config:
    """Read a config file (or the defaults) and apply ``--set`` overrides.

    Args:
        path: a TOML file; None for the defaults (== experiments/paper.toml).
        overrides: ``"KEY=VALUE"`` strings, applied in order after the file.
            KEY is ``section.key`` (``camera.eye``), ``cases`` (the whole
            list: ``cases=[[4,-6,-50],[2,-11,0]]``) or ``cases[i].start`` /
            ``cases[i].name``. VALUE is parsed as a TOML value
            (``[6,-14,9]``, ``0.2``, ``true``, ``"held"``); if it is not one it
            is taken as a bare string (``held``). Errors in overridden values
            name the file ``--set``.
        validate: run check_camera_sees at the end (False to skip it).

    Returns:
        The validated Config.

    Raises:
        ConfigError.
    """
    if path is None:
        return _finish({}, "<defaults>", overrides, validate)
    file = os.fspath(path)
    try:
        with open(file, "rb") as fh:
            data = fh.read()
    except OSError as e:
        raise ConfigError(file, "<file>", f"cannot read: {e.strerror or e}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(file, "<syntax>", f"not UTF-8: {e}") from None
    return loads_config(text, file, overrides, validate=validate)


def variant_configs(cfg: Config, file: str = "<config>") -> list[tuple[str | None, Config]]:
    """[(name, config)] of the sweep's variants ([(None, cfg)] when it has none).

    Each variant is cfg with ``sweep.variants`` emptied and the variant's
    KEY = value changes applied like ``--set``; a bad key or value raises
    ConfigError naming ``sweep.variants.NAME.KEY`` (call it before any work)."""
    if not cfg.sweep.variants:
        return [(None, cfg)]
    out = []
    for name, sets in cfg.sweep.variants:
        raw = config_to_dict(cfg)
        raw["sweep"]["variants"] = {}
        try:
            c = _finish(raw, file, [f"{k}={_toml_value(_plain(v))}" for k, v in sets], validate=True)
        except ConfigError as e:
            raise ConfigError(file, f"sweep.variants.{name}: {e.key}", e.reason) from None
        out.append((name, c))
    return out


def full_size(cfg: Config) -> Config:
    """cfg with ``[sweep.full]`` applied (samples, chunk; its axes replace or add to ``sweep.axes``)."""
    full = dict(cfg.sweep.full)
    sw = cfg.sweep
    axes = dict((k, (kind, a)) for k, kind, a in sw.axes)
    axes.update((k, (kind, a)) for k, kind, a in full.get("axes", ()))
    new = dataclasses.replace(sw, samples=full.get("samples", sw.samples), chunk=full.get("chunk", sw.chunk),
                              axes=tuple(sorted((k, kind, a) for k, (kind, a) in axes.items())))
    return cfg.replace(sweep=new)


def config_from_dict(d: dict, file: str = "<dict>") -> Config:
    """The Config of a ``config_to_dict`` dict (e.g. the ``config`` of a run's manifest.json), not re-validated for visibility."""
    import copy

    return _finish(copy.deepcopy(d), file, (), validate=False)


def apply_overrides(cfg: Config, overrides: Sequence[str], *, validate: bool = True) -> Config:
    """A copy of cfg with ``"KEY=VALUE"`` overrides applied (as in load_config)."""
    return _finish(config_to_dict(cfg), "<config>", overrides, validate)


# --------------------------------------------------------------------------
# Serialisation


def _plain(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


def config_to_dict(cfg: Config) -> dict:
    """Plain dict (str, int, float, bool, lists, dicts) of cfg; unset optionals are omitted."""
    out: dict[str, Any] = {}
    for name in _SECTIONS:
        sec = getattr(cfg, name)
        out[name] = {f.name: _plain(getattr(sec, f.name)) for f in dataclasses.fields(sec) if getattr(sec, f.name) is not None}
    out["sweep"]["axes"] = {k: {kind: list(args)} for k, kind, args in cfg.sweep.axes}
    out["sweep"]["variants"] = {name: {k: _plain(v) for k, v in sets} for name, sets in cfg.sweep.variants}
    full = dict(cfg.sweep.full)
    if "axes" in full:
        full["axes"] = {k: {kind: list(args)} for k, kind, args in full["axes"]}
    out["sweep"]["full"] = full
    out["cases"] = [{"name": c.name, "start": list(c.start)} for c in cfg.cases]
    return out


def _toml_str(s: str) -> str:
    out = ['"']
    for ch in s:
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)  # shortest round-tripping form: 0.1, 120.0, 1e-05 are all valid TOML
    if isinstance(v, str):
        return _toml_str(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"dump_toml: cannot write {type(v).__name__}")


def dump_toml(cfg: Config) -> str:
    """TOML text that load_config / loads_config read back to an equal Config."""
    d = config_to_dict(cfg)
    lines = ["# pushvs experiment configuration (docs/config.md)"]
    for name in _SECTIONS:
        lines.append("")
        lines.append(f"[{name}]")
        for k, v in d[name].items():
            if isinstance(v, dict):
                continue
            lines.append(f"{k} = {_toml_value(v)}")
        if name == "sweep":
            lines.append("")
            lines.append("[sweep.axes]")
            for k, spec in d[name]["axes"].items():
                (kind, args), = spec.items()
                lines.append(f"{_toml_str(k)} = {{ {kind} = {_toml_value(args)} }}")
            lines.append("")
            lines.append("[sweep.variants]")
            for vname, sets in d[name]["variants"].items():
                lines.append("")
                lines.append(f"[sweep.variants.{_toml_str(vname)}]")
                for k, v in sets.items():
                    lines.append(f"{_toml_str(k)} = {_toml_value(v)}")
            full = d[name]["full"]
            lines.append("")
            lines.append("[sweep.full]")
            if full:
                for k in ("samples", "chunk"):
                    if k in full:
                        lines.append(f"{k} = {_toml_value(full[k])}")
                if "axes" in full:
                    lines.append("")
                    lines.append("[sweep.full.axes]")
                    for k, spec in full["axes"].items():
                        (kind, args), = spec.items()
                        lines.append(f"{_toml_str(k)} = {{ {kind} = {_toml_value(args)} }}")
    for c in d["cases"]:
        lines.append("")
        lines.append("[[cases]]")
        lines.append(f"name = {_toml_value(c['name'])}")
        lines.append(f"start = {_toml_value(c['start'])}")
    return "\n".join(lines) + "\n"


def config_hash(cfg: Config) -> str:
    """sha256 (hex) of the canonical JSON of config_to_dict(cfg)."""
    d = config_to_dict(cfg)
    if cfg.optimize == OptimizeConfig():
        del d["optimize"]  # a config that does not tune gains hashes as it did before [optimize] existed
    text = json.dumps(d, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    return hashlib.sha256(text.encode("ascii")).hexdigest()


# --------------------------------------------------------------------------
# Visibility


def _top_face_points(size, features: str, pose) -> list[list[float]]:
    """World points of the top face at pose (x, y, theta_deg): corners, then edge midpoints."""
    hx, hy, h = size[0] / 2, size[1] / 2, size[2]
    body = [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]  # CCW from above; 0 -> 1 is the rear edge
    if features == "corners+midpoints":
        body = body + [((a[0] + b[0]) / 2, (a[1] + b[1]) / 2) for a, b in zip(body, body[1:] + body[:1])]
    x, y, th = pose[0], pose[1], math.radians(pose[2])
    c, s = math.cos(th), math.sin(th)
    return [[x + c * bx - s * by, y + s * bx + c * by, h] for bx, by in body]


def check_camera_sees(cfg: Config, *, file: str = "<config>") -> None:
    """Raise ConfigError(key="camera") unless the camera sees the object's whole top face
    at the target pose (0, 0, 0) and at every case's start pose.

    The features checked are the top-face corners (and edge midpoints when
    object.features = "corners+midpoints"), projected with the simulator's
    camera (``pushvs_jax.sim.camera``): a point counts as seen when it is in
    front of the camera and inside the image.
    """
    import numpy as np

    from ..sim.camera import look_at, project

    c = cfg.camera
    try:
        cam = look_at(
            c.eye, c.target, c.up, focal_px=c.focal_px, width=c.width, height=c.height,
            cx=c.cx, cy=c.cy, skew=c.skew, k1=c.k1, k2=c.k2,
        )
    except ValueError as e:
        raise ConfigError(file, "camera", str(e)) from None
    poses = [("the target pose", (0.0, 0.0, 0.0))] + [(f"cases[{i}].start", k.start) for i, k in enumerate(cfg.cases)]
    pts = np.array([_top_face_points(cfg.object.size, cfg.object.features, p) for _, p in poses], dtype=np.float64)
    _, visible = project(cam, pts)
    visible = np.asarray(visible)
    R, t = np.asarray(cam.R, np.float64), np.asarray(cam.t, np.float64)
    z = pts @ R[2] + t[2]
    what = "corners" if cfg.object.features == "corners" else "top-face points"
    problems = []
    for (label, pose), vis, zz in zip(poses, visible, z):
        n_out = int((~vis).sum())
        if n_out == 0:
            continue
        n_behind = int((zz <= 0).sum())
        pose_s = "[" + ", ".join(_g(v) for v in pose) + "]"
        where = f"the object at {label}" + (f" = {pose_s}" if label.startswith("cases") else f" {pose_s}")
        detail = f"{n_out} of {len(vis)} {what} outside the image"
        if n_behind:
            detail += f", {n_behind} of them behind the camera"
        problems.append(f"{where} is not fully in view ({detail})")
    if problems:
        raise ConfigError(
            file,
            "camera",
            "; ".join(problems) + " (move camera.eye / camera.target or lower camera.focal_px)",
            ("camera.eye", "camera.target", "camera.focal_px", "cases"),
        )
