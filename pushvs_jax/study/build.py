"""The one mapping from a validated Config to the loop's inputs.

``settings_from_config`` gives the static LoopSettings, ``params_from_config``
the per-case RolloutParams (stacked along a leading axis), ``camera_from_config``
and ``gains_from_config`` the camera and the gains, and ``params_for_rows``
the RolloutParams of rows of a sweep's design.

Every per-rollout config value enters the loop through ``PARAMS_OF`` (config
field -> RolloutParams field). A config field that may be swept says
``sweepable`` in its schema metadata; adding a sweepable parameter is that
field plus its line in ``PARAMS_OF``.
"""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..control import Gains
from ..geometry import centred_polygon
from ..loop import Endgame, HomographyMethod, LoopSettings, MarginStance, PushingRule, RolloutParams, VisionFilter
from ..runtime import on_host
from ..sim.camera import Camera, look_at
from ..vision import RectifierMode
from .config.axes import check_drawn
from .config.schema import SECTIONS, SWEEP_FIELDS, Config

__all__ = [
    "CAMERA_FIELDS",
    "PARAMS_OF",
    "camera_from_config",
    "gains_from_config",
    "params_for_rows",
    "params_from_config",
    "settings_from_config",
]

# Where each per-rollout config value goes: config field -> RolloutParams field
# ("camera": rebuilt from the camera fields; "gains.NAME": a gain).
PARAMS_OF: dict[str, str] = {
    "cases.start": "start",
    "camera.eye": "camera",
    "camera.target": "camera",
    "camera.focal_px": "camera",
    "camera.cx": "camera",
    "camera.cy": "camera",
    "camera.k1": "camera",
    "camera.k2": "camera",
    "camera.noise_px": "noise_px",
    "camera.marker_noise_px": "marker_noise_px",
    "camera.dropout": "dropout",
    "camera.outlier_prob": "outlier_prob",
    "camera.outlier_px": "outlier_px",
    "object.mu_c": "mu_c",
    "object.mu_f": "mu_f",
    "object.mass": "mass",
    "object.size": "box",
    "gains.k_rho": "gains.k_rho",
    "gains.k_alpha": "gains.k_alpha",
    "gains.k_phi": "gains.k_phi",
    "gains.k_omega": "gains.k_omega",
    "robots.max_speed": "max_speed",
    "robots.max_turn_rate": "max_turn",
}

# The camera fields look_at takes as arrays (width and height shape the program).
CAMERA_FIELDS = ("eye", "target", "up", "focal_px", "cx", "cy", "skew", "k1", "k2")


