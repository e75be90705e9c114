"""The CDPR model: composition, MJX compatibility, MJX-vs-C agreement, cable geometry, resets,
timestep stability and asset errors. CPU only."""

import shutil
from pathlib import Path

import cdpr_scenarios as sc
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_cdpr import actions, cables, robot, scenes
from mjx_cdpr.config import EnvConfig

MJX_JAX_COLLIDERS = {
    int(t)
    for t in (
        mujoco.mjtGeom.mjGEOM_SPHERE,
        mujoco.mjtGeom.mjGEOM_CAPSULE,
        mujoco.mjtGeom.mjGEOM_BOX,
        mujoco.mjtGeom.mjGEOM_ELLIPSOID,
        mujoco.mjtGeom.mjGEOM_PLANE,
    )
}


def _reset_data(m, idx, ee_pos, yaw=0.0, object_pos=None):
    d = mujoco.MjData(m)
    qpos, ctrl = robot.reset_qpos(idx, ee_pos, yaw, idx.park_positions if object_pos is None else object_pos)
    d.qpos[:] = np.asarray(qpos)
    d.ctrl[:] = np.asarray(ctrl)
    mujoco.mj_forward(m, d)
    return d


def test_model_composition(cdpr_model):
    m, idx = cdpr_model
    assert (
        idx.object_names == robot.OBJECT_NAMES == ("apple", "baseball", "bowl", "cup", "mug", "peach", "pear", "plate")
    )
    assert len(idx.object_body_ids) == 8 and len(set(idx.object_body_ids)) == 8
    for j in idx.object_joint_ids:
        assert m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE
    assert m.jnt_type[idx.ee_joint_id] == mujoco.mjtJoint.mjJNT_FREE
    assert m.nu == 6 and m.ntendon == 4 and m.neq == 1
    assert idx.camera_names == ("overview", "wrist")
    assert m.cam_fovy[idx.wrist_cam_id] == pytest.approx(60.0)
    assert len(idx.light_ids) >= 1
    # spec section 1 numbers
    np.testing.assert_allclose(idx.pulley_pos[:, 2], 1.309)
    np.testing.assert_allclose(
        idx.pulley_pos[:, :2], [(-0.535, -0.755), (0.755, -0.525), (0.535, 0.755), (-0.755, 0.525)], atol=1e-9
    )
    np.testing.assert_allclose(idx.cable_max_length, 4.235)
    np.testing.assert_allclose(idx.slider_kp, 2400)
    np.testing.assert_allclose(idx.slider_kv, 300)
    np.testing.assert_allclose(idx.slider_ctrl_range, np.tile([-4.5, 4.5], (4, 1)))
    np.testing.assert_allclose(idx.slider_mass, 2.0)
    np.testing.assert_allclose(idx.slider_damping, 5.0)
    np.testing.assert_allclose(idx.attach_offset, [0, 0, 0.08], atol=1e-12)
    assert idx.ee_mass == pytest.approx(1.2 + 0.15 + 0.35 + 0.04)
    assert idx.table_top == pytest.approx(0.15)
    assert idx.timestep == pytest.approx(robot.DEFAULT_TIMESTEP)
    assert idx.n_substeps(0.05) == 5
    with pytest.raises(ValueError):
        idx.n_substeps(0.033)


def test_overview_camera_matches_reference_free_camera(cdpr_model):
    """look-at (0, 0, 0.10), distance 1.5, azimuth 90, elevation -30 (MuJoCo's free-camera convention)."""
    m, idx = cdpr_model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    az, el = np.radians(90.0), np.radians(-30.0)
    forward = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    np.testing.assert_allclose(d.cam_xpos[idx.overview_cam_id], np.array([0, 0, 0.10]) - 1.5 * forward, atol=1e-5)
    cam_forward = -d.cam_xmat[idx.overview_cam_id].reshape(3, 3)[:, 2]
    np.testing.assert_allclose(cam_forward, forward, atol=1e-5)


