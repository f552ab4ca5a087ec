"""Differentiable pinhole camera with radial distortion (simulator side).

Camera frame: x right, y down, z forward along the optical axis. A world point
``X`` maps to ``x_cam = R @ X + t``; with normalised coordinates
``(x', y') = (x/z, y/z) * (1 + k1 r^2 + k2 r^4)``, ``r^2 = (x/z)^2 + (y/z)^2``,
pixels are ``u = fx x' + skew y' + cx`` and ``v = fy y' + cy``. The image spans
``[0, width] x [0, height]`` pixels.

Everything acts on a single camera; batch with ``jax.vmap``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "PARALLEL_TOL",
    "Camera",
    "add_pixel_noise",
    "camera_center",
    "corrupt_features",
    "focal_from_fov",
    "look_at",
    "plane_homography",
    "project",
]

# TF32 matmuls on GPUs lose about half a pixel at typical focal lengths.
_HIGHEST = jax.lax.Precision.HIGHEST

# A point is in front of the camera when z > NEAR_REL * |x_cam|, i.e. its ray
# leaves the principal plane at more than ~1e-6 rad. This bounds |x/z| by 1e6,
# so projections of accepted points stay finite even in float32.
NEAR_REL = 1e-6

# look_at treats `up` as parallel to the viewing direction when the sine of the
# angle between them is at most this.
PARALLEL_TOL = 1e-6


class Camera(NamedTuple):
    """Pinhole camera parameters; a pytree whose leaves are all numeric.

    Attributes:
        fx, fy: focal lengths [px].
        cx, cy: principal point [px].
        skew: skew coefficient [px] (multiplies y/z in u).
        R: (3, 3) world-to-camera rotation.
        t: (3,) world-to-camera translation [m]; ``x_cam = R @ x_world + t``.
        k1, k2: radial distortion coefficients (dimensionless).
        width, height: image size [px], stored as floats so cameras of
            different sizes can be stacked.

    Python-float defaults are not batchable leaves; build cameras with
    ``look_at`` (which returns arrays) before stacking or vmapping over them.
    """

    fx: jax.Array
    fy: jax.Array
    cx: jax.Array
    cy: jax.Array
    skew: jax.Array
    R: jax.Array
    t: jax.Array
    k1: jax.Array | float = 0.0
    k2: jax.Array | float = 0.0
    width: jax.Array | float = 640.0
    height: jax.Array | float = 480.0


def focal_from_fov(fov_deg, width):
    """Focal length giving a horizontal field of view.

    Args:
        fov_deg: horizontal field of view [deg], in (0, 180).
        width: image width [px].

    Returns:
        Focal length [px], ``(width / 2) / tan(fov / 2)``.
    """
    return (width / 2) / jnp.tan(jnp.deg2rad(fov_deg) / 2)


def _concrete(x):
    """float64 numpy copy of x, or None when x is traced."""
    try:
        return np.asarray(x, dtype=np.float64)
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        return None


def _check_concrete_geometry(eye, target, up):
    eye_c, target_c, up_c = _concrete(eye), _concrete(target), _concrete(up)
    if eye_c is None or target_c is None or up_c is None:
        return
    for name, v in (("eye", eye_c), ("target", target_c), ("up", up_c)):
        if not np.isfinite(v).all():
            raise ValueError(f"look_at: {name} must be finite, got {v}")
    f = target_c - eye_c
    f_norm = np.linalg.norm(f)
    if not f_norm > 0:
        raise ValueError(f"look_at: eye and target coincide (eye={eye_c}, target={target_c})")
    up_norm = np.linalg.norm(up_c)
    if not up_norm > 0:
        raise ValueError("look_at: up must be a non-zero vector")
    sin = np.linalg.norm(np.cross(f / f_norm, up_c / up_norm))
    if sin <= PARALLEL_TOL:
        raise ValueError(
            f"look_at: up={up_c} is parallel to the viewing direction {f / f_norm}; "
            "pass an up vector that is not parallel to target - eye "
            "(for a camera looking straight down, e.g. up=(0, 1, 0))"
        )


def _check_concrete_intrinsics(**values):
    """ValueError for a concrete focal length, field of view or image size out of range (traced: skipped)."""
    rules = {"focal_px": (0, None), "fy": (0, None), "fov_deg": (0, 180), "width": (0, None), "height": (0, None)}
    for name, v in values.items():
        c = None if v is None else _concrete(v)
        if c is None:
            continue
        lo, hi = rules[name]
        if not (np.isfinite(c).all() and (c > lo).all() and (hi is None or (c < hi).all())):
            rule = f"> {lo}" if hi is None else f"in ({lo}, {hi})"
            raise ValueError(f"look_at: {name} must be a finite number {rule}, got {c}")
    return None


@jax.jit
def _look_at_pose(eye, target, up):
    """``look_at``'s R and t: one compiled call (op by op, a camera built outside a trace compiled two dozen
    small programs: a second of every command's start on a CPU)."""
    dtype = eye.dtype
    f = target - eye
    f = f / jnp.linalg.norm(f)
    # Select a safe up before any normalisation so that neither the value nor
    # the gradient of the unused branch can be NaN.
    degenerate = jnp.linalg.norm(jnp.cross(f, up)) <= PARALLEL_TOL * jnp.linalg.norm(up)
    alt_up = jnp.where(
        jnp.abs(f[1]) < 0.5,
        jnp.array([0.0, 1.0, 0.0], dtype),
        jnp.array([0.0, 0.0, 1.0], dtype),
    )
    up = jnp.where(degenerate, alt_up, up)
    right = jnp.cross(f, up)
    right = right / jnp.linalg.norm(right)
    down = jnp.cross(f, right)
    R = jnp.stack([right, down, f])
    t = -jnp.matmul(R, eye, precision=_HIGHEST)
    return R, t


