"""The check that needs the simulator: does the camera see the object wherever the experiment puts it?"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import TYPE_CHECKING, cast

import jax
import numpy as np

from ...geometry import box_corners, centred_polygon
from ...runtime import on_host
from .errors import ConfigError, Invalid, g

if TYPE_CHECKING:
    from .schema import Config

__all__ = ["VISIBILITY_KEYS", "check_camera_sees", "top_face_points"]

# Keys whose values decide what the camera sees.
VISIBILITY_KEYS = ("camera", "object.size", "object.polygon", "object.features", "cases")


def top_face_points(size, features: str, pose, polygon=()) -> np.ndarray:
    """World points (n, 3) of the object's top face at pose (x, y, theta_deg): corners, then edge midpoints.

    Args:
        size: (width, depth, height) of the box (m); with ``polygon``, its height alone.
        features: ``"corners"`` or ``"corners+midpoints"`` (object.features).
        pose: (x m, y m, theta deg) of the object.
        polygon: the prism's top face (object.polygon, any frame: it is centred at its area centroid here);
            () for the box.
    """
    if len(polygon):
        body = np.asarray(centred_polygon(polygon), np.float64)
    else:
        body = np.asarray(box_corners(np.asarray(size, np.float64)), np.float64)
    if features == "corners+midpoints":
        body = np.concatenate([body, (body + np.roll(body, -1, axis=0)) / 2])
    th = math.radians(pose[2])
    c, s = math.cos(th), math.sin(th)
    xy = body @ np.array([[c, s], [-s, c]]) + np.array([pose[0], pose[1]])
    return np.concatenate([xy, np.full((len(body), 1), float(size[2]))], axis=1)


def check_camera_sees(cfg: Config, *, file: str = "<config>") -> None:
    """Raise ConfigError(key="camera") unless the camera sees the object's whole top face
    at the target pose (0, 0, 0) and at every case's start pose.

    The features checked are the top-face corners (and edge midpoints when
    object.features = "corners+midpoints"), projected with the simulator's
    camera (``pushvs_jax.sim.camera``): a point counts as seen when it is in
    front of the camera and inside the image. Swept camera and object keys
    (``[sweep.axes]``, ``[sweep.full.axes]``) are checked at their probes
    (every grid value, a uniform's ends; ``config.axes``) for being a camera at
    all (eye != target, up not along the axis; the error's key then names the
    axis and the value), not for seeing every start: where a swept placement
    cannot see the object is what a camera map measures, and such a rollout ends
    with ``out_of_view``, the set-up's failure, never the controller's.
    """
    from .axes import check_scene
    from .schema import SWEEP_FIELDS, CameraConfig

    with on_host():  # about 100 eager operations: on a GPU each would be a kernel compile
        reason = _unseen(cfg, cfg.camera, cfg.object)
        if reason:
            raise ConfigError(file, "camera", reason, ("camera.eye", "camera.target", "camera.focal_px", "cases"))

        def scene(c: Config, sections: dict) -> None:
            why = _not_a_camera(CameraConfig(**sections["camera"]))
            if why:
                raise ConfigError(file, "camera", why)

        full = dict(cfg.sweep.full).get("axes", ())
        for prefix, axes in (("sweep.axes", cfg.sweep.axes), ("sweep.full.axes", full)):
            try:
                check_scene(cfg, axes, SWEEP_FIELDS, prefix, scene)
            except Invalid as e:
                raise ConfigError(file, e.key, e.reason, ("camera",)) from None


def _not_a_camera(camera) -> str | None:
    """Why ``camera`` (a CameraConfig) is no camera (eye == target, up along the axis, ...), or None."""
    from ..build import camera_from_config

    try:
        camera_from_config(cast("Config", SimpleNamespace(camera=camera)), dtype=None)  # it reads cfg.camera alone
    except ValueError as e:
        return str(e)
    return None


def _unseen(cfg: Config, camera, obj) -> str | None:
    """Why the camera does not see the object's top face at every pose of cfg, or None."""
    from ...sim.camera import project
    from ..build import camera_from_config

    try:
        cam = camera_from_config(cast("Config", SimpleNamespace(camera=camera)), dtype=None)  # it reads cfg.camera alone
    except ValueError as e:
        return str(e)
    poses = [("the target pose", (0.0, 0.0, 0.0))] + [(f"cases[{i}].start", k.start) for i, k in enumerate(cfg.cases)]
    pts = np.array([top_face_points(obj.size, obj.features, p, obj.polygon) for _, p in poses], dtype=np.float64)
    _, visible = jax.jit(project)(cam, pts)  # one compiled call: op by op, about 30 small programs
    visible = np.asarray(visible)
    R, t = np.asarray(cam.R, np.float64), np.asarray(cam.t, np.float64)
    z = pts @ R[2] + t[2]
    what = "corners" if obj.features == "corners" else "top-face points"
    problems = []
    for (label, pose), vis, zz in zip(poses, visible, z, strict=True):
        n_out = int((~vis).sum())
        if n_out == 0:
            continue
        n_behind = int((zz <= 0).sum())
        pose_s = "[" + ", ".join(g(v) for v in pose) + "]"
        where = f"the object at {label}" + (f" = {pose_s}" if label.startswith("cases") else f" {pose_s}")
        detail = f"{n_out} of {len(vis)} {what} outside the image" + (
            f", {n_behind} of them behind the camera" if n_behind else ""
        )
        problems.append(f"{where} is not fully in view ({detail})")
    if not problems:
        return None
    return "; ".join(problems) + " (move camera.eye / camera.target or lower camera.focal_px)"
