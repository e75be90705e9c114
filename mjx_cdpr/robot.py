"""The CDPR MuJoCo model: composition, the index of ids and addresses, and resets.

Public API (names are stable; the env builds on them):

- ``OBJECT_NAMES``: the eight object categories, in order (apple .. plate); ``config.OBJECT_NAMES``.
- ``PARK_POSITIONS``: float (8, 3) body-origin positions where inactive objects hover (gravity-
  compensated, touching nothing) behind the overview camera (y = -6), outside every camera's view.
- ``object_gravcomp(index, body_gravcomp, present)``: the model's ``body_gravcomp`` with compensation
  off for the objects a scene uses (they fall and rest on the table) and on for the parked ones.
- ``DEFAULT_TIMESTEP`` (0.01 s, ``implicitfast``; ``config.DEFAULT_TIMESTEP``): 5 physics substeps per
  0.05 s control tick.
- ``build_model(config=None, *, timestep=None, integrator=None, iterations=None, ls_iterations=None,
  object_collisions=None, assets_dir=None) -> (mujoco.MjModel, ModelIndex)``: robot + table + cameras +
  lights + all eight objects (each a free body, parked), from the asset set ``config.objects`` ("scans", YCB
  scans, when ``config`` has none; "proxies", the hand-made meshes; see ``config.OBJECT_SETS``). The physics
  settings are the EnvConfig fields ``config.PHYSICS_FIELDS`` (``timestep``, ``integrator``,
  ``solver_iterations``, ``ls_iterations``, ``object_collisions``), read from ``config`` (an ``EnvConfig``,
  or any object with some of them: a missing one keeps EnvConfig's default); a keyword given here wins
  (``iterations`` sets ``solver_iterations``), and the result is checked by ``config.validate_physics``.
  ``solver_iterations`` / ``ls_iterations`` None keep MuJoCo's own counts; ``object_collisions=False``
  drops object-object contacts (objects still touch the table, the floor and the gripper).
- ``ModelIndex``: frozen dataclass of python ints / floats / numpy arrays (ids, qpos/qvel addresses,
  cable geometry, workspace facts). Hashable by identity, so it can be a static jit argument.
- ``reset_qpos(index, ee_pos, ee_yaw, object_pos) -> (qpos, ctrl)``: pure JAX reset: EE base at
  ``ee_pos`` (upright, tool yaw ``ee_yaw``, gripper open), objects at ``object_pos`` (body origins, (8, 3);
  use ``index.object_rest_z`` for "on the table" heights or ``PARK_POSITIONS``), sliders pre-loaded so each
  cable sits exactly at its length limit.
- ``ee_yaw(index, qpos)``: tool yaw (base yaw + hinge angle) from ``qpos``.

Cable lengths, directions and tensions over the ModelIndex's cable geometry are in ``mjx_cdpr.cables``.

Contacts: only a scene's active objects touch anything (the table, each other, the gripper): at most
about 12 contacts per world (a box proxy makes 4, a sphere 1) plus the gripper's; 48 contacts / 256
constraint rows per world are ample for MJX-Warp's buffers.

Conventions: the "EE position" is the EE base body origin; the cables attach ``index.attach_offset``
(0.08 m) above it at the site ``topcenter``. The gripper opening is the finger joint position
(0 closed .. 0.03 open, per finger). Tendon length = cable length + ``cable_const`` +
``slider_dl_dq`` * slider position, with ``slider_dl_dq`` == 1 by construction (each winch slides along
its cable's horizontal exit line).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjx_cdpr.cables import NUM_CABLES, cable_geometry, taut_slider_positions
from mjx_cdpr.config import (
    DEFAULT_TIMESTEP,  # noqa: F401 -- robot.DEFAULT_TIMESTEP, the model default
    INTEGRATORS,
    OBJECT_NAMES,
    OBJECT_SETS,
    PHYSICS_FIELDS,
    VIEWS,
    EnvConfig,
    substeps,
    validate_physics,
)

ASSETS_DIR = Path(__file__).resolve().parent.parent / "assets"
ROBOT_XML = "cdpr.xml"
OBJECT_PREFIX = "obj/"
GRIPPER_OPEN = 0.03
GRIPPER_CLOSED = 0.0

# Inactive objects hover 0.3 m above the floor 6 m behind the overview camera (which sits at y = -1.3
# looking towards +y), 0.5 m apart. Every object body is gravity-compensated in the model, so a parked one
# stays put without touching anything (no contacts, no constraint rows); the env switches compensation
# off for a scene's active objects (`object_gravcomp`). Body origins are the objects' resting bottoms.
PARK_HEIGHT = 0.3
PARK_POSITIONS = np.array([[-1.75 + 0.5 * i, -6.0, PARK_HEIGHT] for i in range(len(OBJECT_NAMES))])

_INTEGRATORS = {name: getattr(mujoco.mjtIntegrator, f"mjINT_{name.upper()}") for name in INTEGRATORS}


@dataclasses.dataclass(frozen=True, eq=False)
class ModelIndex:
    """Ids, addresses and geometry of one built model. All fields are python scalars/tuples or numpy."""

    # sizes / timing
    nq: int
    nv: int
    nu: int
    timestep: float
    gravity: float  # magnitude of gravity (along -z), m/s^2
    qpos0: np.ndarray  # (nq,) model default qpos (objects parked)
    # cables / winches
    tendon_ids: np.ndarray  # (4,)
    slider_joint_ids: np.ndarray  # (4,)
    slider_qpos_adr: np.ndarray  # (4,)
    slider_dof_adr: np.ndarray  # (4,)
    slider_act_ids: np.ndarray  # (4,)
    slider_ctrl_range: np.ndarray  # (4, 2)
    slider_kp: np.ndarray  # (4,) servo stiffness of each winch (N/m)
    slider_kv: np.ndarray  # (4,) servo damping of each winch (N s/m)
    slider_damping: np.ndarray  # (4,) joint damping of each winch slider (N s/m)
    slider_mass: np.ndarray  # (4,) moving mass of each winch slider (kg, incl. armature)
    cable_max_length: np.ndarray  # (4,) tendon upper length limit (4.235)
    cable_const: np.ndarray  # (4,) tendon length not on the EE side and not slider travel
    slider_dl_dq: np.ndarray  # (4,) d(tendon length)/d(slider position), == 1
    pulley_pos: np.ndarray  # (4, 3) top pulley centres
    pulley_mat: np.ndarray  # (4, 3, 3) top pulley frames (columns = local axes; z = cylinder axis)
    pulley_radius: np.ndarray  # (4,)
    pulley_side: np.ndarray  # (4, 3) top pulley sidesite positions (choose the wrap side)
    cable_mid: np.ndarray  # (4, 3) mid-height site of each cable (end of its EE-side length)
    anchors: np.ndarray  # (4, 3) top pulley contact points for the EE at its XML pose (0, 0, 0.4)
    attach_offset: np.ndarray  # (3,) topcenter site in the EE base frame
    # end effector
    ee_body_id: int
    ee_joint_id: int
    ee_qpos_adr: int  # free joint: pos at [adr:adr+3], quat at [adr+3:adr+7]
    ee_qvel_adr: int
    ee_mass: float  # total mass hanging on the cables (EE subtree)
    ee_damping: float  # translational damping of the EE free joint (N s/m)
    topcenter_site_id: int
    gripper_site_id: int
    yaw_joint_id: int
    yaw_qpos_adr: int
    yaw_dof_adr: int
    yaw_act_id: int
    yaw_range: np.ndarray  # (2,) rad
    stabiliser_qpos_adr: int  # ball joint quat at [adr:adr+4]
    gripper_joint_ids: np.ndarray  # (2,) right (actuated), left (coupled)
    gripper_qpos_adr: np.ndarray  # (2,)
    gripper_act_id: int
    gripper_open: float
    gripper_closed: float
    ee_bottom_clearance: float  # EE base origin height above the lowest EE geom point
    ee_geom_ids: np.ndarray  # visual geoms of the robot EE
    # objects
    object_names: tuple
    object_body_ids: np.ndarray  # (8,)
    object_joint_ids: np.ndarray  # (8,)
    object_qpos_adr: np.ndarray  # (8,) free joint pos at [adr:adr+3], quat at [adr+3:adr+7]
    object_qvel_adr: np.ndarray  # (8,)
    object_geom_ids: tuple  # 8 numpy arrays: every visual geom of each object
    object_main_geom_ids: np.ndarray  # (8,) the main body ("skin") geom of each object
    object_collision_geom_ids: np.ndarray  # (8,) the collision proxy of each object
    object_rest_z: np.ndarray  # (8,) body-origin z that rests an upright object on the table
    object_radius: np.ndarray  # (8,) horizontal radius of each object's collision proxy
    park_positions: np.ndarray  # (8, 3) == PARK_POSITIONS
    # world
    table_geom_id: int
    floor_geom_id: int
    table_top: float  # z of the table surface
    table_half_size: np.ndarray  # (2,) table half extents in x, y
    overview_cam_id: int
    wrist_cam_id: int
    camera_names: tuple  # ("overview", "wrist") in camera-id order
    light_ids: np.ndarray  # (nlight,)

    @property
    def n_objects(self) -> int:
        return len(self.object_names)

    def n_substeps(self, ctrl_dt: float) -> int:
        """Physics substeps per control tick; raises if ``ctrl_dt`` is not a multiple of the timestep."""
        return substeps(ctrl_dt, self.timestep)


# ----------------------------------------------------------------------------------------------
# model composition


def _require(path: Path, what: str) -> Path:
    if not path.is_file():
        raise FileNotFoundError(f"missing CDPR asset file ({what}): {path}")
    return path


def _physics(config: Any, given: dict[str, Any]) -> dict[str, Any]:
    """The PHYSICS_FIELDS: a ``given`` value (not None) over ``config``'s field over EnvConfig's default."""
    settings = {}
    for name in PHYSICS_FIELDS:
        value = given[name]
        if value is None:
            value = getattr(config, name, None)  # an EnvConfig has every field; a stand-in may have some
        settings[name] = getattr(EnvConfig, name) if value is None else value
    if isinstance(settings["timestep"], int):
        settings["timestep"] = float(settings["timestep"])
    if isinstance(settings["integrator"], str):
        settings["integrator"] = settings["integrator"].lower()
    validate_physics(**settings, owner="build_model")
    return settings


def build_spec(
    assets_dir: os.PathLike | None = None, object_collisions: bool = True, objects: str = "scans"
) -> mujoco.MjSpec:
    """The robot spec with all eight objects of the asset set ``objects`` (a key of ``config.OBJECT_SETS``)
    attached (parked). Raises FileNotFoundError on missing files."""
    if objects not in OBJECT_SETS:
        raise ValueError(f"objects={objects!r} is invalid: must be one of {tuple(OBJECT_SETS)}")
    assets = Path(assets_dir) if assets_dir is not None else ASSETS_DIR
    spec = mujoco.MjSpec.from_file(str(_require(assets / ROBOT_XML, "robot MJCF")))
    for name, park in zip(OBJECT_NAMES, PARK_POSITIONS):
        obj_xml = _require(assets / OBJECT_SETS[objects] / f"{name}.xml", f"object MJCF '{name}'")
        child = mujoco.MjSpec.from_file(str(obj_xml))
        for mesh in child.meshes:  # resolve mesh files against the object's own folder
            mesh_path = obj_xml.parent / (child.meshdir or "") / mesh.file
            mesh.file = str(_require(mesh_path.resolve(), f"mesh of object '{name}'"))
        if not object_collisions:  # objects still touch the world and the gripper, not each other
            for geom in child.geoms:
                if geom.contype & 2:
                    geom.conaffinity = geom.conaffinity & ~2
        for body in child.bodies:
            if body.name != "world":
                body.gravcomp = 1.0  # parked by default; see PARK_POSITIONS
        frame = spec.worldbody.add_frame(pos=park)
        spec.attach(child, frame=frame, prefix=OBJECT_PREFIX)
    return spec


def place_cameras(spec: mujoco.MjSpec, views: str) -> None:
    """Moves the spec's cameras to the layout ``config.VIEWS[views]`` (in their parent frames)."""
    if views not in VIEWS:
        raise ValueError(f"views={views!r} is invalid: must be one of {tuple(VIEWS)}")
    for name, view in (VIEWS[views] or {}).items():
        camera = spec.camera(name)
        camera.pos, camera.quat, camera.fovy = list(view.pos), list(view.quat), view.fovy
        camera.alt.xyaxes = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0]  # the XML's orientation gives way to quat
        camera.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT


