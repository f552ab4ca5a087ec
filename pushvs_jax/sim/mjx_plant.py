"""The MJX plant: a box pushed over a floor by two non-holonomic robots, in MuJoCo MJX.

The same commands as the ideal plant (``ideal.py``) drive it: per robot a
forward speed v_i along its heading and a turn rate omega_i.  The scene is
``xmls/push_scene.xml``; docs/mjx_plant.md gives the choices and the measured
numbers behind them.

Conventions (those of ``ideal.py`` and ``scene.py``): world z up, floor z = 0;
object pose (x, y, theta), theta the box's body angle (CCW); an angle h
"measured like theta" is the direction (-sin h, cos h).  A robot's heading is
its hinge angle.  Robot 0 is the left pusher, robot 1 the right one.

API
---
``load_model(**overrides) -> mujoco.MjModel``   the scene, with overrides (``polygon``: a convex prism, ``add_prism``)
``prism(model) -> Prism | None``                its outline, height, k^2 (None: the box); ``prism_faces``, ``prism_grid``
``put_model(m) -> mjx.Model``                   on the device, impl="jax"
``randomize(model, mu_f, mu_c, box_size, box_mass, max_speed, max_turn)``
                                                -> (batched model, in_axes)
``with_params(model, ...)``                     one rollout's model; ``limits(model)``
``init_state(model, object_pose, delta, r_contacts, robot_radius, box_size)``
                                                -> mjx.Data, robots touching the box (or prism)
                                                (``initial_qpos`` + ``data_at``; ``place_robots``)
``step(model, data, speed, turn, n_substeps)``  -> (data, StepInfo); ``physics_step`` is one substep
readouts: ``object_pose``, ``robot_poses``, ``robot_velocities``, ``contact_info``,
``floor_support``, ``box_tilt``, ``tipped``, ``is_finite``; ``floor_friction``,
``friction_eps``, ``mu_floor``; ``support_points`` (where the floor friction acts: ``Support``).
``MjxState`` (data, n_off, n_slide, n_sep) is what the loop carries (``mjx_adapter``).

The floor's Coulomb friction is applied here (``floor_friction``), at MJX's own
plane-box support points with MJX's normal forces: MuJoCo's frictional contacts
make a sliding box hop (docs/mjx_plant.md).  Benchmark:
``python -m pushvs_jax.tools.mjx_step [--batch 1 64] [--cone elliptic] [--x64]``.

Everything is a pure function of arrays: jit and vmap it (the batched model
with its ``in_axes``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import sys
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ..control.contacts import edge_normals
from ..geometry import centred_polygon, direction, motion_frame, polygon_problem, rot2
from ..vision.kernels import traced_once


def _import_mjx():
    """``mujoco.mjx``, without the line it prints when the optional warp backend is absent
    (this plant uses impl="jax" only); any other output of the import is passed on."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        from mujoco import mjx as m
    rest = [ln for ln in buf.getvalue().splitlines() if "import warp" not in ln and "import mujoco_warp" not in ln]
    if rest:
        print("\n".join(rest), file=sys.stdout)
    return m


if TYPE_CHECKING:
    from mujoco import mjx
else:
    mjx = _import_mjx()


__all__ = [
    "CORNERS",
    "LAYOUT",
    "PRISM_MESH",
    "SUPPORTS",
    "XML_PATH",
    "ContactInfo",
    "FloorSupport",
    "Layout",
    "MjxState",
    "Prism",
    "StepInfo",
    "Support",
    "add_prism",
    "box_tilt",
    "bumper_index",
    "contact_info",
    "contacts",
    "data_at",
    "distributed_support",
    "floor_friction",
    "floor_support",
    "friction_eps",
    "init_state",
    "initial_qpos",
    "is_finite",
    "limits",
    "load_model",
    "mjx_step",
    "mu_floor",
    "object_pose",
    "physics_step",
    "place_robots",
    "prism",
    "prism_faces",
    "prism_grid",
    "put_model",
    "randomize",
    "robot_poses",
    "robot_velocities",
    "step",
    "support",
    "support_points",
    "tipped",
    "with_params",
]

XML_PATH = Path(__file__).parent / "xmls" / "push_scene.xml"

DEFAULT_MAX_ACCEL = 1.0  # m/s^2: robots' forward-speed ramp in step (quasi-static: << mu_f g)
FRICTION_EPS_FACTOR = 2.0  # floor friction regularized below eps = FACTOR * mu_f * g * dt (explicit-Euler stable)
TIP_THRESHOLD = float(np.deg2rad(10.0))  # rad: box tilt beyond which it counts as tipped
INIT_SINK = 1.33e-5  # m: the box starts at its rest penetration of the floor (XML solref/solimp; any mass)
ELLIPTIC_FLOOR_MU = 1e-3  # MuJoCo friction of the (support-only) floor pair when cone="elliptic"
CONTACT_DIST = 1e-4  # m: a bumper within this distance of the box (or penetrating) is in contact
SUPPORTS = ("corners", "distributed")  # where the floor's friction acts (``Support``)
DEFAULT_SUPPORT_GRID = 8  # points per side of the "distributed" support


@dataclasses.dataclass(frozen=True)
class Layout:
    """Static indices into the scene's arrays (fixed by the XML; checked by load_model)."""

    box_body: int = 1
    robot_bodies: tuple[int, int] = (2, 3)
    floor_geom: int = 0
    box_geom: int = 1
    bumper_geoms: tuple[int, int] = (3, 5)
    floor_pair: int = 0
    bumper_pairs: tuple[int, int] = (1, 2)
    box_qpos: int = 0  # 7: x y z qw qx qy qz
    box_qvel: int = 0  # 6: linear (world), angular (body frame)
    robot_qpos: tuple[int, int] = (7, 10)  # 3 each: x, y, heading
    robot_qvel: tuple[int, int] = (6, 9)
    robot_act: tuple[int, int] = (0, 3)  # 3 each: vx, vy (world), omega
    floor_contacts: tuple[int, ...] = (0, 1, 2, 3)  # MJX contact slots of the floor pair (plane-box: 4)


LAYOUT = Layout()


