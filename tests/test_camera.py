"""Tests for pushvs_jax.sim.camera."""

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pushvs_jax.sim.camera import (
    Camera,
    add_pixel_noise,
    camera_center,
    focal_from_fov,
    look_at,
    plane_homography,
    project,
)

# Eager dispatch compiles every primitive for each new shape; jitting keeps
# the file fast. A few tests call project eagerly on purpose.
project_j = jax.jit(project)

LEAVES = ("fx", "fy", "cx", "cy", "skew", "R", "t", "k1", "k2")


@pytest.fixture
def x64():
    # Scoped so the rest of the test session keeps JAX's default dtypes.
    with jax.enable_x64(True):
        yield


def np_project(cam, X):
    """Reference projection written out in numpy float64."""
    R = np.asarray(cam.R, np.float64)
    t = np.asarray(cam.t, np.float64)
    xc = np.asarray(X, np.float64) @ R.T + t
    xn, yn = xc[..., 0] / xc[..., 2], xc[..., 1] / xc[..., 2]
    r2 = xn**2 + yn**2
    radial = 1 + float(cam.k1) * r2 + float(cam.k2) * r2**2
    xd, yd = xn * radial, yn * radial
    u = float(cam.fx) * xd + float(cam.skew) * yd + float(cam.cx)
    v = float(cam.fy) * yd + float(cam.cy)
    return np.stack([u, v], axis=-1)


def oblique_camera(**kw):
    args = dict(focal_px=600.0, cx=300.0, cy=250.0, fy=620.0)
    args.update(kw)
    return look_at(jnp.array([1.5, -2.0, 2.5]), jnp.array([0.1, 0.2, 0.0]), **args)


def points_near_origin(n=7, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-0.4, 0.4, size=(n, 3))


def tree_stack(trees):
    return jax.tree.map(lambda *xs: jnp.stack(xs), *trees)


# ---------------------------------------------------------------- projection


@pytest.mark.parametrize(
    "skew,k1,k2", [(0.0, 0.0, 0.0), (3.0, 0.0, 0.0), (0.0, -0.2, 0.05), (2.0, 0.1, -0.03)]
)
def test_project_matches_numpy(x64, skew, k1, k2):
    cam = oblique_camera(skew=skew, k1=k1, k2=k2)
    X = points_near_origin()
    px, vis = project(cam, jnp.asarray(X))
    assert px.shape == (7, 2) and vis.shape == (7,)
    assert px.dtype == jnp.float64
    np.testing.assert_allclose(px, np_project(cam, X), rtol=1e-12, atol=1e-9)
    assert bool(jnp.all(vis))


def test_project_float32_close_to_float64():
    # float32 explicitly: the test session runs with x64 enabled (tests/conftest.py).
    cam = jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), oblique_camera(skew=2.0, k1=-0.1, k2=0.02))
    X = points_near_origin()
    px, _ = project_j(cam, jnp.asarray(X, jnp.float32))
    assert px.dtype == jnp.float32
    # float32 accumulation over ~1e3 px coordinates: a few millipixels.
    np.testing.assert_allclose(px, np_project(cam, X), atol=5e-3)


@pytest.mark.parametrize("k1,k2", [(0.0, 0.0), (-0.15, 0.03)])
def test_project_matches_opencv(x64, k1, k2):
    cam = oblique_camera(k1=k1, k2=k2)
    X = points_near_origin(20, seed=3)
    rvec, _ = cv2.Rodrigues(np.asarray(cam.R))
    K = np.array([[float(cam.fx), 0, float(cam.cx)], [0, float(cam.fy), float(cam.cy)], [0, 0, 1]])
    ref, _ = cv2.projectPoints(X, rvec, np.asarray(cam.t), K, np.array([k1, k2, 0.0, 0.0]))
    px, _ = project_j(cam, jnp.asarray(X))
    np.testing.assert_allclose(px, ref[:, 0, :], rtol=1e-9, atol=1e-7)