def build_model(
    config: EnvConfig | Any = None,
    *,
    timestep: float | None = None,
    integrator: str | None = None,
    iterations: int | None = None,
    ls_iterations: int | None = None,
    object_collisions: bool | None = None,
    assets_dir: os.PathLike | None = None,
) -> tuple[mujoco.MjModel, ModelIndex]:
    """Compose robot + objects and compile. See the module docstring."""
    given = dict(
        timestep=timestep,
        integrator=integrator,
        solver_iterations=iterations,
        ls_iterations=ls_iterations,
        object_collisions=object_collisions,
    )
    physics = _physics(config, given)
    objects = getattr(config, "objects", EnvConfig.objects)
    spec = build_spec(assets_dir, object_collisions=physics["object_collisions"], objects=objects)
    spec.option.timestep = physics["timestep"]
    spec.option.integrator = _INTEGRATORS[physics["integrator"]]
    if physics["solver_iterations"] is not None:
        spec.option.iterations = physics["solver_iterations"]
    if physics["ls_iterations"] is not None:
        spec.option.ls_iterations = physics["ls_iterations"]
    place_cameras(spec, getattr(config, "views", "paper"))
    m = spec.compile()
    return m, make_index(m)


def _id(m: mujoco.MjModel, obj: mujoco.mjtObj, name: str) -> int:
    i = mujoco.mj_name2id(m, obj, name)
    if i < 0:
        raise KeyError(f"model has no {obj.name[5:].lower()} named {name!r}")
    return int(i)