def _check_layout(m: mujoco.MjModel) -> None:
    L = LAYOUT
    nid = lambda t, n: mujoco.mj_name2id(m, t, n)
    B, G, J, A, P = (
        mujoco.mjtObj.mjOBJ_BODY,
        mujoco.mjtObj.mjOBJ_GEOM,
        mujoco.mjtObj.mjOBJ_JOINT,
        mujoco.mjtObj.mjOBJ_ACTUATOR,
        mujoco.mjtObj.mjOBJ_PAIR,
    )
    ok = (
        nid(B, "box") == L.box_body
        and nid(G, "floor") == L.floor_geom
        and nid(G, "box_geom") == L.box_geom
        and nid(P, "floor_box") == L.floor_pair
        and m.nq == 13
        and m.nv == 12
        and m.nu == 6
    )
    for i in range(2):
        ok &= nid(B, f"robot{i}") == L.robot_bodies[i]
        ok &= nid(G, f"robot{i}_bumper") == L.bumper_geoms[i]
        ok &= nid(P, f"bumper{i}_box") == L.bumper_pairs[i]
        ok &= m.jnt_qposadr[nid(J, f"robot{i}_x")] == L.robot_qpos[i]
        ok &= m.jnt_dofadr[nid(J, f"robot{i}_x")] == L.robot_qvel[i]
        ok &= nid(A, f"robot{i}_vx") == L.robot_act[i]
    if not ok:
        raise ValueError("push_scene.xml does not have the layout mjx_plant.LAYOUT expects")


# ----------------------------------------------------------------------------
# model
# ----------------------------------------------------------------------------

_CONES = {"elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC, "pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL}


def load_model(
    *,
    timestep: float | None = None,
    iterations: int | None = None,
    ls_iterations: int | None = None,
    cone: str | None = None,
    mu_f: float | None = None,
    mu_c: float | None = None,
    box_size=None,
    box_mass: float | None = None,
    box_damping: float | None = None,
    max_speed: float | None = None,
    max_turn: float | None = None,
    robot_radius: float | None = None,
    bumper_radius: float | None = None,
    bumper_height: float | None = None,
    robot_mass: float | None = None,
    servo_gain: float | None = None,
    turn_gain: float | None = None,
    bumper_solref=None,
    floor_solref=None,
    polygon=None,
) -> mujoco.MjModel:
    """The scene as a compiled MjModel; every keyword overrides the XML's value (None: keep it).

    robot_radius: distance from a robot's centre to the front of its bumper
    (the ideal plant's ``radius``); servo_gain B (N s/m) and turn_gain (N m s/rad)
    are the velocity servos' gains (force B (ctrl - qvel)); keep dt B / mass <= 1
    (1: deadbeat; above 2 the explicit servo is unstable);
    box_damping (N s/m, N m s) is damping on all six dofs of the box's free
    joint (0 in the XML).  cone="elliptic" makes the floor pair condim 3 with
    the small friction ELLIPTIC_FLOOR_MU (MJX has no condim-1 contact with
    elliptic cones); the floor's Coulomb friction is mjx_plant's either way.

    polygon: a convex prism instead of the box (``add_prism``): its top and
    bottom faces (vertices (V, 2), counter-clockwise, m; taken about their
    area centroid) and the height box_size[2] (the XML's 0.5 m without
    box_size; box_size's width and depth are not used); box_mass its mass
    (MuJoCo computes the inertia from the mesh).  None or empty: the box.
    """
    spec = mujoco.MjSpec.from_file(str(XML_PATH))
    o = spec.option
    if timestep is not None:
        o.timestep = timestep
    if iterations is not None:
        o.iterations = iterations
    if ls_iterations is not None:
        o.ls_iterations = ls_iterations
    if cone is not None:
        o.cone = _CONES[cone]
        if cone == "elliptic":
            # MJX has no condim-1 contact under elliptic cones; a small friction keeps the
            # elliptic cone well conditioned (1e-9 blows the solver up) and its sliding
            # effects negligible.
            floor = spec.pair("floor_box")
            floor.condim = 3
            floor.friction[:2] = ELLIPTIC_FLOOR_MU
    g = spec.geom("box_geom")
    if mu_f is not None:
        g.friction[0] = mu_f
    if mu_c is not None:
        for i in range(2):
            spec.pair(f"bumper{i}_box").friction[:2] = mu_c
    if polygon is not None and len(polygon):
        height = 2.0 * float(g.size[2]) if box_size is None else float(box_size[2])
        add_prism(spec, polygon, height)
    elif box_size is not None:
        size = np.asarray(box_size, float)
        g.size = 0.5 * size
        spec.body("box").pos = [0.0, 0.0, 0.5 * size[2]]
    if box_mass is not None:
        g.mass = box_mass
    if box_damping is not None:
        spec.joint("box_free").damping[0] = box_damping
    if floor_solref is not None:
        spec.pair("floor_box").solref = list(floor_solref)
    for i in range(2):
        if bumper_solref is not None:
            spec.pair(f"bumper{i}_box").solref = list(bumper_solref)
        bump = spec.geom(f"robot{i}_bumper")
        rb = float(bump.size[0]) if bumper_radius is None else bumper_radius
        nose = float(bump.pos[1] + bump.size[0]) if robot_radius is None else robot_radius
        z = float(bump.pos[2]) if bumper_height is None else bumper_height
        bump.size[0] = rb
        bump.pos = [0.0, nose - rb, z]
        if robot_mass is not None:
            spec.body(f"robot{i}").mass = robot_mass
        for _ax, act_name, gain, lim in (
            ("x", "vx", servo_gain, max_speed),
            ("y", "vy", servo_gain, max_speed),
            ("h", "w", turn_gain, max_turn),
        ):
            act = spec.actuator(f"robot{i}_{act_name}")
            if gain is not None:
                act.gainprm[0] = gain
                act.biasprm[2] = -gain
            if lim is not None:
                act.ctrlrange = [-lim, lim]
    m = spec.compile()
    _check_layout(m)
    return m


PRISM_MESH = "prism"  # the mesh of the box geom when the object is a prism (``add_prism``)