def test_straight_down_orientation():
    h = 3.0
    # Eagerly this is ambiguous and raises; traced it falls back to up=+y.
    with pytest.raises(ValueError, match="parallel"):
        look_at((0.0, 0.0, h), (0.0, 0.0, 0.0), focal_px=500.0)
    cam = jax.jit(lambda eye: look_at(eye, jnp.zeros(3), focal_px=500.0))(jnp.array([0.0, 0.0, h]))
    assert all(bool(jnp.all(jnp.isfinite(leaf))) for leaf in cam)
    explicit = look_at((0.0, 0.0, h), (0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0), focal_px=500.0)
    np.testing.assert_allclose(cam.R, explicit.R, atol=1e-7)
    # A slightly tilted eager camera agrees with the fallback.
    tilted = look_at((0.0, -1e-3, h), (0.0, 0.0, 0.0), focal_px=500.0)
    np.testing.assert_allclose(tilted.R, cam.R, atol=1e-3)

    d = 0.2
    px, vis = project_j(cam, jnp.array([[0.0, 0.0, 0.0], [d, 0.0, 0.0], [0.0, -d, 0.0]]))
    assert bool(jnp.all(vis))
    np.testing.assert_allclose(px[0], [320.0, 240.0], atol=1e-4)
    # world +x -> image u increases, v unchanged
    assert px[1, 0] > px[0, 0] + 1.0
    np.testing.assert_allclose(px[1, 1], px[0, 1], atol=1e-4)
    # world -y -> image v increases, u unchanged
    assert px[2, 1] > px[0, 1] + 1.0
    np.testing.assert_allclose(px[2, 0], px[0, 0], atol=1e-4)
    np.testing.assert_allclose(px[1, 0] - px[0, 0], 500.0 * d / h, rtol=1e-5)


def test_optical_axis_hits_principal_point(x64):
    eye, target = np.array([1.5, -2.0, 2.5]), np.array([0.1, 0.2, 0.0])
    cam = look_at(eye, target, focal_px=700.0, cx=311.0, cy=222.0, skew=4.0, k1=0.3, k2=-0.1)
    pts = eye + np.array([0.5, 1.0, 7.0])[:, None] * (target - eye)
    px, vis = project_j(cam, pts)
    np.testing.assert_allclose(px, np.tile([311.0, 222.0], (3, 1)), atol=1e-9)
    assert bool(jnp.all(vis))


def test_look_at_frame(x64):
    eye = np.array([1.5, -2.0, 2.5])
    cam = oblique_camera()
    R = np.asarray(cam.R)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(camera_center(cam), eye, atol=1e-12)
    # image "up" (-down row) has a positive world-z component
    assert R[1, 2] < 0
    assert (float(cam.width), float(cam.height)) == (640.0, 480.0)


def test_look_at_defaults_and_fov(x64):
    cam = look_at((0.0, -3.0, 1.0), (0.0, 0.0, 0.0), fov_deg=90.0, width=800, height=600)
    assert float(cam.fx) == pytest.approx(400.0)
    assert float(cam.fy) == pytest.approx(400.0)
    assert (float(cam.cx), float(cam.cy)) == (400.0, 300.0)
    assert float(focal_from_fov(90.0, 800)) == pytest.approx(400.0)
    assert float(focal_from_fov(60.0, 640)) == pytest.approx(320.0 / np.tan(np.pi / 6))
    # The 45 deg rays to either side land on the left/right image borders.
    eye = np.array([0.0, -3.0, 1.0])
    fwd = -eye / np.linalg.norm(eye)
    right = np.asarray(cam.R)[0]
    px, _ = project_j(cam, np.stack([eye + fwd + right, eye + fwd - right]))
    np.testing.assert_allclose(px[:, 0], [800.0, 0.0], atol=1e-9)