def make_index(m: mujoco.MjModel) -> ModelIndex:
    """Read ids, addresses and cable geometry off a compiled CDPR model."""
    J, B, G, S, T, A, C = (
        mujoco.mjtObj.mjOBJ_JOINT,
        mujoco.mjtObj.mjOBJ_BODY,
        mujoco.mjtObj.mjOBJ_GEOM,
        mujoco.mjtObj.mjOBJ_SITE,
        mujoco.mjtObj.mjOBJ_TENDON,
        mujoco.mjtObj.mjOBJ_ACTUATOR,
        mujoco.mjtObj.mjOBJ_CAMERA,
    )
    i4 = range(NUM_CABLES)
    tendon_ids = np.array([_id(m, T, f"cable{i}") for i in i4])
    slider_j = np.array([_id(m, J, f"winch{i}") for i in i4])
    slider_act = np.array([_id(m, A, f"winch{i}") for i in i4])
    rotor = np.array([_id(m, G, f"rotor{i}") for i in i4])
    ee_body = _id(m, B, "ee")
    ee_joint = _id(m, J, "ee_free")
    yaw_j = _id(m, J, "ee_yaw")
    grip_j = np.array([_id(m, J, "finger_right"), _id(m, J, "finger_left")])
    obj_body = np.array([_id(m, B, OBJECT_PREFIX + n) for n in OBJECT_NAMES])
    obj_joint = np.array([_id(m, J, f"{OBJECT_PREFIX}{n}_free") for n in OBJECT_NAMES])
    topcenter = _id(m, S, "topcenter")

    # Geometry at the default pose (EE at its XML position, sliders at 0).
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    attach_offset = d.site_xpos[topcenter] - d.xpos[ee_body]
    pulley_pos = d.geom_xpos[rotor].copy()
    pulley_mat = d.geom_xmat[rotor].reshape(NUM_CABLES, 3, 3).copy()
    pulley_side = np.array([d.site_xpos[_id(m, S, f"rotor{i}_side")] for i in i4])
    cable_mid = np.array([d.site_xpos[_id(m, S, f"cable{i}_mid")] for i in i4])
    radius = m.geom_size[rotor, 0].copy()
    geo = dict(
        pulley_pos=pulley_pos, pulley_mat=pulley_mat, pulley_radius=radius, pulley_side=pulley_side, cable_mid=cable_mid
    )
    ee_side, w0, _ = cable_geometry(geo, d.site_xpos[topcenter], xp=np)
    slider_q = d.qpos[m.jnt_qposadr[slider_j]]
    cable_const = d.ten_length[tendon_ids] - ee_side - slider_q
    # d(tendon length)/d(slider q), by finite difference
    eps = 1e-4
    d2 = mujoco.MjData(m)
    d2.qpos[:] = d.qpos
    d2.qpos[m.jnt_qposadr[slider_j]] += eps
    mujoco.mj_forward(m, d2)
    dl_dq = (d2.ten_length[tendon_ids] - d.ten_length[tendon_ids]) / eps

    # EE geometry: lowest point of the EE's geoms (AABBs in the default upright pose)
    ee_bodies = [b for b in range(m.nbody) if _is_descendant(m, b, ee_body)]
    ee_geoms = np.array([g for g in range(m.ngeom) if m.geom_bodyid[g] in ee_bodies])
    lowest = min(_geom_world_aabb(m, d, g)[0][2] for g in ee_geoms)
    ee_bottom = float(d.xpos[ee_body][2] - lowest)
    ee_mass = float(m.body_subtreemass[ee_body])

    # objects
    obj_geoms, main_geoms, coll_geoms, rest_z, obj_radius = [], [], [], [], []
    table = _id(m, G, "table")
    table_top = float(m.geom_pos[table][2] + m.geom_size[table][2])
    for n, b in zip(OBJECT_NAMES, obj_body):
        gs = np.array([g for g in range(m.ngeom) if m.geom_bodyid[g] == b])
        vis = np.array([g for g in gs if m.geom_group[g] <= 2])
        col = [g for g in gs if m.geom_contype[g] != 0]
        if len(col) != 1:
            raise ValueError(f"object {n!r} must have exactly one collision geom, has {len(col)}")
        obj_geoms.append(vis)
        main_geoms.append(_id(m, G, f"{OBJECT_PREFIX}{n}_body"))
        coll_geoms.append(col[0])
        lo, hi = _geom_world_aabb(m, d, col[0])
        rest_z.append(table_top + (d.xpos[b][2] - lo[2]))
        obj_radius.append(0.5 * max(hi[0] - lo[0], hi[1] - lo[1]))

    yaw_act = _id(m, A, "yaw")
    anchors = np.asarray(w0)
    idx = ModelIndex(
        nq=m.nq,
        nv=m.nv,
        nu=m.nu,
        timestep=float(m.opt.timestep),
        gravity=float(-m.opt.gravity[2]),
        qpos0=m.qpos0.copy(),
        tendon_ids=tendon_ids,
        slider_joint_ids=slider_j,
        slider_qpos_adr=m.jnt_qposadr[slider_j].copy(),
        slider_dof_adr=m.jnt_dofadr[slider_j].copy(),
        slider_act_ids=slider_act,
        slider_ctrl_range=m.actuator_ctrlrange[slider_act].copy(),
        slider_kp=m.actuator_gainprm[slider_act, 0].copy(),
        slider_kv=-m.actuator_biasprm[slider_act, 2].copy(),
        slider_damping=m.dof_damping[m.jnt_dofadr[slider_j]].copy(),
        slider_mass=(m.body_mass[m.jnt_bodyid[slider_j]] + m.dof_armature[m.jnt_dofadr[slider_j]]).copy(),
        cable_max_length=m.tendon_range[tendon_ids, 1].copy(),
        cable_const=cable_const,
        slider_dl_dq=dl_dq,
        **geo,
        anchors=anchors,
        attach_offset=attach_offset,
        ee_body_id=ee_body,
        ee_joint_id=ee_joint,
        ee_qpos_adr=int(m.jnt_qposadr[ee_joint]),
        ee_qvel_adr=int(m.jnt_dofadr[ee_joint]),
        ee_mass=ee_mass,
        ee_damping=float(m.dof_damping[m.jnt_dofadr[ee_joint]]),
        topcenter_site_id=topcenter,
        gripper_site_id=_id(m, S, "gripper_center"),
        yaw_joint_id=yaw_j,
        yaw_qpos_adr=int(m.jnt_qposadr[yaw_j]),
        yaw_dof_adr=int(m.jnt_dofadr[yaw_j]),
        yaw_act_id=yaw_act,
        yaw_range=m.jnt_range[yaw_j].copy(),
        stabiliser_qpos_adr=int(m.jnt_qposadr[_id(m, J, "ee_stabiliser")]),
        gripper_joint_ids=grip_j,
        gripper_qpos_adr=m.jnt_qposadr[grip_j].copy(),
        gripper_act_id=_id(m, A, "gripper"),
        gripper_open=GRIPPER_OPEN,
        gripper_closed=GRIPPER_CLOSED,
        ee_bottom_clearance=ee_bottom,
        ee_geom_ids=np.array([g for g in ee_geoms if m.geom_group[g] <= 2]),
        object_names=OBJECT_NAMES,
        object_body_ids=obj_body,
        object_joint_ids=obj_joint,
        object_qpos_adr=m.jnt_qposadr[obj_joint].copy(),
        object_qvel_adr=m.jnt_dofadr[obj_joint].copy(),
        object_geom_ids=tuple(obj_geoms),
        object_main_geom_ids=np.array(main_geoms),
        object_collision_geom_ids=np.array(coll_geoms),
        object_rest_z=np.array(rest_z),
        object_radius=np.array(obj_radius),
        park_positions=PARK_POSITIONS.copy(),
        table_geom_id=table,
        floor_geom_id=_id(m, G, "floor"),
        table_top=table_top,
        table_half_size=m.geom_size[table][:2].copy(),
        overview_cam_id=_id(m, C, "overview"),
        wrist_cam_id=_id(m, C, "wrist"),
        camera_names=tuple(m.camera(i).name for i in range(m.ncam)),
        light_ids=np.arange(m.nlight),
    )
    return idx