def settings_from_config(cfg: Config, record: bool = True) -> LoopSettings:
    """The static LoopSettings of cfg.

    Args:
        cfg: the config.
        record: record trajectories at ``run.record_hz`` (False: summary only).

    Returns:
        LoopSettings (times converted to frames, degrees to radians).
    """
    run = cfg.run
    camera_dt = 1.0 / run.camera_hz
    return LoopSettings(
        backend=run.backend,
        n_frames=round(run.horizon_s * run.camera_hz),
        substeps=round(run.plant_hz / run.camera_hz),
        dt=1.0 / run.plant_hz,
        record_every=round(run.camera_hz / run.record_hz) if record else 0,
        mode=RectifierMode.parse(cfg.rectifier.mode),
        calibration_views=cfg.rectifier.calibration_views,
        feature_kind=cfg.object.features,
        choose_direction=cfg.control.choose_direction,
        friction_cones=cfg.control.friction_cones,
        strict_angular_speed=cfg.control.strict_angular_speed,
        cone_safety_deg=cfg.control.cone_safety_deg,
        max_curvature=cfg.control.max_curvature,
        direction_set=cfg.control.direction_set,
        feedforward_rate=cfg.control.feedforward_rate,
        contact_speeds=cfg.control.contact_speeds,
        reference_point=cfg.control.reference_point,
        ideal_pivot=cfg.control.ideal_pivot,
        feedforward=cfg.gains.feedforward,
        frame_gate=cfg.rectifier.frame_gate,
        hold_gate=cfg.rectifier.hold_gate,
        rho_frac=cfg.convergence.rho_frac,
        phi_tol=math.radians(cfg.convergence.phi_deg),
        degenerate_grace=round(cfg.convergence.degenerate_grace_s / camera_dt),
        pull_grace=round(cfg.convergence.contact_loss_s / camera_dt),
        offset_fraction=cfg.robots.offset_fraction,
        robot_radius=cfg.robots.radius,
        marker_height=cfg.robots.marker_height,
        marker_spacing=cfg.robots.marker_spacing,
        dtype=run.dtype,
        vision_kernels=run.vision_kernels,
        frame_kernel=run.frame_kernel,
        direction_search=run.direction_search,
        mjx_speed_cap=cfg.robots.mjx_max_speed,
        stop_rule=cfg.convergence.stop,
        stop_rho=cfg.convergence.stop_rho,
        stop_phi=math.radians(cfg.convergence.stop_phi_deg),
        stop_frames=max(1, round(cfg.convergence.stop_hold_s / camera_dt)),
        stop_rho_min=cfg.convergence.stop_rho_min,
        pos_tol=cfg.convergence.pos_tol_m,
        ori_tol=math.radians(cfg.convergence.ori_tol_deg),
        endgame=cfg.convergence.endgame_m,
        contact_semantics=cfg.control.contact_semantics,
        max_gap=cfg.convergence.max_gap_m,
        max_gap_frames=round(cfg.convergence.max_gap_s / camera_dt),
        mjx_support=cfg.object.support,
        mjx_support_grid=cfg.object.support_grid,
        feature_count=cfg.object.feature_count,
        polygon=centred_polygon(cfg.object.polygon) if cfg.object.polygon else (),
        polygon_height=float(cfg.object.size[2]) if cfg.object.polygon else 0.0,
        vision_filter=VisionFilter(cfg.vision.filter),
        filter_sigma_px=cfg.vision.filter_sigma_px,
        filter_process=cfg.vision.filter_process,
        homography=HomographyMethod(cfg.vision.homography),
        robust_loss=cfg.vision.loss,
        inlier_px=cfg.vision.inlier_px,
        hypotheses=cfg.vision.hypotheses,
        still_frames=cfg.vision.still_frames,
        endgame_law=Endgame(cfg.control.endgame),
        endgame_rho=cfg.control.endgame_rho,
        pushing_points=PushingRule(cfg.control.pushing_points),
        min_offset=cfg.control.min_offset,
        min_margin=cfg.control.min_margin,
        margin_stance=MarginStance(cfg.control.margin_stance),
    )


def camera_from_config(cfg: Config, dtype: Any = jnp.float32, **values: Any) -> Camera:
    """The simulator's Camera of cfg.

    Args:
        cfg: the config.
        dtype: array dtype of the camera's inputs; None passes the config's
            Python numbers as they are.
        **values: camera fields (``eye``, ``focal_px``, ...) that replace the
            config's, e.g. traced values or a sweep's columns.

    Returns:
        The Camera of ``look_at``.
    """
    c = cfg.camera
    v = {name: values.get(name, getattr(c, name)) for name in CAMERA_FIELDS}
    a = (lambda x: x) if dtype is None else (lambda x: jnp.asarray(x, dtype))
    opt = lambda x: None if x is None else a(x)
    return look_at(
        a(v["eye"]),
        a(v["target"]),
        a(v["up"]),
        focal_px=a(v["focal_px"]),
        width=c.width,
        height=c.height,
        cx=opt(v["cx"]),
        cy=opt(v["cy"]),
        skew=a(v["skew"]),
        k1=a(v["k1"]),
        k2=a(v["k2"]),
    )


def gains_from_config(cfg: Config, dtype: Any = jnp.float32) -> Gains:
    """The control gains of cfg (arrays of dtype; None: Python floats)."""
    g = cfg.gains
    vals = (g.k_rho, g.k_alpha, g.k_phi, g.k_omega)
    return Gains(*(vals if dtype is None else (jnp.asarray(x, dtype) for x in vals)))


def _dtype(cfg: Config) -> Any:
    return jnp.float32 if cfg.run.dtype == "float32" else jnp.float64


def params_from_config(cfg: Config) -> RolloutParams:
    """RolloutParams for every case, stacked along axis 0; one noise key per case from run.seed.

    Built on the host's CPU device (a few dozen eager operations, each of which would be a kernel compile on a
    GPU, at every run: compiles that short are not kept by the compile cache), then put on the default device.
    """
    with on_host():
        p = _params_on_host(cfg)
    return jax.device_put(p)