def test_colliding_geoms_are_mjx_jax_pairs(cdpr_model):
    m, idx = cdpr_model
    colliding = [g for g in range(m.ngeom) if m.geom_contype[g] or m.geom_conaffinity[g]]
    assert len(colliding) <= 16  # floor, table, one proxy per object, palm + two fingers
    for g in colliding:
        assert int(m.geom_type[g]) in MJX_JAX_COLLIDERS, m.geom(g).name
    for name in [f"rotor{i}" for i in range(4)] + [f"bottom_rotor{i}" for i in range(4)]:
        g = m.geom(name).id
        assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER
        assert m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0
    for g in range(m.ngeom):  # meshes are visual-only
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
            assert m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0 and m.geom_group[g] == 2
    # the robot never collides with itself or with the world
    ee_geoms = [g for g in colliding if m.geom_bodyid[g] not in idx.object_body_ids and m.geom_bodyid[g] != 0]
    world = [idx.table_geom_id, idx.floor_geom_id]
    for a in ee_geoms:
        for b in ee_geoms + world:
            assert not (m.geom_contype[a] & m.geom_conaffinity[b] or m.geom_contype[b] & m.geom_conaffinity[a])
    # each object has exactly one collision proxy, hidden from the renderer's groups 0-2 unless visual
    for k, g in enumerate(idx.object_collision_geom_ids):
        assert m.geom_bodyid[g] == idx.object_body_ids[k]
        assert m.geom_group[g] == 3 or g in idx.object_geom_ids[k]


def _body_frame_aabb(m, g):
    """(lo, hi) of geom g in its body's frame: a mesh from its vertices, a primitive from its AABB."""
    rotation = np.zeros(9)
    mujoco.mju_quat2Mat(rotation, m.geom_quat[g])
    rotation = rotation.reshape(3, 3)
    if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
        mesh = m.geom_dataid[g]
        verts = m.mesh_vert[m.mesh_vertadr[mesh] : m.mesh_vertadr[mesh] + m.mesh_vertnum[mesh]]
        points = verts @ rotation.T + m.geom_pos[g]
        return points.min(0), points.max(0)
    centre = rotation @ m.geom_aabb[g, :3] + m.geom_pos[g]
    half = np.abs(rotation) @ m.geom_aabb[g, 3:]
    return centre - half, centre + half


def test_objects_are_ycb_scans_with_fitted_collision_primitives(cdpr_model):
    """The default objects: each one's visual body is a decimated YCB scan (assets/objects/meshes/<name>.obj, at
    real size), its one collision geom an MJX primitive whose box matches the scan's within 10 % of its extent
    (+ 2 mm) on every side, and whose bottom is the scan's (so it rests on the table as the scan shows)."""
    m, idx = cdpr_model
    spec = robot.build_spec()
    for k, name in enumerate(idx.object_names):
        main = idx.object_main_geom_ids[k]
        assert m.geom_type[main] == mujoco.mjtGeom.mjGEOM_MESH, name
        mesh_file = Path(spec.mesh(f"{robot.OBJECT_PREFIX}{name}_body").file)
        assert mesh_file == robot.ASSETS_DIR / "objects" / "meshes" / f"{name}.obj", mesh_file
        assert "YCB object" in mesh_file.read_text()[:200], name
        assert 200 <= m.mesh_facenum[m.geom_dataid[main]] <= 2500, name  # decimated for a 32-128 px renderer
        meshes = [g for g in idx.object_geom_ids[k] if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH]
        assert meshes == [main], name
        col = idx.object_collision_geom_ids[k]
        assert int(m.geom_type[col]) in MJX_JAX_COLLIDERS, name
        vis_lo, vis_hi = _body_frame_aabb(m, main)
        col_lo, col_hi = _body_frame_aabb(m, col)
        tolerance = 0.1 * (vis_hi - vis_lo) + 0.002
        assert np.all(np.abs(col_lo - vis_lo) <= tolerance), (name, col_lo, vis_lo)
        assert np.all(np.abs(col_hi - vis_hi) <= tolerance), (name, col_hi, vis_hi)
        assert abs(col_lo[2] - vis_lo[2]) < 1e-3 and abs(vis_lo[2]) < 1e-3, (name, col_lo[2], vis_lo[2])
    plate = idx.object_names.index("plate")
    width = np.subtract(*_body_frame_aabb(m, idx.object_main_geom_ids[plate])[::-1])[:2]
    np.testing.assert_allclose(width, 0.26, atol=0.01)  # real size: YCB's plate is 26 cm across
    # the scene sampler's footprints are the meshes' own (MuJoCo's principal-axes frame of a mesh does not widen them)
    footprint = scenes.layout_from_model(m, idx).footprint_radius
    assert footprint[plate] == pytest.approx(0.13, abs=0.005)
    assert footprint[idx.object_names.index("apple")] == pytest.approx(0.038, abs=0.003)