def test_look_at_argument_errors():
    with pytest.raises(ValueError, match="focal_px.*fov_deg"):
        look_at((0.0, -3.0, 1.0), (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="focal_px.*fov_deg"):
        look_at((0.0, -3.0, 1.0), (0.0, 0.0, 0.0), focal_px=500.0, fov_deg=60.0)
    with pytest.raises(ValueError, match="coincide"):
        look_at((1.0, 1.0, 1.0), (1.0, 1.0, 1.0), focal_px=500.0)
    with pytest.raises(ValueError, match="parallel"):
        look_at(np.array([0.0, 0.0, -2.0]), np.zeros(3), focal_px=500.0)  # looking up
    with pytest.raises(ValueError, match="parallel"):
        look_at((0.0, 0.0, 1.0), (0.0, 3.0, 1.0), up=(0.0, -2.0, 0.0), focal_px=500.0)


def test_look_at_degenerate_traced_is_finite_with_finite_grads():
    def f(eye, up):
        cam = look_at(eye, jnp.zeros(3), up=up, focal_px=500.0)
        px, _ = project_j(cam, jnp.array([[0.1, 0.2, 0.0]]))
        return jnp.sum(px)

    vg = jax.jit(jax.value_and_grad(f, argnums=(0, 1)))
    for eye, up in [((0.0, 0.0, 2.0), (0.0, 0.0, 1.0)), ((0.0, 0.0, -2.0), (0.0, 0.0, 1.0)),
                    ((0.0, 2.0, 0.0), (0.0, 1.0, 0.0)), ((0.0, 0.0, 2.0), (0.0, 0.0, 0.0))]:
        val, grads = vg(jnp.array(eye), jnp.array(up))
        assert np.isfinite(float(val))
        assert all(bool(jnp.all(jnp.isfinite(g))) for g in grads)


# ---------------------------------------------------------------- visibility


def test_visibility_behind_outside_nan():
    cam = look_at((0.0, -3.0, 1.0), (0.0, 0.0, 0.0), focal_px=500.0)
    eye = np.array([0.0, -3.0, 1.0])
    fwd = -eye / np.linalg.norm(eye)
    pts = np.stack(
        [
            np.zeros(3),  # in view
            eye - 2.0 * fwd,  # behind, on the axis
            eye - 1.0 * fwd + np.array([0.3, 0.0, 0.1]),  # behind, off axis
            eye,  # at the centre
            eye + 1e-3 * np.cross(fwd, [0.0, 0.0, 1.0]),  # in the principal plane
            np.array([50.0, 0.0, 0.0]),  # in front, far outside the image
            np.array([np.nan, 0.0, 0.0]),
            np.array([0.0, np.inf, 0.0]),
        ]
    )
    px, vis = project(cam, jnp.asarray(pts, jnp.float32))
    assert vis.tolist() == [True, False, False, False, False, False, False, False]
    assert bool(jnp.all(jnp.isfinite(px[:6])))
    assert bool(jnp.isnan(px[6]).any())


def test_visibility_image_borders():
    cam = Camera(
        fx=jnp.array(128.0), fy=jnp.array(128.0), cx=jnp.array(64.0), cy=jnp.array(32.0),
        skew=jnp.array(0.0), R=jnp.eye(3), t=jnp.zeros(3), width=128.0, height=64.0,
    )
    # Exactly representable: x/z = +-0.5 -> u = 0 / 128; y/z = +-0.25 -> v = 0 / 64.
    pts = jnp.array([[-0.5, 0.0, 1.0], [0.5, 0.0, 1.0], [0.0, -0.25, 1.0], [0.0, 0.25, 1.0],
                     [-0.51, 0.0, 1.0], [0.51, 0.0, 1.0], [0.0, -0.26, 1.0], [0.0, 0.26, 1.0]])
    _, vis = project_j(cam, pts)
    assert vis.tolist() == [True] * 4 + [False] * 4


def test_visibility_distortion_fold():
    # With k1 = -0.3 the distortion folds at r^2 = 1/0.9: a point at x/z = 1.5
    # would land inside the image (u ~ 563) but lies outside the field of view.
    cam = Camera(
        fx=jnp.array(500.0), fy=jnp.array(500.0), cx=jnp.array(320.0), cy=jnp.array(240.0),
        skew=jnp.array(0.0), R=jnp.eye(3), t=jnp.zeros(3), k1=jnp.array(-0.3), k2=jnp.array(0.0),
    )
    px, vis = project_j(cam, jnp.array([[1.5, 0.0, 1.0], [0.3, 0.0, 1.0]]))
    assert 0 < float(px[0, 0]) < 640
    assert vis.tolist() == [False, True]
    # k2 > 0 with a dip: g(s) = 1 - 1.5 s + 0.5 s^2 is negative on (1, 2) only,
    # so a point at s = 4 passes a pointwise check but is still folded.
    cam2 = cam._replace(k1=jnp.array(-0.5), k2=jnp.array(0.1))
    _, vis2 = project_j(cam2, jnp.array([[2.0, 0.0, 1.0], [0.5, 0.0, 1.0]]))
    assert vis2.tolist() == [False, True]


def test_points_shape_validation():
    cam = oblique_camera()
    with pytest.raises(ValueError, match="points_world"):
        project(cam, jnp.zeros((4, 2)))
    with pytest.raises(ValueError, match="points_world"):
        project_j(cam, jnp.zeros(()))
    px, vis = project_j(cam, jnp.zeros(3))
    assert px.shape == (2,) and vis.shape == ()
    px, vis = project_j(cam, jnp.zeros((2, 5, 3)))
    assert px.shape == (2, 5, 2) and vis.shape == (2, 5)
    px, _ = project_j(cam, np.zeros((2, 3), dtype=np.int32))
    assert jnp.issubdtype(px.dtype, jnp.floating)


def test_dtypes_respected(x64):
    cam64 = oblique_camera()
    assert all(leaf.dtype == jnp.float64 for leaf in cam64)
    cam32 = look_at(jnp.array([1.5, -2.0, 2.5], jnp.float32), jnp.zeros(3, jnp.float32), focal_px=600.0)
    assert all(leaf.dtype == jnp.float32 for leaf in cam32)
    px, _ = project_j(cam32, jnp.zeros((3, 3), jnp.float32))
    assert px.dtype == jnp.float32
    assert plane_homography(cam32).dtype == jnp.float32
    assert camera_center(cam32).dtype == jnp.float32


# ---------------------------------------------------------------- transforms


def test_jit_matches_eager():
    cam = oblique_camera(skew=1.0, k1=0.05)
    X = jnp.asarray(points_near_origin(), jnp.float32)
    px, vis = project(cam, X)
    px_j, vis_j = jax.jit(project)(cam, X)
    np.testing.assert_allclose(px_j, px, rtol=1e-6)
    assert (vis_j == vis).all()
    cam_j = jax.jit(lambda e, t, f: look_at(e, t, focal_px=f, cx=300.0, cy=250.0, fy=620.0))(
        jnp.array([1.5, -2.0, 2.5]), jnp.array([0.1, 0.2, 0.0]), 600.0
    )
    for a, b in zip(cam_j, oblique_camera()):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-6)