def _is_descendant(m: mujoco.MjModel, body: int, ancestor: int) -> bool:
    while body > 0:
        if body == ancestor:
            return True
        body = m.body_parentid[body]
    return ancestor == 0


def _geom_world_aabb(m: mujoco.MjModel, d: mujoco.MjData, g: int) -> tuple[np.ndarray, np.ndarray]:
    """World axis-aligned bounding box of a geom (from its local AABB and pose)."""
    centre, half = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
    mat = d.geom_xmat[g].reshape(3, 3)
    c = d.geom_xpos[g] + mat @ centre
    h = np.abs(mat) @ half
    return c - h, c + h


# ----------------------------------------------------------------------------------------------
# resets


def object_gravcomp(index: ModelIndex, body_gravcomp: jax.Array, present: jax.Array) -> jax.Array:
    """body_gravcomp (nbody,) with the present objects (bool (8,)) under gravity and the parked ones held."""
    held = 1.0 - jnp.asarray(present, jnp.asarray(body_gravcomp).dtype)
    return jnp.asarray(body_gravcomp).at[jnp.asarray(index.object_body_ids)].set(held)


def reset_qpos(
    index: ModelIndex, ee_pos: jax.Array, ee_yaw: jax.Array, object_pos: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """(qpos, ctrl) for an EE at ``ee_pos`` with tool yaw ``ee_yaw`` and objects at ``object_pos`` (8, 3).

    Orientations are upright (identity quaternions), the gripper is open and each winch slider sits
    exactly where its tendon reaches the length limit (taut). ``ctrl`` holds the sliders, yaw and gripper
    where they are.
    """
    ee_pos = jnp.asarray(ee_pos, jnp.float32)
    object_pos = jnp.asarray(object_pos, jnp.float32)
    qpos = jnp.asarray(index.qpos0, jnp.float32)
    quat = jnp.array([1.0, 0.0, 0.0, 0.0], jnp.float32)
    a = index.ee_qpos_adr
    qpos = qpos.at[a : a + 3].set(ee_pos).at[a + 3 : a + 7].set(quat)
    qpos = qpos.at[index.yaw_qpos_adr].set(ee_yaw)
    s = index.stabiliser_qpos_adr
    qpos = qpos.at[s : s + 4].set(quat)
    qpos = qpos.at[index.gripper_qpos_adr].set(index.gripper_open)
    adr = index.object_qpos_adr[:, None]
    qpos = qpos.at[adr + np.arange(3)].set(object_pos)
    qpos = qpos.at[adr + np.arange(3, 7)].set(jnp.broadcast_to(quat, (index.n_objects, 4)))
    sliders = taut_slider_positions(index, ee_pos).astype(jnp.float32)
    qpos = qpos.at[index.slider_qpos_adr].set(sliders)
    ctrl = jnp.zeros(index.nu, jnp.float32)
    ctrl = ctrl.at[index.slider_act_ids].set(sliders)
    ctrl = ctrl.at[index.yaw_act_id].set(ee_yaw)
    ctrl = ctrl.at[index.gripper_act_id].set(index.gripper_open)
    return qpos, ctrl


def ee_yaw(index: ModelIndex, qpos: jax.Array) -> jax.Array:
    """Tool yaw (rad): yaw of the EE base quaternion plus the yaw hinge angle, wrapped to [-pi, pi)."""
    a = index.ee_qpos_adr
    w, x, y, z = (qpos[a + 3 + i] for i in range(4))
    base = jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    yaw = base + qpos[index.yaw_qpos_adr]
    return jnp.mod(yaw + jnp.pi, 2 * jnp.pi) - jnp.pi
