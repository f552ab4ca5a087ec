"""A convex prism (object.polygon) in the MJX scene: the generated mesh, its mass and inertia, and a triangle
resting on the floor and pushed (one compiled program for the module); docs/shapes.md, "The MJX scene".

The closed loop on the MJX prism is `tests/test_cli.py::test_mjx_backend_writes_the_same_files` (a pentagon)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from pushvs_jax.control.contacts import pushing_points
from pushvs_jax.geometry import centred_polygon, direction
from pushvs_jax.sim import mjx_adapter as A
from pushvs_jax.sim import mjx_plant as P
from pushvs_jax.study.build import settings_from_config
from pushvs_jax.study.config import ConfigError, loads_config

pytestmark = [pytest.mark.xdist_group("mjx_prism")]

PENTAGON = [[0.5, 0.0], [0.15, 0.48], [-0.4, 0.3], [-0.4, -0.3], [0.15, -0.48]]
TRIANGLE = [[-0.6, -0.4], [0.6, -0.4], [0.0, 0.6]]
G = 9.81


def polar_k2(poly) -> float:
    """I_zz / mass of a uniform prism on the polygon (about its centroid), by the shoelace sums."""
    a = np.asarray(centred_polygon(poly))
    x, y = a[:, 0], a[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    return float(np.sum(cross * (x * x + x * xn + xn * xn + y * y + y * yn + yn * yn)) / 6.0 / np.sum(cross))


@pytest.mark.parametrize("poly", [PENTAGON, TRIANGLE], ids=["pentagon", "triangle"])
def test_the_mesh_is_the_prism_of_the_polygon(poly):
    m = P.load_model(polygon=poly, box_size=(9.0, 9.0, 0.4), box_mass=7.0)  # width and depth are not used
    n = len(poly)
    shape = P.prism(m)
    np.testing.assert_allclose(shape.outline, centred_polygon(poly), atol=1e-6)  # the mesh stores float32
    assert shape.height == pytest.approx(0.4, abs=1e-6)
    # MuJoCo's convex hull (mesh_graph: numvert, numface, edge addresses, global ids, ...) has all 2N vertices
    # and no other; MJX merges its coplanar triangles into the N sides and the two caps
    adr = m.mesh_graphadr[0]
    nv = int(m.mesh_graph[adr])
    assert nv == 2 * n and sorted(m.mesh_graph[adr + 2 + nv : adr + 2 + 2 * nv]) == list(range(2 * n))
    assert P.put_model(m)._impl.mesh_convex[0].face.shape[0] == n + 2
    # the body's origin is G at half height; its mass is the configured one, its inertia the uniform prism's
    assert m.body_mass[P.LAYOUT.box_body] == pytest.approx(7.0)
    np.testing.assert_allclose(m.body_ipos[P.LAYOUT.box_body], 0.0, atol=1e-7)
    rot = np.zeros(9)
    P.mujoco.mju_quat2Mat(rot, m.body_iquat[P.LAYOUT.box_body])
    rot = rot.reshape(3, 3)
    inertia = rot @ np.diag(m.body_inertia[P.LAYOUT.box_body]) @ rot.T  # body frame
    assert inertia[2, 2] == pytest.approx(7.0 * polar_k2(poly), rel=1e-5)
    np.testing.assert_allclose(inertia[2, :2], 0.0, atol=1e-6)  # z is a principal axis
    assert shape.k2 == pytest.approx(polar_k2(poly), rel=1e-5)


def test_a_rollouts_mass_scales_the_prisms_inertia_like_a_recompiled_model():
    base = P.put_model(P.load_model(polygon=PENTAGON))
    ref = P.put_model(P.load_model(polygon=PENTAGON, box_mass=13.0))
    got = P.with_params(base, box_mass=13.0)
    for f in ("body_mass", "body_inertia", "body_invweight0", "dof_invweight0", "body_subtreemass"):
        np.testing.assert_allclose(getattr(got, f), getattr(ref, f), rtol=1e-5, err_msg=f)
    with pytest.raises(ValueError, match="box_size=None"):
        P.with_params(base, box_size=jnp.array([1.0, 0.8, 0.5]))
    # a triangle on its 3 corners turns faster than a box on its 4: its friction's regularisation is widened to keep
    # the yaw mode as stable as the box's (R^2 / k^2 = 4.08 against the box's 3); the pentagon's (2.62) is the box's
    box_eps = float(P.friction_eps(P.put_model(P.load_model())))
    assert float(P.friction_eps(base)) == pytest.approx(box_eps)
    r2 = np.max(np.sum(np.asarray(centred_polygon(TRIANGLE)) ** 2, axis=1))
    want = box_eps * r2 / (3 * polar_k2(TRIANGLE))
    assert float(P.friction_eps(P.put_model(P.load_model(polygon=TRIANGLE)))) == pytest.approx(want, rel=1e-5)


def test_the_config_takes_a_polygon_on_mjx_and_refuses_sweeping_its_size():
    cfg = loads_config(f'[run]\nbackend = "mjx"\n[object]\npolygon = {PENTAGON}\nsize = [1.0, 0.8, 0.4]\n')
    s = settings_from_config(cfg)
    assert s.backend == "mjx" and s.polygon_height == 0.4
    shape = P.prism(A.base_mj_model(s.polygon, s.polygon_height))
    np.testing.assert_allclose(shape.outline, s.polygon, atol=1e-6)
    for backend, comp in (("ideal", "x"), ("mjx", "y"), ("mjx", "z")):
        body = (
            f'[run]\nbackend = "{backend}"\n[object]\npolygon = {PENTAGON}\n'
            f'[sweep.axes]\n"object.size.{comp}" = {{ values = [0.4, 0.6] }}\n'
        )
        with pytest.raises(ConfigError) as e:
            loads_config(body)
        assert e.value.key == f'sweep.axes."object.size.{comp}"' and "polygon" in str(e.value)
    # the height may vary per rollout on the ideal plant (the camera sees the top face there)
    loads_config(f'[object]\npolygon = {PENTAGON}\n[sweep.axes]\n"object.size.z" = {{ values = [0.4, 0.6] }}\n')


REST_STEPS, PUSH_STEPS, NSUB = 25, 50, 4  # 0.5 s at rest, then 1.0 s of pushing (camera steps of 4 x 5 ms)
START = (0.3, -0.2, 0.4)
DELTA = 0.2  # rad: the push direction in the body frame


@pytest.fixture(scope="module")
def triangle():
    """The triangle (3 floor contacts of MJX's 4 slots) at rest for 0.5 s, then pushed at 0.2 m/s for 1 s by both
    robots at the pushing points of control.contacts on its rear face.  One jit for the module."""
    model = P.put_model(P.load_model(polygon=TRIANGLE))
    pp = pushing_points(jnp.asarray(centred_polygon(TRIANGLE), jnp.float32), DELTA, 0.6)
    speeds = jnp.concatenate([jnp.zeros(REST_STEPS), jnp.minimum(0.2, 0.016 * jnp.arange(1, PUSH_STEPS + 1))])

    @jax.jit
    def run():
        d0 = P.init_state(model, jnp.array(START), DELTA, pp.r)

        def one(d, v):
            d, info = P.step(model, d, jnp.full(2, v), jnp.zeros(2), NSUB)
            return d, (d.qpos[2], P.box_tilt(d), P.object_pose(d), info.contact_frac, info.finite)

        d, trace = jax.lax.scan(one, d0, speeds)
        return d0, d, trace

    d0, d, trace = run()
    return model, pp, d0, d, trace


def test_the_robots_start_touching_the_prism_at_the_pushing_points(triangle):
    model, pp, d0, _, _ = triangle
    rb = float(model.geom_size[P.LAYOUT.bumper_geoms[0], 0])  # the bumper sphere's radius
    pose = np.asarray(P.object_pose(d0))
    c, s = np.cos(pose[2]), np.sin(pose[2])
    for i, g in enumerate(P.LAYOUT.bumper_geoms):
        body = (np.asarray(d0.geom_xpos[g][:2]) - pose[:2]) @ np.array([[c, -s], [s, c]])  # world -> body
        n, _ = P.prism_faces(P.prism(model), jnp.asarray(np.asarray(pp.points[i])[None]))
        np.testing.assert_allclose(body, np.asarray(pp.points[i]) + rb * np.asarray(n[0]), atol=1e-5)
    heading = np.asarray(P.robot_poses(d0))[:, 2]
    np.testing.assert_allclose(heading, START[2] + DELTA, atol=1e-6)


def test_the_prism_rests_flat_on_the_floor(triangle):
    model, _, d0, _, (z, tilt, pose, _, finite) = triangle
    assert bool(np.all(finite))
    rest = slice(0, REST_STEPS)
    assert np.max(np.abs(np.asarray(z[rest]) - float(d0.qpos[2]))) < 2e-5  # no sinking (m)
    assert float(np.max(tilt[rest])) < 1e-4  # no tipping (rad)
    np.testing.assert_allclose(np.asarray(pose[REST_STEPS - 1]), START, atol=1e-4)
    # MJX's plane-mesh manifold: the triangle's 3 vertices carry its weight, the 4th slot is a duplicate
    sup = P.floor_support(model, d0)
    assert int(np.sum(np.asarray(sup.active))) == 3
    assert float(np.sum(sup.normal_force)) == pytest.approx(10.0 * G, rel=0.02)


def test_a_push_moves_the_prism_along_the_push_direction(triangle):
    model, _, _, d, (_, tilt, pose, frac, _) = triangle
    move = np.asarray(pose[-1][:2]) - np.asarray(START[:2])
    d_world = np.asarray(direction(START[2] + DELTA))
    forward = float(move @ d_world)
    lateral = float(move @ np.array([d_world[1], -d_world[0]]))
    assert forward > 0.12  # 1 s at up to 0.2 m/s (ramped)
    assert abs(lateral) < 0.05 * forward and abs(float(pose[-1][2]) - START[2]) < 0.02
    assert float(np.max(tilt)) < np.radians(1.0)
    assert float(np.min(frac[REST_STEPS + 15 :])) == 1.0  # both bumpers in contact once the push is under way
    # the distributed support on the prism: points inside the triangle, the corners' load and centre of pressure
    sup = P.support_points(model, d, P.support("distributed", 8))
    corners = P.floor_support(model, d)
    n_tot = float(np.sum(corners.normal_force))
    assert float(np.sum(sup.normal_force)) == pytest.approx(n_tot, rel=1e-5)
    cop = lambda s: np.asarray(s.normal_force) @ np.asarray(s.pos[:, :2]) / float(np.sum(s.normal_force))
    np.testing.assert_allclose(cop(sup), cop(corners), atol=1e-4)
    assert len(sup.pos) == len(P.prism_grid(P.prism(model), 8)) > 20


def test_one_model_object_per_scene_however_it_is_asked_for():
    """The box's model is one object whether asked for with no argument (as a test that sets the solver's options
    does) or with the box's settings (as the loop does): two cache entries made those options miss the loop."""
    box = settings_from_config(loads_config('[run]\nbackend = "mjx"\n'), record=False)
    assert A.base_mj_model() is A.base_mj_model(box.polygon, box.polygon_height)
    pentagon = ((0.5, 0.0), (0.15, 0.48), (-0.4, 0.3), (-0.4, -0.3), (0.15, -0.48))
    assert A.base_mj_model(pentagon, 0.5) is A.base_mj_model(tuple(map(list, pentagon)), 0.5)  # type: ignore[arg-type]
    assert A.base_mj_model(pentagon, 0.5) is not A.base_mj_model()