def look_at(
    eye,
    target,
    up=(0.0, 0.0, 1.0),
    *,
    focal_px=None,
    fov_deg=None,
    width=640,
    height=480,
    cx=None,
    cy=None,
    skew=0.0,
    k1=0.0,
    k2=0.0,
    fy=None,
) -> Camera:
    """Camera at ``eye`` looking at ``target``, image "up" towards ``up``.

    Rows of R are [right, down, forward] with forward = normalize(target - eye),
    right = normalize(forward x up), down = forward x right. Differentiable
    with respect to eye, target, focal_px / fov_deg and the other intrinsics;
    jit-able.

    If ``up`` is parallel to the viewing direction: with concrete eye, target
    and up a ValueError is raised; with traced inputs ``up`` is replaced by
    world +y (world +z if the view is near the y axis), so e.g. a camera
    looking straight down with up=(0, 0, 1) behaves as with up=(0, 1, 0):
    image u along world +x, image v along world -y. eye == target is an
    error (ValueError when concrete; NaN camera when traced). Concrete
    inputs are checked as the config checks them (finite eye, target and
    up; focal_px, fy, width, height > 0; fov_deg in (0, 180)); traced
    inputs (inside jit / vmap) are not, so sweeps stay traceable.

    Args:
        eye: (3,) camera centre in world coordinates [m].
        target: (3,) point on the optical axis [m].
        up: (3,) world direction that should appear up in the image.
        focal_px: focal length fx [px]. Exactly one of focal_px, fov_deg.
        fov_deg: horizontal field of view [deg].
        width, height: image size [px].
        cx, cy: principal point [px]; default the image centre.
        skew: skew [px].
        k1, k2: radial distortion coefficients.
        fy: vertical focal length [px]; defaults to fx.

    Returns:
        A Camera whose leaves are all arrays of the promoted input dtype.
    """
    if (focal_px is None) == (fov_deg is None):
        raise ValueError("look_at: give exactly one of focal_px or fov_deg")

    eye = jnp.asarray(eye)
    target = jnp.asarray(target)
    focal_in = focal_px if focal_px is not None else fov_deg
    dtype = jnp.result_type(eye, target, focal_in, 1.0)
    eye = eye.astype(dtype)
    target = target.astype(dtype)
    up = jnp.asarray(up, dtype)
    if eye.shape != (3,) or target.shape != (3,) or up.shape != (3,):
        raise ValueError(f"look_at: eye, target and up must have shape (3,), got {eye.shape}, {target.shape}, {up.shape}")
    _check_concrete_geometry(eye, target, up)
    _check_concrete_intrinsics(focal_px=focal_px, fov_deg=fov_deg, fy=fy, width=width, height=height)
    width = jnp.asarray(width, dtype)
    height = jnp.asarray(height, dtype)

    R, t = _look_at_pose(eye, target, up)
    if focal_px is not None:
        fx = jnp.asarray(focal_px, dtype)
    else:
        fx = jnp.asarray(focal_from_fov(jnp.asarray(fov_deg, dtype), width), dtype)
    fy = fx if fy is None else jnp.asarray(fy, dtype)
    cx = width / 2 if cx is None else jnp.asarray(cx, dtype)
    cy = height / 2 if cy is None else jnp.asarray(cy, dtype)
    return Camera(
        fx=fx,
        fy=fy,
        cx=cx,
        cy=cy,
        skew=jnp.asarray(skew, dtype),
        R=R,
        t=t,
        k1=jnp.asarray(k1, dtype),
        k2=jnp.asarray(k2, dtype),
        width=width,
        height=height,
    )