def test_vmap_over_cameras_and_points():
    eyes = [(1.5, -2.0, 2.5), (0.0, -3.0, 1.0), (-1.0, 1.0, 4.0)]
    focals = [400.0, 800.0, 1200.0]
    sizes = [(640, 480), (1280, 720), (320, 240)]
    cams = [
        look_at(e, (0.0, 0.0, 0.0), focal_px=f, width=w, height=h, k1=0.01 * i)
        for i, (e, f, (w, h)) in enumerate(zip(eyes, focals, sizes))
    ]
    X = jnp.asarray(points_near_origin(), jnp.float32)
    stacked = tree_stack(cams)
    px_b, vis_b = jax.jit(jax.vmap(project, in_axes=(0, None)))(stacked, X)
    assert px_b.shape == (3, 7, 2)
    for i, cam in enumerate(cams):
        px, vis = project_j(cam, X)
        np.testing.assert_allclose(px_b[i], px, rtol=1e-6)
        assert (vis_b[i] == vis).all()

    # look_at itself vmapped gives the same cameras
    vlook = jax.jit(jax.vmap(lambda e, f: look_at(e, jnp.zeros(3), focal_px=f)))
    vcams = vlook(jnp.array(eyes), jnp.array(focals))
    np.testing.assert_allclose(vcams.R, stacked.R, atol=1e-6)
    np.testing.assert_allclose(vcams.t, stacked.t, atol=1e-5)

    # vmap over points equals the batched call
    px_p, vis_p = jax.jit(jax.vmap(project, in_axes=(None, 0)))(cams[0], X)
    px, vis = project_j(cams[0], X)
    np.testing.assert_allclose(px_p, px, rtol=1e-6)
    assert (vis_p == vis).all()

    # batched homographies and centres
    Hs = jax.jit(jax.vmap(plane_homography))(stacked)
    assert Hs.shape == (3, 3, 3)
    np.testing.assert_allclose(jax.jit(jax.vmap(camera_center))(stacked), np.array(eyes), atol=1e-5)