def add_prism(spec: mujoco.MjSpec, polygon, height: float) -> None:
    """Make the scene's object a convex prism: the box geom becomes a mesh of the polygon's bottom and top faces.

    polygon: vertices (V, 2), counter-clockwise, m (taken about their area centroid G, the body origin);
    height: m.  The mesh is the 2V vertices at z = -height/2 and +height/2 (body frame); MuJoCo takes their
    convex hull for the collisions (plane-mesh for the floor, sphere-mesh for the bumpers) and the inertia
    from the mesh with the geom's mass.  The body's origin is at G, height/2 above the floor.
    """
    reason = polygon_problem(polygon)
    if reason:
        raise ValueError(f"polygon: {reason}")
    if not height > 0:
        raise ValueError(f"a prism's height must be > 0, got {height!r}")
    xy = np.asarray(centred_polygon(polygon), np.float64)
    z = np.full((len(xy), 1), 0.5 * height)
    mesh = spec.add_mesh()
    mesh.name = PRISM_MESH
    mesh.uservert = np.concatenate([np.c_[xy, -z], np.c_[xy, z]]).reshape(-1).tolist()
    g = spec.geom("box_geom")
    g.type = mujoco.mjtGeom.mjGEOM_MESH
    g.meshname = PRISM_MESH
    spec.body("box").pos = [0.0, 0.0, 0.5 * height]


class Prism(NamedTuple):
    """A prism's shape as the model holds it (static numpy, body frame, from the mesh).

    outline  (V, 2) bottom face, counter-clockwise (the polygon about its area centroid G)
    height   m
    k2       m^2, the polar radius of gyration squared about G (I_zz / mass of a uniform prism)
    """

    outline: np.ndarray
    height: float
    k2: float


def prism(model) -> Prism | None:
    """The object's prism (``add_prism``) read from the model's mesh, or None for the box.

    Works on an MjModel and an mjx.Model alike (geom_type and the mesh arrays are static in both).  The mesh
    vertices are in MuJoCo's mesh frame (its inertial frame); mesh_pos / mesh_quat put them in the body frame
    (the box geom has no pose of its own).
    """
    g = LAYOUT.box_geom
    if int(model.geom_type[g]) != int(mujoco.mjtGeom.mjGEOM_MESH):
        return None
    k = int(model.geom_dataid[g])
    a, n = int(model.mesh_vertadr[k]), int(model.mesh_vertnum[k])
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.asarray(model.mesh_quat[k], np.float64))
    v = np.asarray(model.mesh_vert[a : a + n], np.float64) @ rot.reshape(3, 3).T + np.asarray(model.mesh_pos[k], np.float64)
    outline = v[v[:, 2] < 0, :2]  # add_prism's bottom face, in its (counter-clockwise) order
    if _shoelace(outline)[0] < 0:  # not that order: sort counter-clockwise about the vertices' mean
        mid = outline.mean(axis=0)
        outline = outline[np.argsort(np.arctan2(outline[:, 1] - mid[1], outline[:, 0] - mid[0]))]
    area, polar = _shoelace(outline)
    return Prism(outline, float(v[:, 2].max() - v[:, 2].min()), polar / area)