def _distortion_monotone(r2, k1, k2):
    """Whether r -> r (1 + k1 r^2 + k2 r^4) is increasing on [0, r].

    Beyond its first stationary point the distortion polynomial folds points
    from outside the field of view back into the image; those are not seen.
    d/dr = g(s) = 1 + 3 k1 s + 5 k2 s^2 with s = r^2 and g(0) = 1, so we need
    min over [0, s] of g > 0: at the vertex when g is convex, else at s.
    """
    convex = k2 > 0
    vertex = -3 * k1 / (10 * jnp.where(convex, k2, 1))
    s_min = jnp.where(convex, jnp.clip(vertex, 0, r2), r2)
    return 1 + 3 * k1 * s_min + 5 * k2 * s_min**2 > 0


def project(camera: Camera, points_world):
    """Project world points to pixels.

    Points count as in front when z_cam > NEAR_REL * |x_cam| (NEAR_REL = 1e-6).
    Points not in front get visible=False and finite, meaningless pixels
    (z is replaced by 1 before dividing, so values and gradients stay finite).
    NaN inputs give NaN pixels and visible=False.

    Args:
        camera: a single (unbatched) Camera.
        points_world: (..., 3) world points [m].

    Returns:
        pixels: (..., 2) pixel coordinates (u, v) [px].
        visible: (...,) bool; in front of the camera, inside
            [0, width] x [0, height], finite, and not folded back by the
            distortion polynomial.
    """
    points_world = jnp.asarray(points_world)
    if points_world.ndim < 1 or points_world.shape[-1] != 3:
        raise ValueError(f"project: points_world must have shape (..., 3), got {points_world.shape}")
    if not jnp.issubdtype(points_world.dtype, jnp.floating):
        points_world = points_world.astype(jnp.result_type(points_world, 1.0))

    x_cam = jnp.matmul(points_world, jnp.swapaxes(camera.R, -1, -2), precision=_HIGHEST)
    x_cam = x_cam + camera.t
    x, y, z = x_cam[..., 0], x_cam[..., 1], x_cam[..., 2]

    xc = jax.lax.stop_gradient(x_cam)
    in_front = xc[..., 2] > NEAR_REL * jnp.linalg.norm(xc, axis=-1)
    z_safe = jnp.where(in_front, z, 1)

    xn = x / z_safe
    yn = y / z_safe
    r2 = xn**2 + yn**2
    radial = 1 + camera.k1 * r2 + camera.k2 * r2**2
    xd = xn * radial
    yd = yn * radial
    u = camera.fx * xd + camera.skew * yd + camera.cx
    v = camera.fy * yd + camera.cy
    pixels = jnp.stack([u, v], axis=-1)

    uc, vc = jax.lax.stop_gradient(u), jax.lax.stop_gradient(v)
    visible = (
        in_front
        & jnp.all(jnp.isfinite(xc), axis=-1)
        & (uc >= 0)
        & (uc <= camera.width)
        & (vc >= 0)
        & (vc <= camera.height)
        & _distortion_monotone(
            jax.lax.stop_gradient(r2),
            jax.lax.stop_gradient(camera.k1),
            jax.lax.stop_gradient(camera.k2),
        )
    )
    return pixels, visible


def add_pixel_noise(key, pixels, sigma_px):
    """Add i.i.d. Gaussian noise to pixel coordinates.

    Args:
        key: a jax.random key.
        pixels: (..., 2) (or any shape) floating pixel coordinates [px].
        sigma_px: noise standard deviation [px]; may be traced.

    Returns:
        ``pixels + sigma_px * N(0, 1)``, same shape and dtype as pixels.
    """
    pixels = jnp.asarray(pixels)
    if not jnp.issubdtype(pixels.dtype, jnp.floating):
        raise TypeError(f"add_pixel_noise: pixels must be floating, got {pixels.dtype}")
    noise = jax.random.normal(key, pixels.shape, dtype=pixels.dtype)
    return (pixels + jnp.asarray(sigma_px).astype(pixels.dtype) * noise).astype(pixels.dtype)