def test_proxy_objects_are_an_option():
    """EnvConfig(objects="proxies") builds the hand-made lathe meshes instead; other names are refused."""
    m, idx = robot.build_model(EnvConfig(objects="proxies", render=False, impl="jax"))
    spec = robot.build_spec(objects="proxies")
    mesh_file = Path(spec.mesh(f"{robot.OBJECT_PREFIX}pear_body").file)
    assert mesh_file == robot.ASSETS_DIR / "objects" / "proxies" / "meshes" / "pear_body.obj"
    assert m.ngeom != robot.build_model()[0].ngeom  # the proxies have extra decoration geoms (stems, rims)
    assert idx.object_rest_z == pytest.approx(idx.table_top + np.zeros(8))
    with pytest.raises(ValueError, match="objects"):
        EnvConfig(objects="ycb")
    with pytest.raises(ValueError, match="objects"):
        robot.build_spec(objects="ycb")


def test_objects_are_distinct_and_sized(cdpr_model):
    m, idx = cdpr_model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    signature = []
    for k, name in enumerate(idx.object_names):
        main = idx.object_main_geom_ids[k]
        assert main in idx.object_geom_ids[k] and m.geom_group[main] == 2
        # extent of the visual geoms
        lo = np.min([_body_frame_aabb(m, g)[0] for g in idx.object_geom_ids[k]], 0)
        hi = np.max([_body_frame_aabb(m, g)[1] for g in idx.object_geom_ids[k]], 0)
        size = hi - lo
        assert 0.05 <= np.max(size) <= 0.27, (name, size)  # the scans' real sizes: 6 cm (peach) to 26 cm (plate)
        # what tells them apart: main colour and silhouette (height / width)
        signature.append(np.concatenate([m.geom_rgba[main, :3], [size[2] / max(size[0], size[1])]]))
    signature = np.array(signature)
    gaps = np.linalg.norm(signature[:, None] - signature[None], axis=-1) + np.eye(8)
    assert gaps.min() > 0.15, gaps
    assert m.nmesh >= 8


def test_park_positions_are_outside_every_camera(cdpr_model):
    """Parked objects are behind the overview camera and outside the wrist camera's frustum for any
    EE pose in the workspace (tilted up to 30 degrees)."""
    m, idx = cdpr_model
    b = actions.workspace_bounds(idx)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    bound_r = 0.08  # bounding radius of any object
    cam = d.cam_xmat[idx.overview_cam_id].reshape(3, 3)
    for p in idx.park_positions:
        rel = cam.T @ (p - d.cam_xpos[idx.overview_cam_id])
        assert rel[2] > bound_r  # behind the camera (it looks along -z)
    half = np.radians(m.cam_fovy[idx.wrist_cam_id] / 2)
    half_diag = np.arctan(np.tan(half) * np.sqrt(2))
    rng = np.random.default_rng(0)
    for _ in range(50):
        ee = rng.uniform(b.lo, b.hi)
        dd = _reset_data(m, idx, ee, rng.uniform(-np.pi, np.pi))
        view = -dd.cam_xmat[idx.wrist_cam_id].reshape(3, 3)[:, 2]
        for p in idx.park_positions:
            v = p + [0, 0, 0.05] - dd.cam_xpos[idx.wrist_cam_id]
            angle = np.arccos(np.clip(v @ view / np.linalg.norm(v), -1, 1))
            assert angle > half_diag + np.radians(30) + np.arcsin(bound_r / np.linalg.norm(v))