def _shoelace(a: np.ndarray) -> tuple[float, float]:
    """(signed area, polar second moment of area about the origin) of the polygon a (V, 2)."""
    x, y = a[:, 0], a[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    return float(np.sum(cross) / 2.0), float(np.sum(cross * (x * x + x * xn + xn * xn + y * y + y * yn + yn * yn)) / 12.0)


def put_model(m: mujoco.MjModel) -> mjx.Model:
    """The model on the device (MJX's JAX implementation; its solver settings are m.opt's)."""
    return mjx.put_model(m, impl="jax")


def _box_fields(model: mjx.Model, mu_f, mu_c, box_size, box_mass, max_speed, max_turn) -> dict:
    """The model fields one rollout's parameters set (None: leave the field as it is)."""
    L = LAYOUT
    out = {}
    if mu_f is not None:
        out["geom_friction"] = model.geom_friction.at[L.box_geom, 0].set(mu_f)
    if mu_c is not None:
        out["pair_friction"] = model.pair_friction.at[np.array(L.bumper_pairs), :2].set(mu_c)
    if prism(model) is not None:
        out.update(_prism_fields(model, box_size, box_mass))
    else:
        out.update(_cuboid_fields(model, box_size, box_mass))
    if max_speed is not None or max_turn is not None:
        cr = model.actuator_ctrlrange
        for a in L.robot_act:
            if max_speed is not None:
                v = jnp.asarray(max_speed, cr.dtype)
                cr = cr.at[a : a + 2].set(jnp.stack([-v, v])[None, :])
            if max_turn is not None:
                w = jnp.asarray(max_turn, cr.dtype)
                cr = cr.at[a + 2].set(jnp.stack([-w, w]))
        out["actuator_ctrlrange"] = cr
    return out


def _cuboid_fields(model: mjx.Model, box_size, box_mass) -> dict:
    """The box's fields of one rollout's size (3,) and mass: its geom's size and bounds, its inertia and weights."""
    L = LAYOUT
    out = {}
    if box_size is not None:
        half = 0.5 * jnp.asarray(box_size, model.geom_size.dtype)
        out["geom_size"] = model.geom_size.at[L.box_geom].set(half)
        out["geom_rbound"] = model.geom_rbound.at[L.box_geom].set(jnp.sqrt(jnp.sum(half**2)))
        out["geom_aabb"] = model.geom_aabb.at[L.box_geom, 3:].set(half)
    if box_size is not None or box_mass is not None:
        mass = model.body_mass[L.box_body] if box_mass is None else jnp.asarray(box_mass, model.body_mass.dtype)
        if box_size is None:
            full = 2.0 * model.geom_size[L.box_geom]
        else:
            full = jnp.asarray(box_size, model.geom_size.dtype)
        sq = full**2
        inertia = mass / 12.0 * jnp.stack([sq[1] + sq[2], sq[0] + sq[2], sq[0] + sq[1]])
        inv_rot = jnp.mean(1.0 / inertia)
        out["body_mass"] = model.body_mass.at[L.box_body].set(mass)
        out["body_inertia"] = model.body_inertia.at[L.box_body].set(inertia)
        out["body_invweight0"] = model.body_invweight0.at[L.box_body].set(jnp.stack([1.0 / mass, inv_rot]))
        dof = model.dof_invweight0.at[L.box_qvel : L.box_qvel + 3].set(1.0 / mass)
        out["dof_invweight0"] = dof.at[L.box_qvel + 3 : L.box_qvel + 6].set(inv_rot)
        stm = model.body_subtreemass.at[L.box_body].set(mass)
        out["body_subtreemass"] = stm.at[0].set(jnp.sum(stm[1:]))
    return out


def _prism_fields(model: mjx.Model, box_size, box_mass) -> dict:
    """A prism's fields of one rollout's mass: its inertia and inverse weights scale with the mass (the mesh is
    fixed: a per-rollout box_size does not apply to it)."""
    if box_size is not None:
        raise ValueError("a prism's size is its mesh's (load_model(polygon=...)): pass box_size=None")
    if box_mass is None:
        return {}
    L = LAYOUT
    mass = jnp.asarray(box_mass, model.body_mass.dtype)
    scale = mass / model.body_mass[L.box_body]
    stm = model.body_subtreemass.at[L.box_body].set(mass)
    return {
        "body_mass": model.body_mass.at[L.box_body].set(mass),
        "body_inertia": model.body_inertia.at[L.box_body].multiply(scale),
        "body_invweight0": model.body_invweight0.at[L.box_body].divide(scale),
        "dof_invweight0": model.dof_invweight0.at[L.box_qvel : L.box_qvel + 6].divide(scale),
        "body_subtreemass": stm.at[0].set(jnp.sum(stm[1:])),
    }


def with_params(model: mjx.Model, mu_f=None, mu_c=None, box_size=None, box_mass=None, max_speed=None, max_turn=None):
    """One rollout's model: friction (floor mu_f, bumper mu_c), box size (3,) and mass, robot limits."""
    return model.tree_replace(_box_fields(model, mu_f, mu_c, box_size, box_mass, max_speed, max_turn))


def randomize(model: mjx.Model, mu_f, mu_c, box_size, box_mass, max_speed, max_turn):
    """A batched model over per-rollout parameters, and its ``in_axes`` (the mujoco_playground way).

    mu_f, mu_c, box_mass, max_speed, max_turn: (B,) (or scalars, broadcast);
    box_size: (B, 3) (or (3,)); None for a prism (its mesh is fixed).  Returns
    ``(batched_model, in_axes)``: the varied fields carry a leading batch axis
    (in_axes 0), every other leaf is shared (in_axes None), so
    ``jax.vmap(f, in_axes=(in_axes, ...))`` works.
    """
    args = [jnp.asarray(a) for a in (mu_f, mu_c, box_mass, max_speed, max_turn)]
    size = jnp.zeros((1, 3)) if box_size is None else jnp.asarray(box_size)
    n = max([a.shape[0] if a.ndim else 1 for a in args] + [size.shape[0] if size.ndim == 2 else 1])
    args = [jnp.broadcast_to(a, (n,)) for a in args]
    size = jnp.broadcast_to(size, (n, 3))
    mf, mc, mass, vmax, wmax = args

    def one(mf, mc, size, mass, vmax, wmax):
        return _box_fields(model, mf, mc, None if box_size is None else size, mass, vmax, wmax)

    fields = jax.vmap(one)(mf, mc, size, mass, vmax, wmax)
    batched = model.tree_replace(fields)
    in_axes = jax.tree_util.tree_map(lambda _: None, model)
    in_axes = in_axes.tree_replace(dict.fromkeys(fields, 0))
    return batched, in_axes


def limits(model: mjx.Model):
    """(max_speed, max_turn) the model holds (its motors' ctrlrange)."""
    a = LAYOUT.robot_act[0]
    return model.actuator_ctrlrange[a, 1], model.actuator_ctrlrange[a + 2, 1]


# ----------------------------------------------------------------------------
# state
# ----------------------------------------------------------------------------


class MjxState(NamedTuple):
    """What the closed loop carries for this plant (``sim.mjx_adapter``): the physics data and the failure timers."""

    data: mjx.Data
    n_off: jax.Array  # consecutive camera frames with a bumper out of contact ("strict")
    n_slide: jax.Array  # consecutive camera frames with the box sliding sideways
    n_sep: jax.Array  # (2,) consecutive camera frames each robot has been separated from its face ("regain")


def _nose(model: mjx.Model):
    """(bumper radius, distance from robot centre to bumper centre) from the model."""
    g = LAYOUT.bumper_geoms[0]
    return model.geom_size[g, 0], model.geom_pos[g, 1]


def initial_qpos(model: mjx.Model, object_pose, delta, r_contacts, robot_radius=None, box_size=None, gap=0.0):
    """The qpos of ``init_state`` (box at object_pose, both robots touching it), without running physics."""
    L = LAYOUT
    dt_ = model.geom_size.dtype
    pose = jnp.asarray(object_pose, dt_)
    delta = jnp.asarray(delta, dt_)
    r = jnp.asarray(r_contacts, dt_)
    rb, off = _nose(model)
    if robot_radius is not None:
        off = jnp.asarray(robot_radius, dt_) - rb
    e, d = motion_frame(delta)
    body = r[:, :1] * e + r[:, 1:] * d  # (2, 2) body-frame contacts
    shape = prism(model)
    if shape is None:
        half = model.geom_size[L.box_geom] if box_size is None else 0.5 * jnp.asarray(box_size, dt_)
        # Outward normal of the face each contact is on: the axis it is most "out" along.
        on_x = jnp.abs(body[:, 0]) / half[0] >= jnp.abs(body[:, 1]) / half[1]
        n_body = jnp.where(
            on_x[:, None],
            jnp.stack([jnp.sign(body[:, 0]), jnp.zeros(2, dt_)], 1),
            jnp.stack([jnp.zeros(2, dt_), jnp.sign(body[:, 1])], 1),
        )
    else:
        if box_size is not None:
            raise ValueError("a prism's size is its mesh's (load_model(polygon=...)): pass box_size=None")
        n_body, _ = prism_faces(shape, body)
        half = jnp.full((3,), 0.5 * shape.height, dt_)
    R = rot2(pose[2])
    contact_w = body @ R.T + pose[:2]
    n_w = n_body @ R.T
    heading = jnp.full((2,), pose[2] + delta)
    sphere = contact_w + (rb + gap) * n_w
    centre = sphere - off * direction(heading)
    qpos = jnp.zeros(model.nq, dt_)
    quat = jnp.stack([jnp.cos(pose[2] / 2), 0.0 * pose[2], 0.0 * pose[2], jnp.sin(pose[2] / 2)])
    qpos = qpos.at[L.box_qpos : L.box_qpos + 7].set(jnp.concatenate([pose[:2], half[2:3] - INIT_SINK, quat]))
    for i in range(2):
        a = L.robot_qpos[i]
        qpos = qpos.at[a : a + 3].set(jnp.concatenate([centre[i], heading[i : i + 1]]))
    return qpos


def prism_faces(shape: Prism, body):
    """The face of a prism under each body-frame point (P, 2) on (or near) its outline: the outward unit normals
    (P, 2) and the edge indices (P,) (edge i runs from outline vertex i to i + 1; ``control.contacts.edge_normals``):
    the edge whose line the point is farthest outside of (on the outline: the edge it is on)."""
    n, c = edge_normals(jnp.asarray(shape.outline, body.dtype))
    edge = jnp.argmax(body @ n.T - c, axis=1)
    return n[edge], edge


@traced_once
def _forward(model: mjx.Model, data: mjx.Data) -> mjx.Data:
    """``mjx.forward``, traced once in a rollout however often it runs there (``vision.kernels.traced_once``):
    the start's ``data_at`` and every substep's ``mjx_step`` share it."""
    return mjx.forward(model, data)


def mjx_step(model: mjx.Model, data: mjx.Data) -> mjx.Data:
    """``mjx.step``: for the scene's Euler integrator its two parts, ``mjx.forward`` (``_forward``) then
    ``mjx.euler``, as ``mjx.step`` runs them (the same values, bit for bit); any other integrator ``mjx.step``."""
    if model.opt.integrator != mujoco.mjtIntegrator.mjINT_EULER:
        return mjx.step(model, data)
    return mjx.euler(model, _forward(model, data))


def data_at(model: mjx.Model, qpos) -> mjx.Data:
    """Fresh data at qpos, at rest, after one ``mjx.forward``."""
    return _forward(model, mjx.make_data(model).replace(qpos=jnp.asarray(qpos)))


def init_state(model: mjx.Model, object_pose, delta, r_contacts, robot_radius=None, box_size=None, gap=0.0) -> mjx.Data:
    """Data with the box at ``object_pose`` (x, y, theta) and both robots touching it.

    r_contacts: (2, 2) contact points in the motion frame of ``delta`` (x right
    of d, y along d), left robot first; each on the box boundary.  Both robots
    face the motion direction (heading theta + delta).  Each bumper sphere
    touches the box at its contact point (centre ``bumper_radius`` out along
    the face's outward normal, plus ``gap``), and the robot's centre is the
    bumper centre minus (robot_radius - bumper_radius) along the heading, so
    for a push along the face normal the robot's centre is robot_radius behind
    its contact, as in ``ideal.robot_poses`` (off the normal by an angle e it
    differs from that by 2 bumper_radius sin(e / 2)).  The box sits at its
    rest penetration of the floor.  robot_radius / box_size None: the model's.
    A prism (``load_model(polygon=...)``): each contact's face is the outline
    edge it is on (``prism_faces``); box_size must be None (the mesh is fixed).
    Runs ``mjx.forward`` once.
    """
    return data_at(model, initial_qpos(model, object_pose, delta, r_contacts, robot_radius, box_size, gap))


def place_robots(model: mjx.Model, data: mjx.Data, robot_xyh) -> mjx.Data:
    """Data with the robots moved to world poses robot_xyh (2, 3) (x, y, heading), at rest; runs mjx.forward."""
    q = data.qpos
    v = data.qvel
    for i in range(2):
        a, b = LAYOUT.robot_qpos[i], LAYOUT.robot_qvel[i]
        q = q.at[a : a + 3].set(jnp.asarray(robot_xyh[i], q.dtype))
        v = v.at[b : b + 3].set(0.0)
    return _forward(model, data.replace(qpos=q, qvel=v))


# ----------------------------------------------------------------------------
# readouts (pure functions of data)
# ----------------------------------------------------------------------------


def object_pose(data: mjx.Data):
    """(3,) box x, y and body angle theta (yaw, wrapped to (-pi, pi])."""
    q = data.qpos[LAYOUT.box_qpos : LAYOUT.box_qpos + 7]
    w, x, y, z = q[3], q[4], q[5], q[6]
    yaw = jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return jnp.stack([q[0], q[1], yaw])


def robot_poses(data: mjx.Data):
    """(2, 3) robots' x, y, heading (the hinge angle, unwrapped)."""
    return jnp.stack([data.qpos[a : a + 3] for a in LAYOUT.robot_qpos])


def robot_velocities(data: mjx.Data):
    """(2, 3) robots' forward speed (along heading), lateral speed (to the right of it), turn rate."""
    out = []
    for a, v in zip(LAYOUT.robot_qpos, LAYOUT.robot_qvel, strict=True):
        h = data.qpos[a + 2]
        vel = data.qvel[v : v + 2]
        d = direction(h)
        e = jnp.stack([d[1], -d[0]])
        out.append(jnp.stack([vel @ d, vel @ e, data.qvel[v + 2]]))
    return jnp.stack(out)


def box_tilt(data: mjx.Data):
    """Angle (rad) between the box's z axis and the world's."""
    zz = data.xmat[LAYOUT.box_body][2, 2]
    return jnp.arccos(jnp.clip(zz, -1.0, 1.0))


def tipped(data: mjx.Data, threshold=TIP_THRESHOLD):
    return box_tilt(data) > threshold


def is_finite(data: mjx.Data):
    return jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))