def corrupt_features(key, pixels, visible, dropout, outlier_prob, outlier_px):
    """The simulated detector's failures: dropped features and false matches.

    Each feature independently is dropped with probability ``dropout`` (the
    detector reports nothing: weight 0, the pixel returned unchanged, so still
    finite), else displaced with probability ``outlier_prob`` by an offset
    uniform in the disc of radius ``outlier_px`` (a false match, weight 1).
    So a feature is an outlier with probability (1 - dropout) * outlier_prob.

    The draws depend on ``key`` and the shapes alone: pass a key split off
    for this purpose, and no other random stream changes.  With
    ``dropout = outlier_prob = 0`` the pixels come back bit-identical and the
    weights are ``visible.astype(pixels.dtype)``.

    Args:
        key: a jax.random key, used only here.
        pixels: (..., 2) floating pixel coordinates [px] (noise already added).
        visible: (...,) bool, from ``project``.
        dropout: probability of dropping a feature; may be traced.
        outlier_prob: probability that a kept feature is a false match; may be traced.
        outlier_px: radius of the false matches' offsets [px]; may be traced.

    Returns:
        (pixels, weights): same shape and dtype as pixels; weights (...,) of
        pixels' dtype, 1 for a reported feature, 0 for a dropped or invisible one.
    """
    pixels = jnp.asarray(pixels)
    if not jnp.issubdtype(pixels.dtype, jnp.floating):
        raise TypeError(f"corrupt_features: pixels must be floating, got {pixels.dtype}")
    if pixels.ndim < 1 or pixels.shape[-1] != 2:
        raise ValueError(f"corrupt_features: pixels must have shape (..., 2), got {pixels.shape}")
    visible = jnp.asarray(visible)
    if visible.shape != pixels.shape[:-1]:
        raise ValueError(f"corrupt_features: visible must have shape {pixels.shape[:-1]}, got {visible.shape}")
    dtype = pixels.dtype
    shape = pixels.shape[:-1]
    k_drop, k_out, k_rad, k_ang = jax.random.split(key, 4)
    # uniform draws in [0, 1): u < 0 never holds, so zero probabilities change nothing
    dropped = jax.random.uniform(k_drop, shape, dtype) < jnp.asarray(dropout, dtype)
    outlier = ~dropped & (jax.random.uniform(k_out, shape, dtype) < jnp.asarray(outlier_prob, dtype))
    radius = jnp.asarray(outlier_px, dtype) * jnp.sqrt(jax.random.uniform(k_rad, shape, dtype))  # uniform in the disc
    angle = (2 * np.pi) * jax.random.uniform(k_ang, shape, dtype)
    offset = jnp.stack([radius * jnp.cos(angle), radius * jnp.sin(angle)], axis=-1)
    out = jnp.where(outlier[..., None], pixels + offset, pixels)
    weights = (visible.astype(bool) & ~dropped).astype(dtype)
    return out, weights


def camera_center(camera: Camera):
    """Camera centre in world coordinates, ``-R^T t`` [m], shape (3,)."""
    return -jnp.matmul(camera.t, camera.R, precision=_HIGHEST)


def _intrinsic_matrix(camera: Camera):
    """(3, 3) K = [[fx, skew, cx], [0, fy, cy], [0, 0, 1]]."""
    fx, fy, cx, cy, skew = jnp.asarray([camera.fx, camera.fy, camera.cx, camera.cy, camera.skew])
    zero, one = jnp.zeros_like(fx), jnp.ones_like(fx)
    return jnp.stack(
        [
            jnp.stack([fx, skew, cx]),
            jnp.stack([zero, fy, cy]),
            jnp.stack([zero, zero, one]),
        ]
    )


def plane_homography(camera: Camera, z=0.0):
    """Homography from the horizontal plane ``z = const`` to the image.

    Distortion is ignored.

    Args:
        camera: a single Camera.
        z: height of the plane [m].

    Returns:
        (3, 3) H with ``H @ (x, y, 1) ~ (u, v, 1)`` (homogeneous), equal to
        ``K [r1 r2 (z r3 + t)]`` with r_i the columns of R.
    """
    R = camera.R
    third = z * R[:, 2] + camera.t
    Rt = jnp.stack([R[:, 0], R[:, 1], third], axis=1)
    return jnp.matmul(_intrinsic_matrix(camera), Rt, precision=_HIGHEST)