def _params_on_host(cfg: Config) -> RolloutParams:
    dtype = _dtype(cfg)
    n = len(cfg.cases)

    def stack(x: Any) -> jax.Array:
        x = jnp.asarray(x, dtype)
        return jnp.broadcast_to(x, (n, *x.shape))

    starts = np.array([[c.start[0], c.start[1], math.radians(c.start[2])] for c in cfg.cases])
    fields: dict[str, Any] = {}
    for key, target in PARAMS_OF.items():
        section, name = key.split(".")
        if section == "cases" or target == "camera" or target.startswith("gains."):
            continue
        value = getattr(getattr(cfg, section), name)
        # A detector without faults is the paper's camera: no fault leaves in the program (a sweep over them sets them).
        faultless = target in ("dropout", "outlier_prob", "outlier_px") and cfg.camera.dropout == cfg.camera.outlier_prob == 0
        fields[target] = None if value is None or faultless else stack(value)
    return RolloutParams(
        start=jnp.asarray(starts, dtype),
        camera=jax.tree.map(stack, camera_from_config(cfg, dtype)),
        gains=jax.tree.map(stack, gains_from_config(cfg, dtype)),
        key=jax.random.split(jax.random.PRNGKey(cfg.run.seed), n),
        **fields,
    )


def params_for_rows(cfg: Config, base: RolloutParams, keys, values, case_idx, rows) -> RolloutParams:
    """RolloutParams for the given rows (numpy rows of the design), the swept keys applied.

    Args:
        cfg: the config of the sweep.
        base: ``params_from_config(cfg)`` (one entry per case).
        keys: the design's axis keys (``"object.mu_c"``, ``"start.theta_deg"``, ...).
        values: (N, len(keys)) the design's values.
        case_idx: (N,) the case of each design row.
        rows: the design rows to build.

    Returns:
        RolloutParams with one entry per row; noise keys ``fold_in(PRNGKey(run.seed), row)``.

    Raises:
        ConfigError: a row's value breaks its field's bounds (a ``normal`` draw
            far in its tail; ``config.axes.check_drawn``), before any rollout.

    Built on the host's CPU device, as ``params_from_config``: on a GPU each of its dozen eager operations
    would be a kernel compile in every run's first chunk.  The arrays are not committed to the CPU.
    """
    check_drawn(keys, np.asarray(values)[rows], rows, SWEEP_FIELDS, SECTIONS)
    with on_host():
        return _rows_on_host(cfg, base, keys, values, case_idx, rows)


def _rows_on_host(cfg: Config, base: RolloutParams, keys, values, case_idx, rows) -> RolloutParams:
    dtype = base.start.dtype
    p = jax.tree.map(lambda x: x[case_idx[rows]], base)
    n = len(rows)
    changes: dict[str, Any] = {}
    camera: dict[str, Any] = {}
    for j, key in enumerate(keys):
        col = jnp.asarray(values[rows, j], dtype)
        field, comp = SWEEP_FIELDS[key]
        if key.endswith("_deg"):
            col = jnp.deg2rad(col)  # the loop takes radians
        target = PARAMS_OF[field]
        name = field.split(".")[1]
        if target == "camera":
            camera.setdefault(name, {})[comp] = col
        elif comp is not None:
            changes[target] = changes.get(target, getattr(p, target)).at[:, comp].set(col)
        elif target.startswith("gains."):
            changes["gains"] = changes.get("gains", p.gains)._replace(**{target.split(".")[1]: col})
        else:
            changes[target] = col
    if camera:
        changes["camera"] = _swept_cameras(cfg, camera, n, dtype)
    key0 = jax.random.PRNGKey(cfg.run.seed)
    changes["key"] = jax.vmap(lambda r: jax.random.fold_in(key0, r))(jnp.asarray(rows, jnp.uint32))
    return p._replace(**changes)


def _swept_cameras(cfg: Config, swept: dict[str, dict[int | None, Any]], n: int, dtype: Any) -> Camera:
    """One camera per row: every sweepable camera field as a column (the config's value where not swept)."""
    c = cfg.camera
    resolved = {"cx": c.cx_px, "cy": c.cy_px}
    cols = {}
    for key, target in PARAMS_OF.items():
        name = key.split(".")[1]
        if target != "camera":
            continue
        default = resolved.get(name, getattr(c, name))
        got = swept.get(name, {})
        if isinstance(default, tuple):
            cols[name] = jnp.stack([got.get(i, jnp.full((n,), d, dtype)) for i, d in enumerate(default)], 1)
        else:
            cols[name] = got.get(None, jnp.full((n,), default, dtype))
    return jax.vmap(lambda kw: camera_from_config(cfg, dtype, **kw))(cols)