def contacts(data: mjx.Data):
    """MJX's contact arrays of ``data`` (dist, geom, frame, ...: every contact slot)."""
    return data._impl.contact  # MJX (impl="jax") keeps the contact arrays here


def _contact_force(model: mjx.Model, data: mjx.Data, idx):
    """(normal, tangent1, tangent2) force of the condim-3 contact idx in its contact frame."""
    c = contacts(data)
    adr = jnp.asarray(c.efc_address)[idx]
    f = data._impl.efc_force
    if model.opt.cone == mjx.ConeType.ELLIPTIC:
        return jnp.stack([f[adr], f[adr + 1], f[adr + 2]])
    mu = c.friction[idx, :2]
    e = jnp.stack([f[adr + k] for k in range(4)])  # pyramid edges n+mu t1, n-mu t1, n+mu t2, n-mu t2
    return jnp.stack([jnp.sum(e), mu[0] * (e[0] - e[1]), mu[1] * (e[2] - e[3])])


class ContactInfo(NamedTuple):
    """Per robot (2,) unless noted.

    in_contact     bumper within CONTACT_DIST of the box (or penetrating)
    penetration    m, >= 0
    normal_force   N, the bumper's push on the box
    cone_usage     |friction force| / (mu_c normal force): 1 on the cone's boundary
    slide_speed    m/s, bumper's velocity relative to the box's material point under it, along the face
                   (horizontal; positive = to the left seen from the robot looking at the face)
    approach_speed m/s, the same relative velocity along the contact normal (into the box > 0)
    box_slip       () box's lateral speed over its forward speed, in the motion frame of delta
    box_forward    () box's speed along its motion direction (m/s)
    """

    in_contact: jax.Array
    penetration: jax.Array
    normal_force: jax.Array
    cone_usage: jax.Array
    slide_speed: jax.Array
    approach_speed: jax.Array
    box_slip: jax.Array
    box_forward: jax.Array