# ---------------------------------------------------------------- gradients


def central_diff(f, x, h_rel=1e-6):
    x = np.asarray(x, np.float64)
    g = np.zeros_like(x)
    for i in np.ndindex(x.shape):
        h = h_rel * max(1.0, abs(x[i]))
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        g[i] = (float(f(xp)) - float(f(xm))) / (2 * h)
    return g


def test_grad_wrt_every_camera_leaf(x64):
    cam = oblique_camera(skew=1.5, k1=-0.1, k2=0.02)
    X = jnp.asarray(points_near_origin(5, seed=1))
    W = jnp.asarray(np.random.default_rng(2).normal(size=(5, 2)))

    def loss(c):
        return jnp.sum(W * project_j(c, X)[0])

    grads = jax.jit(jax.grad(loss))(cam)
    loss_j = jax.jit(loss)
    for name in LEAVES:
        g = np.asarray(getattr(grads, name))
        assert np.all(np.isfinite(g)), name
        fd = central_diff(lambda v: loss_j(cam._replace(**{name: jnp.asarray(v)})), getattr(cam, name))
        np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-6, err_msg=name)
        assert np.any(g != 0), name


@pytest.mark.parametrize("use_fov", [False, True])
def test_grad_wrt_look_at_inputs(x64, use_fov):
    X = jnp.asarray(points_near_origin(5, seed=4))
    W = jnp.asarray(np.random.default_rng(5).normal(size=(5, 2)))

    def loss(eye, target, focal):
        kw = dict(fov_deg=focal) if use_fov else dict(focal_px=focal)
        cam = look_at(eye, target, skew=0.5, k1=0.05, **kw)
        return jnp.sum(W * project_j(cam, X)[0])

    args = (np.array([1.5, -2.0, 2.5]), np.array([0.1, 0.2, 0.0]), 60.0 if use_fov else 600.0)
    grads = jax.jit(jax.grad(loss, argnums=(0, 1, 2)))(*map(jnp.asarray, args))
    loss_j = jax.jit(loss)
    for k in range(3):
        def f(v, k=k):
            a = list(args)
            a[k] = v
            return loss_j(*map(jnp.asarray, a))

        assert np.all(np.isfinite(grads[k]))
        np.testing.assert_allclose(grads[k], central_diff(f, args[k]), rtol=1e-6, atol=1e-6)


def test_grad_behind_camera_is_finite(x64):
    cam = oblique_camera(k1=0.1, k2=0.01)
    eye = np.array([1.5, -2.0, 2.5])
    pts = jnp.asarray(np.stack([eye + np.array([0.0, -1.0, 0.5]), eye, np.zeros(3)]))

    def loss(c, p):
        px, vis = project_j(c, p)
        return jnp.sum(px)

    _, vis = project_j(cam, pts)
    assert vis.tolist() == [False, False, True]
    gc, gp = jax.grad(loss, argnums=(0, 1))(cam, pts)
    assert all(bool(jnp.all(jnp.isfinite(leaf))) for leaf in gc)
    assert bool(jnp.all(jnp.isfinite(gp)))


# ---------------------------------------------------------------- noise


