"""Convex prisms (object.polygon), mostly on the ideal plant: the refused polygons, the features and the support of a
polygon, and the rollout, which must not depend on where the vertex list starts."""

from __future__ import annotations

import json
import math
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
from pushvs_jax.geometry import box_corners, centred_polygon, polygon_area_centroid, polygon_problem
from pushvs_jax.sim.ideal import friction_radius, polygon_friction_radius
from pushvs_jax.sim.scene import box_features, object_features_world, polygon_features
from pushvs_jax.study.config import ConfigError, loads_config
from pushvs_jax.study.experiment import run_cases

BOX = [[-0.5, -0.4], [0.5, -0.4], [0.5, 0.4], [-0.5, 0.4]]  # the paper's box, as a polygon
PENTAGON = [[-0.3233, -0.445], [0.3233, -0.445], [0.5231, 0.17], [0.0, 0.55], [-0.5231, 0.17]]
STAR = [[math.cos(math.pi / 2 + 4 * math.pi * k / 5), math.sin(math.pi / 2 + 4 * math.pi * k / 5)] for k in range(5)]


@pytest.mark.parametrize(
    ("vertices", "words"),
    [
        ([[0, 0], [1, 0]], "at least 3 vertices"),
        ([[0, 0], [1, 0], [2, 0]], "zero area"),
        ([[0, 0], [0, 0], [0, 0]], "zero area"),
        ([[0, 0], [0, 1], [1, 0]], "clockwise"),
        ([[0, 0], [2, 0], [1, 0.5], [2, 2], [0, 2]], "not convex (reflex vertex 2)"),
        ([[0, 0], [0, 1], [1, 0], [1, 1]], "intersects itself (its edges cross)"),
        (STAR, "intersects itself (it winds 2 times"),
        ([[0, 0], [1, 0], [1, 0], [0, 1]], "vertex 1 repeats its neighbour"),
        ([[0, 0], [1, 0], [2, 0], [1, 1]], "vertex 1 lies on the line of its neighbours"),
        ([[0, 0], [1, float("nan")], [0, 1]], "finite"),
    ],
)
def test_a_bad_polygon_is_refused_with_its_reason(vertices, words):
    assert words in polygon_problem(vertices)


def test_good_polygons_pass_and_are_centred_at_their_area_centroid():
    for v in (BOX, PENTAGON, [[0, 0], [3, 0], [0, 1]], [[-0.9, -0.15], [0.9, -0.15], [0.9, 0.15], [-0.9, 0.15]]):
        assert polygon_problem(v) is None
    tri = centred_polygon([[0, 0], [3, 0], [0, 3]])
    assert polygon_area_centroid(tri)[0] == pytest.approx(4.5)
    np.testing.assert_allclose(polygon_area_centroid(tri)[1], (0.0, 0.0), atol=1e-12)
    np.testing.assert_allclose(tri[0], (-1.0, -1.0))


@pytest.mark.parametrize(
    ("body", "key", "words"),
    [
        ("[object]\npolygon = [[0, 0], [0, 1], [1, 0]]\n", "object.polygon", "clockwise"),
        ("[object]\npolygon = 3\n", "object.polygon", "a list of [x, y] vertices"),
        ("[object]\npolygon = [[0, 0], [1, 0, 2], [0, 1]]\n", "object.polygon", "a pair [x, y]"),
        ("[object]\npolygon = [[-0.6, -0.4], [0.6, -0.4], [0.0, 0.6]]\n", "object.features", "a homography needs 4"),
        (
            '[object]\npolygon = [[-0.6, -0.4], [0.6, -0.4], [0.6, 0.4], [0.0, 0.7], [-0.6, 0.4]]\nfeatures = "texture"\nfeature_count = 4\n',
            "object.feature_count",
            ">= 5",
        ),
    ],
)
def test_the_config_names_the_key_and_the_reason(body, key, words):
    with pytest.raises(ConfigError) as e:
        loads_config(body)
    assert e.value.key == key and words in str(e.value)


def test_a_polygon_on_mjx_is_taken_and_builds_its_prism():
    """The MJX plant takes a polygon (it refused one before its scene had a mesh): the settings carry the polygon
    and its height, and the plant's scene is the prism of that polygon (tests/test_mjx_prism.py checks the scene,
    tests/test_cli.py::test_mjx_backend_writes_the_same_files runs the paper's cases on a pentagon)."""
    from pushvs_jax.sim.mjx_adapter import base_mj_model
    from pushvs_jax.sim.mjx_plant import prism
    from pushvs_jax.study.build import settings_from_config

    s = settings_from_config(loads_config(f'[run]\nbackend = "mjx"\n[object]\npolygon = {PENTAGON}\n'))
    assert s.backend == "mjx" and s.polygon == centred_polygon(PENTAGON) and s.polygon_height == 0.5
    np.testing.assert_allclose(prism(base_mj_model(s.polygon, s.polygon_height)).outline, s.polygon, atol=1e-6)


def test_polygon_features_and_support():
    size = jnp.array([1.0, 0.8, 0.5])
    for kind in ("corners", "corners+midpoints"):  # the box as a polygon has the box's features, to the bit
        np.testing.assert_array_equal(polygon_features(box_corners(size), kind), box_features(size, kind))
    pent = jnp.asarray(centred_polygon(PENTAGON))
    tex = np.asarray(polygon_features(pent, "texture", 12))
    assert tex.shape == (12, 2)
    np.testing.assert_array_equal(tex[:5], np.asarray(pent))
    for x, y in tex[5:]:  # every texture point strictly inside every (counter-clockwise) edge
        for (x0, y0), (x1, y1) in zip(np.asarray(pent), np.roll(np.asarray(pent), -1, axis=0), strict=True):
            assert (x1 - x0) * (y - y0) - (y1 - y0) * (x - x0) > 1e-3
    world = object_features_world(jnp.array([1.0, 2.0, 0.3]), size, "corners", 8, tuple(map(tuple, np.asarray(pent))))
    assert world.shape == (5, 3) and np.allclose(world[:, 2], 0.5)
    # the support's friction radius: a box's within the grid's accuracy of the box formula's
    assert polygon_friction_radius(centred_polygon(BOX)) == pytest.approx(float(friction_radius(size)), rel=2e-3)


GOLDEN = Path(__file__).resolve().parent / "golden"


@pytest.mark.timeout(1200)
def test_the_box_listed_from_another_corner_pushes_the_golden_paths():
    """The controller's object frame lays its x axis along the outline's first edge; the simulator turns the
    chosen direction into the body frame (loop.rollout.true_delta).  The box listed from its rear-right corner
    turns the controller's frame by 90 degrees and must change nothing else: the paper's three pushes (float64,
    the whole horizon) follow the golden paths of tests/golden/ to rounding, the features in another order."""
    rotated = BOX[1:] + BOX[:1]
    cfg = loads_config(f'[run]\ndtype = "float64"\n[object]\npolygon = {rotated}\n')
    summary, traj, _ = run_cases(cfg, record=True)
    gold = np.load(GOLDEN / "paper_ideal.trajectories.npz")
    for key in ("object_pose", "robot_pose"):
        np.testing.assert_allclose(traj[key], gold[key], atol=1e-6, err_msg=key)
    np.testing.assert_array_equal(summary["converged"], [True, True, True])
    # the direction is the controller's: the golden one turned by the frame's 90 degrees
    doc = json.loads((GOLDEN / "paper_ideal.summary.json").read_text())
    golden_delta = np.radians([c["direction_delta_deg"] for c in doc["cases"]])
    np.testing.assert_allclose(summary["delta"], golden_delta - np.pi / 2, atol=1e-6)