def _box_point_velocity(data: mjx.Data, p):
    L = LAYOUT
    v = data.qvel[L.box_qvel : L.box_qvel + 3]
    w = data.xmat[L.box_body] @ data.qvel[L.box_qvel + 3 : L.box_qvel + 6]  # free-joint angular velocity is body-frame
    return v + jnp.cross(w, p - data.xipos[L.box_body])


def bumper_index(data: mjx.Data, i: int):
    """The contact slot of robot ``i``'s bumper with the box."""
    c = contacts(data)
    return jnp.argmax(jnp.any(c.geom == LAYOUT.bumper_geoms[i], axis=1))


def contact_info(model: mjx.Model, data: mjx.Data, delta=0.0) -> ContactInfo:
    """Contact state of both bumpers and the box's sideways slip relative to motion direction delta."""
    L = LAYOUT
    c = contacts(data)
    z = jnp.array([0.0, 0.0, 1.0], data.qpos.dtype)
    out = []
    for i in range(2):
        idx = bumper_index(data, i)
        dist = c.dist[idx]
        n = c.frame[idx].reshape(3, 3)[0]  # MJX orders the pair (sphere, box): n points into the box
        f = _contact_force(model, data, idx)
        mu = c.friction[idx, 0]
        p = c.pos[idx]
        a = L.robot_qvel[i]
        centre = jnp.concatenate([data.qpos[L.robot_qpos[i] : L.robot_qpos[i] + 2], jnp.zeros(1, p.dtype)])
        v_r = jnp.concatenate([data.qvel[a : a + 2], jnp.zeros(1, p.dtype)]) + jnp.cross(z * data.qvel[a + 2], p - centre)
        rel = v_r - _box_point_velocity(data, p)
        t = jnp.cross(z, n)  # horizontal, in the face: to the left of n
        t = t / jnp.maximum(jnp.linalg.norm(t), 1e-12)
        fn = f[0]
        ft = jnp.sqrt(f[1] ** 2 + f[2] ** 2)
        usage = jnp.where(fn > 1e-9, ft / jnp.maximum(mu * fn, 1e-12), 0.0)
        out.append((dist <= CONTACT_DIST, jnp.maximum(-dist, 0.0), fn, usage, rel @ t, rel @ n))
    cols = [jnp.stack(col) for col in zip(*out, strict=True)]
    pose = object_pose(data)
    evec, dvec = motion_frame(pose[2] + delta)
    v = data.qvel[L.box_qvel : L.box_qvel + 2]
    fwd = v @ dvec
    ok = jnp.abs(fwd) > 1e-6
    slip = jnp.where(ok, (v @ evec) / jnp.where(ok, fwd, 1.0), 0.0)
    in_contact, penetration, normal_force, cone_usage, slide_speed, approach_speed = cols
    return ContactInfo(in_contact, penetration, normal_force, cone_usage, slide_speed, approach_speed, slip, fwd)


class FloorSupport(NamedTuple):
    """The box's floor contacts (MJX's plane-box manifold, up to 4): positions (K, 3), normal forces (K,), active (K,)."""

    pos: jax.Array
    normal_force: jax.Array
    active: jax.Array


def floor_support(model: mjx.Model, data: mjx.Data) -> FloorSupport:
    """MJX's floor support of the box (contacts of the floor pair; inactive ones carry no force)."""
    c = contacts(data)
    k = np.asarray(LAYOUT.floor_contacts)
    adr = jnp.asarray(c.efc_address)[k]
    fn = data._impl.efc_force[adr]  # the normal row comes first (pyramidal condim 1, or elliptic)
    active = c.dist[k] < 0
    return FloorSupport(c.pos[k], jnp.where(active, fn, 0.0), active)


class Support(NamedTuple):
    """Where the floor's Coulomb friction acts on the box (static: a Python value, not traced).

    kind  "corners": at MJX's plane-box contacts (the 4 corners) with MJX's normal forces (the default);
          "distributed": at the centres of a grid x grid mesh of the box's bottom face, under a linear
          pressure with the corners' total load and centre of pressure (uniform for a box at rest on a
          level floor: the paper's and the limit surface's support).  MJX's 4 corner contacts still
          carry the weight; only the friction is spread (docs/mjx_plant.md, "The support").  On a prism:
          MJX's plane-mesh contacts (up to 4 of its bottom vertices), or the grid's points inside its
          outline (``prism_grid``).
    grid  points per side of the distributed mesh (>= 2; unused by "corners")
    """

    kind: str = "corners"
    grid: int = DEFAULT_SUPPORT_GRID


def support(kind: str = "corners", grid: int = DEFAULT_SUPPORT_GRID) -> Support:
    """A checked ``Support`` (ValueError for an unknown kind or a grid below 2)."""
    if kind not in SUPPORTS:
        raise ValueError(f"unknown support {kind!r}; choose one of {list(SUPPORTS)}")
    if int(grid) < 2:
        raise ValueError(f"support grid must be >= 2 points per side, got {grid!r}")
    return Support(str(kind), int(grid))