def test_pixel_noise():
    pixels = jnp.full((100_000, 2), 100.0, jnp.float32)
    sigma = 2.5
    key = jax.random.key(0)
    a = add_pixel_noise(key, pixels, sigma)
    b = jax.jit(add_pixel_noise)(key, pixels, jnp.float32(sigma))  # traced sigma
    c = add_pixel_noise(jax.random.key(1), pixels, sigma)
    assert a.shape == pixels.shape and a.dtype == pixels.dtype
    np.testing.assert_array_equal(a, add_pixel_noise(key, pixels, sigma))
    np.testing.assert_allclose(a, b, rtol=1e-6)
    assert not np.allclose(a, c)
    e = np.asarray(a, np.float64) - 100.0
    n = e.size
    # For n = 2e5 Gaussian samples the standard error of the sample std is
    # sigma / sqrt(2n) (~0.16 %) and of the mean sigma / sqrt(n); allow ~6 of them.
    assert abs(e.std() - sigma) < 6 * sigma / np.sqrt(2 * n)
    assert abs(e.mean()) < 6 * sigma / np.sqrt(n)
    assert np.all(add_pixel_noise(key, pixels, 0.0) == pixels)


# ---------------------------------------------------------------- homography


def apply_h(H, xy):
    h = np.asarray(H) @ np.concatenate([xy, np.ones((len(xy), 1))], axis=1).T
    return (h[:2] / h[2]).T


@pytest.mark.parametrize("z", [0.0, 0.35])
def test_plane_homography_matches_project(x64, z):
    cam = oblique_camera(skew=2.0)
    xy = np.random.default_rng(6).uniform(-0.5, 0.5, size=(10, 2))
    px, _ = project_j(cam, np.concatenate([xy, np.full((10, 1), z)], axis=1))
    np.testing.assert_allclose(apply_h(plane_homography(cam, z), xy), px, rtol=1e-10, atol=1e-8)
    # second opinion from OpenCV's homography fit
    H_cv, _ = cv2.findHomography(xy, np.asarray(px))
    xy_test = np.random.default_rng(7).uniform(-0.5, 0.5, size=(10, 2))
    # OpenCV stops its refinement early; millipixel agreement is what it offers.
    np.testing.assert_allclose(apply_h(plane_homography(cam, z), xy_test), apply_h(H_cv, xy_test), atol=1e-3)


@settings(max_examples=60, deadline=None)
@given(
    eye_xy=st.tuples(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0)),
    height=st.floats(0.5, 5.0),
    target=st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-0.1, 0.1)),
    focal=st.floats(200.0, 2000.0),
    # fixed count: one compiled shape for all examples
    offsets=st.lists(st.tuples(st.floats(-0.1, 0.1), st.floats(-0.1, 0.1)), min_size=4, max_size=4),
)
def test_property_target_centred_and_homography(eye_xy, height, target, focal, offsets):
    with jax.enable_x64(True):
        eye = np.array([eye_xy[0], eye_xy[1], height])
        target = np.array(target)
        # Traced so that a camera straight above the target takes the fallback.
        cam = _look_at_jit(jnp.asarray(eye), jnp.asarray(target), jnp.asarray(focal))
        px, vis = project_j(cam, target)
        assert bool(vis)
        np.testing.assert_allclose(px, [320.0, 240.0], atol=1e-6)

        xy = target[:2] + np.array(offsets)
        pts = np.concatenate([xy, np.full((len(xy), 1), target[2])], axis=1)
        px, _ = project_j(cam, pts)
        hp = apply_h(_homography_jit(cam, target[2]), xy)
        np.testing.assert_allclose(hp, px, rtol=1e-9, atol=1e-6)
        # A point within rho of the target is at most asin(rho / d) off the
        # optical axis, i.e. at most focal * tan(that) pixels from the centre.
        rho, d = 0.15, np.linalg.norm(eye - target)
        bound = focal * rho / np.sqrt(d**2 - rho**2)
        assert np.all(np.linalg.norm(np.asarray(px) - [320.0, 240.0], axis=-1) <= bound * (1 + 1e-9))


_look_at_jit = jax.jit(lambda e, t, f: look_at(e, t, focal_px=f))
_homography_jit = jax.jit(plane_homography)