def test_reset_puts_every_cable_at_its_limit(cdpr_model):
    m, idx = cdpr_model
    b = actions.workspace_bounds(idx)
    rng = np.random.default_rng(1)
    objects = idx.park_positions.copy()
    objects[:3, :2] = [(0.2, 0.1), (-0.2, 0.0), (0.0, -0.25)]
    objects[:3, 2] = idx.object_rest_z[:3]
    for _ in range(100):
        ee = rng.uniform(b.lo, b.hi)
        yaw = rng.uniform(-np.pi, np.pi)
        d = _reset_data(m, idx, ee, yaw, objects)
        np.testing.assert_allclose(d.ten_length, idx.cable_max_length, atol=2e-6)
        np.testing.assert_allclose(d.xpos[idx.ee_body_id], ee, atol=1e-6)
        np.testing.assert_allclose(d.site_xpos[idx.topcenter_site_id], ee + idx.attach_offset, atol=1e-6)
        assert float(robot.ee_yaw(idx, jnp.asarray(d.qpos))) == pytest.approx(yaw, abs=1e-5)
        np.testing.assert_allclose(d.xpos[idx.object_body_ids], objects, atol=1e-6)
        np.testing.assert_allclose(d.qpos[idx.gripper_qpos_adr], idx.gripper_open, atol=1e-7)
        np.testing.assert_allclose(d.ctrl[idx.slider_act_ids], d.qpos[idx.slider_qpos_adr], atol=1e-6)


def test_cable_model_matches_mujoco_wrapping(cdpr_model):
    """cables.cable_lengths reproduces MuJoCo's wrapped tendon length exactly (EE anywhere, tilted)."""
    m, idx = cdpr_model
    rng = np.random.default_rng(2)
    d = mujoco.MjData(m)
    for _ in range(200):
        d.qpos[:] = m.qpos0
        a = idx.ee_qpos_adr
        d.qpos[a : a + 3] = rng.uniform([-0.6, -0.6, 0.2], [0.6, 0.6, 0.9])
        quat = rng.normal(size=4) * [4, 1, 1, 1]
        d.qpos[a + 3 : a + 7] = quat / np.linalg.norm(quat)
        d.qpos[idx.slider_qpos_adr] = rng.uniform(-1, 1, 4)
        mujoco.mj_forward(m, d)
        attach = d.site_xpos[idx.topcenter_site_id]
        model_len = np.asarray(cables.cable_lengths(idx, jnp.asarray(attach, jnp.float32)))
        np.testing.assert_allclose(np.asarray(cables.measured_cable_lengths(idx, d)), model_len, atol=3e-6)
        # first-order model: distance to the pulley contact point differs by the wrap (< 5 cm)
        assert np.all(np.abs(np.linalg.norm(idx.anchors - attach, axis=1) - model_len) < 0.75)
    np.testing.assert_allclose(idx.slider_dl_dq, 1.0, atol=1e-6)


def test_static_tensions_hold_the_ee_everywhere(cdpr_model):
    _, idx = cdpr_model
    b = actions.workspace_bounds(idx)
    p = np.random.default_rng(3).uniform(b.lo, b.hi, (5000, 3))
    corners = np.array([[x, y, z] for x in (b.lo[0], b.hi[0]) for y in (b.lo[1], b.hi[1]) for z in (b.lo[2], b.hi[2])])
    p = jnp.asarray(np.concatenate([p, corners]), jnp.float32)
    t = cables.static_tensions(idx, p)
    u = cables.cable_directions(idx, p + idx.attach_offset)
    net = np.asarray(jnp.einsum("nci,nc->ni", u, t))
    np.testing.assert_allclose(net, np.tile([0, 0, idx.ee_mass * idx.gravity], (len(p), 1)), atol=1e-3)
    assert float(t.min()) > 2.0  # every cable carries > 2 N at rest anywhere in the workspace