CORNERS = Support()


def distributed_support(model: mjx.Model, data: mjx.Data, grid: int = DEFAULT_SUPPORT_GRID) -> FloorSupport:
    """The box's bottom face as grid x grid support points under a linear pressure.

    Points: the centres of a grid x grid mesh of the bottom face (box frame, world positions).
    Loads: N / K (1 + alpha x_k + beta y_k), with N the total normal force of MJX's corner contacts
    and (alpha, beta) chosen so that the loads' centre of pressure is the corners' (x_k, y_k the
    points' body coordinates; K = grid^2); negative loads (a centre of pressure near an edge, as when
    tipping) are cut to 0 and the rest rescaled to N.  A prism: ``_prism_distributed_support``.
    """
    L = LAYOUT
    shape = prism(model)
    if shape is not None:
        return _prism_distributed_support(model, data, shape, grid)
    corners = floor_support(model, data)
    half = model.geom_size[L.box_geom]
    centre = data.geom_xpos[L.box_geom]
    R = data.geom_xmat[L.box_geom]
    u = (jnp.arange(grid, dtype=half.dtype) + 0.5) / grid * 2.0 - 1.0
    gx, gy = jnp.meshgrid(u * half[0], u * half[1], indexing="ij")
    gx, gy = gx.reshape(-1), gy.reshape(-1)
    body = jnp.stack([gx, gy, jnp.full_like(gx, -half[2])], 1)
    pos = centre + body @ R.T
    n_tot = jnp.sum(corners.normal_force)
    rel = (corners.pos - centre) @ R  # world -> body
    cop = corners.normal_force @ rel[:, :2] / jnp.maximum(n_tot, 1e-12)
    w = 1.0 + cop[0] * gx / jnp.mean(gx * gx) + cop[1] * gy / jnp.mean(gy * gy)
    w = jnp.maximum(w, 0.0)
    load = n_tot * w / jnp.maximum(jnp.sum(w), 1e-12)
    return FloorSupport(pos, load, load > 0)


def prism_grid(shape: Prism, grid: int) -> np.ndarray:
    """(K, 2) body-frame support points of a prism's bottom face: the centres of a grid x grid mesh of its
    bounding box that fall inside the outline (static numpy)."""
    a = shape.outline
    lo, hi = a.min(axis=0), a.max(axis=0)
    u = (np.arange(grid) + 0.5) / grid
    x, y = np.meshgrid(lo[0] + u * (hi[0] - lo[0]), lo[1] + u * (hi[1] - lo[1]), indexing="ij")
    pts = np.stack([x.reshape(-1), y.reshape(-1)], 1)
    n = np.stack([np.roll(a, -1, 0)[:, 1] - a[:, 1], a[:, 0] - np.roll(a, -1, 0)[:, 0]], 1)  # outward edge normals
    inside = np.all(np.einsum("kvi,vi->kv", pts[:, None, :] - a[None], n) <= 0.0, axis=1)
    return pts[inside]


def _prism_distributed_support(model: mjx.Model, data: mjx.Data, shape: Prism, grid: int) -> FloorSupport:
    """``distributed_support`` on a prism: the points of ``prism_grid``, under the linear pressure with the corner
    contacts' load and centre of pressure (the same rule as the box's, for points that are not a centred
    rectangular grid: w_k = 1 + a . (p_k - p_mean), a = C^-1 (cop - p_mean), C the points' covariance)."""
    L = LAYOUT
    corners = floor_support(model, data)
    pts = prism_grid(shape, grid)
    mean = pts.mean(axis=0)
    c_inv = np.linalg.inv((pts - mean).T @ (pts - mean) / len(pts))
    dt_ = data.qpos.dtype
    centre = data.xpos[L.box_body]
    R = data.xmat[L.box_body]
    body = jnp.asarray(np.c_[pts, np.full(len(pts), -0.5 * shape.height)], dt_)
    pos = centre + body @ R.T
    n_tot = jnp.sum(corners.normal_force)
    rel = (corners.pos - centre) @ R  # world -> body
    cop = corners.normal_force @ rel[:, :2] / jnp.maximum(n_tot, 1e-12)
    w = 1.0 + jnp.asarray(pts - mean, dt_) @ (jnp.asarray(c_inv, dt_) @ (cop - jnp.asarray(mean, dt_)))
    w = jnp.maximum(w, 0.0)
    load = n_tot * w / jnp.maximum(jnp.sum(w), 1e-12)
    return FloorSupport(pos, load, load > 0)


def support_points(model: mjx.Model, data: mjx.Data, sup: Support = CORNERS) -> FloorSupport:
    """The points where the floor's friction acts, and their normal loads (``Support``)."""
    if sup.kind == "corners":
        return floor_support(model, data)
    if sup.kind == "distributed":
        return distributed_support(model, data, sup.grid)
    raise ValueError(f"unknown support {sup.kind!r}; choose one of {list(SUPPORTS)}")


def mu_floor(model: mjx.Model):
    """The box-floor Coulomb coefficient (stored in the box geom's friction[0])."""
    return model.geom_friction[LAYOUT.box_geom, 0]


def friction_eps(model: mjx.Model):
    """Slip speed (m/s) below which the floor friction is regularized (viscous).

    A prism's is raised by max(1, R^2 / (3 k^2)) (R its largest vertex radius, k its polar radius of gyration):
    its yaw mode on its corners has a rate of at most mu_f g R^2 / (k^2 eps), which for a box (R^2 = 3 k^2) is the
    3 mu_f g / eps of ``floor_friction``, so no prism's is faster than the box's (a triangle's: 4/3 times eps).
    """
    g = -model.opt.gravity[2]
    eps = FRICTION_EPS_FACTOR * mu_floor(model) * g * model.opt.timestep
    shape = prism(model)
    if shape is None:
        return eps
    r2 = float(np.max(np.sum(shape.outline**2, axis=1)))
    return eps * max(1.0, r2 / (3.0 * shape.k2))


