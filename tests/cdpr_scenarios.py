"""CDPR scenarios shared by test_physics.py and test_controller.py.

``core_run(rollout_factory, impl)`` runs, in ONE batched MJX call per impl (cached per session):
  world 0: open-loop replay of controls recorded from a C MuJoCo closed-loop run (``replay_reference``),
  world 1: the same targets closed-loop in MJX,
  worlds 2..31: the 1.5 cm step responses of ``step_cases`` (centre +-x, +-y, +-z and every workspace
  corner stepping inwards along each axis).
"""

from __future__ import annotations

import functools
import types

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjx_cdpr import actions, controller, robot

CORE_WORLDS = 32
CORE_SUBACTIONS = 20  # 1.0 s
STEP_AT = 6  # the step comes after 0.3 s of holding still
STEP = 0.015
SETTLE_BAND = 0.003
CTRL_DT = 0.05


def step_cases(index):
    """(start, step) pairs: 6 from the workspace centre, then 3 inward steps at each of the 8 corners."""
    b = actions.workspace_bounds(index)
    lo, hi = np.array(b.lo), np.array(b.hi)
    centre = 0.5 * (lo + hi)
    cases = []
    for ax in range(3):
        for sign in (1, -1):
            s = np.zeros(3)
            s[ax] = sign * STEP
            cases.append((centre, s))
    for x in (lo[0], hi[0]):
        for y in (lo[1], hi[1]):
            for z in (lo[2], hi[2]):
                corner = np.array([x, y, z])
                inward = -np.sign(corner - centre)
                for ax in range(3):
                    s = np.zeros(3)
                    s[ax] = inward[ax] * STEP
                    cases.append((corner, s))
    return cases


def replay_reference(index):
    """A 1 s scenario with contacts and every actuator busy: three objects on the table, the EE moving
    (~5 cm), the tool yawing to 0.6 rad and the gripper closing half way."""
    obj = index.park_positions.copy()
    for k, xy in [(0, (0.15, 0.10)), (2, (-0.15, 0.05)), (4, (0.0, -0.20))]:
        obj[k] = [xy[0], xy[1], index.object_rest_z[k]]
    p0 = np.array([0.05, 0.0, 0.40])
    k = np.arange(CORE_SUBACTIONS)[:, None]
    tpos = p0 + k * np.array([0.003, -0.002, 0.002])
    tyaw = np.linspace(0.0, 0.6, CORE_SUBACTIONS)
    tgrip = (np.arange(CORE_SUBACTIONS) >= CORE_SUBACTIONS // 2).astype(np.float64)
    return p0, obj, tpos, tyaw, tgrip


@functools.cache
def _jitted_control(index, params):
    def f(state, ten, qpos, tp, ty, tg):
        data = types.SimpleNamespace(ten_length=ten, qpos=qpos)
        return controller.control(params, index, state, data, tp, ty, tg)

    return jax.jit(f)


def c_closed_loop(model, index, p0, obj, tpos, tyaw, tgrip, substeps, params=controller.DEFAULT_PARAMS, qvel=None):
    """Run the JAX controller on C MuJoCo (mj_step). Returns (ctrl (T, substeps, nu), qpos (K, nq),
    ten_length (K, 4), xpos of the EE (K, 3)), one row per physics step."""
    d = mujoco.MjData(model)
    qpos, ctrl = robot.reset_qpos(index, p0, 0.0, obj)
    d.qpos[:] = np.asarray(qpos)
    d.ctrl[:] = np.asarray(ctrl)
    if qvel is not None:
        d.qvel[:] = qvel
    mujoco.mj_forward(model, d)
    state = controller.init_controller_state(params, index, jnp.asarray(p0, jnp.float32), d)
    f = _jitted_control(index, params)
    ctrls, qs, tens, ees = [], [], [], []
    for k in range(len(tpos)):
        for _ in range(substeps):
            c, state = f(
                state,
                jnp.asarray(d.ten_length, jnp.float32),
                jnp.asarray(d.qpos, jnp.float32),
                jnp.asarray(tpos[k], jnp.float32),
                jnp.float32(tyaw[k]),
                jnp.float32(tgrip[k]),
            )
            d.ctrl[:] = np.asarray(c)
            ctrls.append(d.ctrl.copy())
            mujoco.mj_step(model, d)
            qs.append(d.qpos.copy())
            tens.append(d.ten_length.copy())
            ees.append(d.xpos[index.ee_body_id].copy())
    return (np.array(ctrls).reshape(len(tpos), substeps, -1), np.array(qs), np.array(tens), np.array(ees))


_CORE = {}


def core_run(rollout_factory, model, index, impl):
    """The shared batch (see the module docstring). Returns (mjx trace, C reference qpos, step cases)."""
    if impl in _CORE:
        return _CORE[impl]
    rollout = rollout_factory(impl, CORE_WORLDS, CORE_SUBACTIONS)
    substeps = index.n_substeps(CTRL_DT)
    p0, obj, tpos, tyaw, tgrip = replay_reference(index)
    ctrl_c, qpos_c, _, _ = c_closed_loop(model, index, p0, obj, tpos, tyaw, tgrip, substeps)
    cases = step_cases(index)
    assert 2 + len(cases) <= CORE_WORLDS
    n = 2 + len(cases)
    T = CORE_SUBACTIONS
    ee = np.zeros((n, 3))
    targets = np.zeros((n, T, 3))
    yaw = np.zeros((n, T))
    grip = np.zeros((n, T))
    objects = np.broadcast_to(index.park_positions, (n,) + index.park_positions.shape).copy()
    ctrl = np.zeros((n, T, substeps, index.nu))
    for w in (0, 1):
        ee[w], targets[w], yaw[w], grip[w], objects[w] = p0, tpos, tyaw, tgrip, obj
    ctrl[0] = ctrl_c
    for w, (start, step) in enumerate(cases, start=2):
        ee[w] = start
        targets[w, :STEP_AT] = start
        targets[w, STEP_AT:] = start + step
    open_loop = np.zeros(n, bool)
    open_loop[0] = True
    out = rollout.run(ee, targets, yaw=yaw, gripper=grip, object_pos=objects, ctrl=ctrl, open_loop=open_loop)
    _CORE[impl] = (out, qpos_c, cases)
    return _CORE[impl]


def step_metrics(t, ee, ten, limit, start, step, t_step):
    """Settling time (last time outside the 3 mm band around the new target, measured from the step),
    overshoot (fraction of the step beyond the target along it), max slack during the response and
    the final error, all for one world's traces."""
    target = start + step
    after = t > t_step + 1e-9
    err = ee[after] - target
    dist = np.linalg.norm(err, axis=1)
    outside = np.nonzero(dist > SETTLE_BAND)[0]
    dt = t[1] - t[0]
    settle = (t[after][outside[-1]] + dt - t_step) if len(outside) else 0.0
    direction = step / np.linalg.norm(step)
    overshoot = max(0.0, float(np.max(err @ direction))) / np.linalg.norm(step)
    slack = float(np.max(limit - ten[after]))
    return settle, overshoot, slack, float(dist[-1])