def test_objects_rest_on_the_table(cdpr_model):
    """All eight objects placed on the table stay put while the robot holds still (2 s, C MuJoCo)."""
    m, idx = cdpr_model
    objects = np.array([[-0.3 + 0.2 * (k % 4), -0.15 + 0.3 * (k // 4), idx.object_rest_z[k]] for k in range(8)])
    ee = np.array([0.0, 0.0, 0.45])
    T = 40
    _, qpos, ten, ee_trace = sc.c_closed_loop(
        m, idx, ee, objects, np.tile(ee, (T, 1)), np.zeros(T), np.zeros(T), idx.n_substeps(0.05)
    )
    for k, a in enumerate(idx.object_qpos_adr):
        np.testing.assert_allclose(qpos[-1, a : a + 3], objects[k], atol=2e-3, err_msg=idx.object_names[k])
        assert abs(qpos[-1, a + 3]) > 0.999  # still upright
    np.testing.assert_allclose(ee_trace[-1], ee, atol=5e-4)
    assert np.max(idx.cable_max_length - ten) < 1e-4  # taut throughout


@pytest.mark.slow
@pytest.mark.parametrize("impl", ["jax", "warp"])
def test_mjx_matches_c_mujoco(cdpr_rollout, cdpr_model, impl):
    """Same control inputs (recorded from a C closed-loop run with contacts, yaw and gripper motion),
    1 s: the MJX rollout (float32) tracks mj_step (float64) within 0.01 mm / 0.1 mrad. The model compiling
    and stepping under jit + vmap in both impls is part of this test."""
    m, idx = cdpr_model
    out, qpos_c, _ = sc.core_run(cdpr_rollout, m, idx, impl)
    for w in (0, 1):  # 0: open-loop replay of the C controls, 1: the same targets closed-loop in MJX
        q = out["qpos"][w]
        assert np.all(np.isfinite(q))
        a = idx.ee_qpos_adr
        np.testing.assert_allclose(q[:, a : a + 3], qpos_c[:, a : a + 3], atol=1e-5)
        np.testing.assert_allclose(q[:, idx.slider_qpos_adr], qpos_c[:, idx.slider_qpos_adr], atol=1e-5)
        np.testing.assert_allclose(q[:, idx.yaw_qpos_adr], qpos_c[:, idx.yaw_qpos_adr], atol=1e-4)
        np.testing.assert_allclose(q[:, idx.gripper_qpos_adr], qpos_c[:, idx.gripper_qpos_adr], atol=1e-5)
        for b in idx.object_qpos_adr:
            np.testing.assert_allclose(q[:, b : b + 3], qpos_c[:, b : b + 3], atol=1e-5)
    # the scenario really moved things: yaw reached, gripper closed, EE moved ~5 cm
    assert qpos_c[-1, idx.yaw_qpos_adr] == pytest.approx(0.6, abs=0.01)
    assert np.all(qpos_c[-1, idx.gripper_qpos_adr] < 0.002)
    assert np.linalg.norm(qpos_c[-1, a : a + 3] - qpos_c[0, a : a + 3]) > 0.04


def test_timestep_and_integrator_are_stable(cdpr_model):
    """implicitfast at 0.01 s: a violent kick on every joint decays under the controller; the same
    motion at half the timestep agrees to 1 mm (the timestep resolves the dynamics); a 10 s hold does
    not drift."""
    m, idx = cdpr_model
    substeps = idx.n_substeps(0.05)
    ee = np.array([0.1, -0.1, 0.42])
    qvel = np.zeros(m.nv)
    v = idx.ee_qvel_adr
    qvel[v : v + 6] = [0.3, -0.2, 0.4, 3.0, -2.0, 1.0]
    qvel[idx.yaw_dof_adr] = 5.0
    qvel[m.jnt_dofadr[m.joint("ee_stabiliser").id] :][:3] = [4.0, -4.0, 1.0]
    qvel[m.jnt_dofadr[idx.gripper_joint_ids[0]]] = 0.2
    T = 60  # 3 s
    _, q, ten, ee_trace = sc.c_closed_loop(
        m, idx, ee, idx.park_positions, np.tile(ee, (T, 1)), np.zeros(T), np.zeros(T), substeps, qvel=qvel
    )
    assert np.all(np.isfinite(q))
    err = np.linalg.norm(ee_trace - ee, axis=1)
    assert err[-1] < 1e-3
    # decays: the error envelope over each 0.5 s window shrinks until it is at the 0.1 mm level
    windows = err.reshape(6, -1).max(1)
    assert np.all((np.diff(windows) < 0) | (windows[1:] < 1e-4)), windows
    assert np.max(idx.cable_max_length - ten[-50:]) < 1e-4

    # half the timestep: same targets (a 6 cm move, yaw and gripper), same response within 1 mm
    moves = np.array([ee + [0.06 * min(1, k / 10), 0.0, 0.02 * min(1, k / 10)] for k in range(30)])
    yaw = np.linspace(0, 1.0, 30)
    grip = (np.arange(30) >= 15).astype(float)
    traces = []
    for dt in (robot.DEFAULT_TIMESTEP, robot.DEFAULT_TIMESTEP / 2):
        mm, ii = robot.build_model(timestep=dt)
        _, qq, _, ee_dt = sc.c_closed_loop(mm, ii, ee, ii.park_positions, moves, yaw, grip, ii.n_substeps(0.05))
        k = ii.n_substeps(0.05)
        traces.append((ee_dt[k - 1 :: k], qq[k - 1 :: k, ii.yaw_qpos_adr]))  # at sub-action ends
    np.testing.assert_allclose(traces[0][0], traces[1][0], atol=1e-3)
    np.testing.assert_allclose(traces[0][1], traces[1][1], atol=0.01)

    # a long hold does not drift: the cables take up the load within 0.2 s of a reset (< 0.6 mm sag),
    # then the EE stays within 0.1 mm for 10 s
    T = 200
    _, q, ten, ee_trace = sc.c_closed_loop(
        m, idx, ee, idx.park_positions, np.tile(ee, (T, 1)), np.zeros(T), np.zeros(T), substeps
    )
    err = np.linalg.norm(ee_trace - ee, axis=1)
    assert err.max() < 6e-4 and err[20:].max() < 1e-4, (err.max(), err[20:].max())
    assert np.max(np.abs(q[-1] - q[20])) < 1e-4
    assert np.max(idx.cable_max_length - ten) < 1e-4


def test_integrator_option_and_errors():
    m, idx = robot.build_model(timestep=1 / 120, integrator="implicit")
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICIT and idx.n_substeps(0.05) == 6
    with pytest.raises(ValueError, match="integrator"):
        robot.build_model(integrator="verlet")


def test_config_object_supplies_settings():
    class Cfg:
        timestep = 0.005
        object_collisions = False

    m, idx = robot.build_model(Cfg())
    assert m.opt.timestep == 0.005 and idx.n_substeps(0.05) == 10
    apple, bowl = idx.object_collision_geom_ids[0], idx.object_collision_geom_ids[2]
    assert not (m.geom_contype[apple] & m.geom_conaffinity[bowl])
    assert (
        m.geom_contype[apple] & m.geom_conaffinity[idx.table_geom_id]
        or m.geom_contype[idx.table_geom_id] & m.geom_conaffinity[apple]
    )


@pytest.mark.parametrize("victim", ["cdpr.xml", "objects/mug.xml", "objects/meshes/pear.obj"])
def test_missing_asset_file_names_it(tmp_path, victim):
    assets = tmp_path / "assets"
    shutil.copytree(robot.ASSETS_DIR, assets)
    (assets / victim).unlink()
    with pytest.raises(FileNotFoundError, match=victim.split("/")[-1].replace(".", r"\.")) as err:
        robot.build_model(assets_dir=assets)
    assert str(assets / victim) in str(err.value) or str((assets / victim).resolve()) in str(err.value)