def floor_friction(model: mjx.Model, data: mjx.Data, sup: Support = CORNERS):
    """(6,) force and torque on the box (world frame, at its centre of mass) from Coulomb floor friction.

    At each support point (``support_points``: by default MJX's corner contacts), friction
    -mu_f N_i v_i / sqrt(|v_i|^2 + eps^2), with v_i the horizontal velocity of the box's material
    point there and N_i its normal load from the latest solve.  eps = FRICTION_EPS_FACTOR mu_f g dt
    keeps explicit Euler stable for the yaw mode (whose friction rate is 3 mu_f g / eps for any
    rectangle on its 4 corners, and about mu_f g / eps on a uniform distributed support).
    """
    pts = support_points(model, data, sup)
    mu = mu_floor(model)
    eps = friction_eps(model)
    com = data.xipos[LAYOUT.box_body]

    def one(p, n):
        v = _box_point_velocity(data, p)
        v = v.at[2].set(0.0)
        f = -mu * n * v / jnp.sqrt(v @ v + eps * eps)
        return f, jnp.cross(p - com, f)

    f, tq = jax.vmap(one)(pts.pos, pts.normal_force)
    return jnp.concatenate([jnp.sum(f, 0), jnp.sum(tq, 0)])


# ----------------------------------------------------------------------------
# stepping
# ----------------------------------------------------------------------------


class StepInfo(NamedTuple):
    """Over the n_substeps of one step call, per robot (2,) unless noted.

    in_contact       in contact at every substep
    contact_frac     fraction of the substeps in contact (a sliding bumper flickers: docs/mjx_plant.md)
    max_penetration  m
    max_lateral      m/s, the largest |lateral speed| of each robot (its non-holonomic slip)
    finite           () the state stayed finite
    """

    in_contact: jax.Array
    contact_frac: jax.Array
    max_penetration: jax.Array
    max_lateral: jax.Array
    finite: jax.Array


def _forward_targets(data):
    """(2,) the robots' current forward-speed targets: the last ctrl along each heading."""
    h = robot_poses(data)[:, 2]
    return jnp.stack([data.ctrl[a : a + 2] @ direction(h[i]) for i, a in enumerate(LAYOUT.robot_act)])


def _ctrl(model, data, speed, turn, max_accel):
    L = LAYOUT
    vmax, wmax = limits(model)
    v = jnp.clip(speed, -vmax, vmax)
    w = jnp.clip(turn, -wmax, wmax)
    if max_accel is not None:
        prev = _forward_targets(data)
        dv = max_accel * model.opt.timestep
        v = jnp.clip(v, prev - dv, prev + dv)
    # Heading lead: the explicit servo makes the velocity follow its target as
    # v+ = v + beta (target - v), beta = dt B / M (1 here: deadbeat); a target turning at
    # w then lags by w M / B.  Aiming the target that far ahead cancels the lag.
    mass = model.body_mass[L.robot_bodies[0]]
    gain = model.actuator_gainprm[L.robot_act[0], 0]
    h = robot_poses(data)[:, 2] + w * (mass / gain)
    vw = v[:, None] * direction(h)  # (2, 2) world velocity along the heading
    ctrl = jnp.zeros(model.nu, data.qpos.dtype)
    for i in range(2):
        a = L.robot_act[i]
        ctrl = ctrl.at[a : a + 3].set(jnp.concatenate([vw[i], w[i : i + 1]]))
    return ctrl


def physics_step(model: mjx.Model, data: mjx.Data, speed, turn, max_accel=None, sup: Support = CORNERS) -> mjx.Data:
    """One physics step: robot commands to motor targets, floor friction (at ``sup``), ``mjx.step``."""
    data = data.replace(
        ctrl=_ctrl(model, data, speed, turn, max_accel),
        xfrc_applied=data.xfrc_applied.at[LAYOUT.box_body].set(floor_friction(model, data, sup)),
    )
    return mjx_step(model, data)


def step(model: mjx.Model, data: mjx.Data, speed, turn, n_substeps: int, max_accel=DEFAULT_MAX_ACCEL, sup: Support = CORNERS):
    """Apply robot commands speed (2,) m/s and turn (2,) rad/s for n_substeps physics steps.

    Both speeds are scaled by one factor into the model's limits (``limits``;
    their ratio sets the object's turn).  The forward speed targets move
    linearly over the substeps from their previous values to the command (a
    first-order hold), the pair by one factor so that the faster change is at
    most max_accel (m/s^2; None: no limit, the command applies at once): a step in the command is no impact,
    and the pushed box sees a smooth acceleration.  Each substep turns the
    targets into the motors' world velocity targets along the robot's heading
    (with the servo-lag lead of ``_ctrl``), so the servo drives the lateral
    velocity to zero.  Speeds may be negative (a robot backing away from
    its face).  ``sup``: where the floor friction acts (``Support``; the
    corners by default).  Returns (data, StepInfo).
    """
    speed = jnp.asarray(speed, data.qpos.dtype)
    turn = jnp.asarray(turn, data.qpos.dtype)
    vmax, _ = limits(model)
    # One factor for both robots, in the limit and in the ramp: the ratio of
    # the two speeds is what turns the object (27), so neither may distort it.
    speed = speed * jnp.minimum(1.0, vmax / jnp.maximum(jnp.max(jnp.abs(speed)), 1e-12))
    if max_accel is None:
        targets = jnp.broadcast_to(speed, (n_substeps, 2))
    else:
        prev = _forward_targets(data)
        span = max_accel * model.opt.timestep * n_substeps
        dv = speed - prev
        dv = dv * jnp.minimum(1.0, span / jnp.maximum(jnp.max(jnp.abs(dv)), 1e-12))
        frac = (jnp.arange(n_substeps, dtype=speed.dtype) + 1) / n_substeps
        targets = prev + frac[:, None] * dv

    def sub(d, v):
        d = physics_step(model, d, v, turn, sup=sup)
        ci = contact_info(model, d)
        lat = jnp.abs(robot_velocities(d)[:, 1])
        return d, (ci.in_contact, ci.penetration, lat, is_finite(d))

    data, (inc, pen, lat, fin) = jax.lax.scan(sub, data, targets)
    return data, StepInfo(jnp.all(inc, 0), jnp.mean(inc.astype(pen.dtype), 0), jnp.max(pen, 0), jnp.max(lat, 0), jnp.all(fin))
