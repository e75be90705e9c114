"""The cable-space PID (spec section 2) on MJX: step responses, tautness, yaw/gripper, robustness.

Requirements tested (tolerances stated here):
- 1.5 cm steps along +-x, +-y, +-z at the workspace centre and inwards at all 8 workspace corners
  settle within 3 mm in <= 0.15 s with < 20% overshoot (both impls);
- cables taut: no cable more than 1.5 mm slack during any step response or move, and at rest
  anywhere in the workspace every tendon is at its length limit (slack <= 0.05 mm);
- no NaN over 2048 random targets and 128 random-action episodes (vmapped, MJX-Warp) and over 10^4
  random controller inputs.
"""

from typing import NamedTuple

import cdpr_scenarios as sc
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_cdpr import actions, cables, controller, robot


class Data(NamedTuple):
    """The two fields the controller reads (a pytree, so it can cross jit)."""

    ten_length: jax.Array
    qpos: jax.Array


SLACK_TOL = 1.5e-3  # m, during motion
REST_SLACK_TOL = 5e-5  # m, at rest
SETTLE_TIME = 0.15  # s
MAX_OVERSHOOT = 0.20


@pytest.mark.slow
@pytest.mark.parametrize("impl", ["jax", "warp"])
def test_step_responses(cdpr_rollout, cdpr_model, impl):
    m, idx = cdpr_model
    out, _, cases = sc.core_run(cdpr_rollout, m, idx, impl)
    t_step = sc.STEP_AT * 0.05
    rows = []
    for w, (start, step) in enumerate(cases, start=2):
        settle, overshoot, slack, final = sc.step_metrics(
            out["t"], out["ee"][w], out["ten"][w], idx.cable_max_length, start, step, t_step
        )
        before = np.abs(out["ee"][w][out["t"] <= t_step] - start).max()
        rows.append((start, step, settle, overshoot, slack, final, before))
    for start, step, settle, overshoot, slack, final, before in rows:
        where = f"start {np.round(start, 3)} step {step}"
        assert before < 1e-3, where  # holds still before the step
        assert settle <= SETTLE_TIME + 1e-9, (where, settle)
        assert overshoot < MAX_OVERSHOOT, (where, overshoot)
        assert slack < SLACK_TOL, (where, slack)
        assert final < 1e-3, (where, final)
    assert np.all(np.isfinite(out["qpos"]))


@pytest.mark.slow
def test_taut_and_accurate_everywhere_with_yaw_and_gripper(cdpr_rollout, cdpr_model):
    """32 targets (the 8 workspace corners and 24 random points), each approached from 4 cm away while
    the tool yaws and the gripper closes: cables stay taut on the way and sit at their limits at rest."""
    m, idx = cdpr_model
    b = actions.workspace_bounds(idx)
    lo, hi = np.array(b.lo), np.array(b.hi)
    rng = np.random.default_rng(7)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    goals = np.concatenate([corners, rng.uniform(lo, hi, (24, 3))])
    away = rng.normal(size=(32, 3))
    away = 0.04 * away / np.linalg.norm(away, axis=1, keepdims=True)
    starts = np.clip(goals + away, lo, hi)
    T = sc.CORE_SUBACTIONS
    yaw_goal = rng.uniform(-3.0, 3.0, 32)
    yaw_goal[:2] = [4.0, -4.0]  # beyond the joint range: clipped to +-pi
    yaw = np.tile(yaw_goal[:, None], (1, T))
    yaw[:, :2] = 0.0
    grip = np.tile((np.arange(T) >= 4).astype(float), (32, 1))
    out = cdpr_rollout("warp", sc.CORE_WORLDS, T).run(starts, np.repeat(goals[:, None], T, 1), yaw=yaw, gripper=grip)
    assert np.all(np.isfinite(out["qpos"]))
    slack = idx.cable_max_length - out["ten"]
    assert slack.max() < SLACK_TOL, slack.max()
    assert slack[:, -10:].max() < REST_SLACK_TOL, slack[:, -10:].max()  # last 0.1 s
    err = np.linalg.norm(out["ee"][:, -1] - goals, axis=1)
    assert err.max() < 1e-3, err.max()
    hinge = out["qpos"][:, -1, idx.yaw_qpos_adr]
    np.testing.assert_allclose(hinge, np.clip(yaw_goal, -np.pi, np.pi), atol=0.02)
    assert np.all(out["qpos"][:, -1, idx.gripper_qpos_adr] < 2e-3)  # closed
    assert np.all(out["qpos"][:, 15, idx.gripper_qpos_adr] > 0.029)  # open before the command


@pytest.mark.slow
def test_no_nan_random_targets_and_action_episodes(cdpr_rollout, cdpr_model):
    """Warp, 256 worlds x 32 sub-actions through controller.hold: worlds 0-127 jump to a new random
    target anywhere in the workspace every 0.1 s (2048 targets), worlds 128-255 run 128 random-action
    episodes (uniform actions, some NaN, through actions.sanitize / apply_subaction)."""
    m, idx = cdpr_model
    b = actions.workspace_bounds(idx)
    lo, hi = np.array(b.lo), np.array(b.hi)
    T, n = 32, 256
    rng = np.random.default_rng(11)
    starts = np.concatenate(
        [
            rng.uniform(lo, hi, (128, 3)),
            np.stack([rng.uniform(-0.18, 0.18, 128), rng.uniform(-0.18, 0.18, 128), np.full(128, 0.40)], 1),
        ]
    )
    targets = np.zeros((n, T, 3))
    yaw = np.zeros((n, T))
    grip = np.zeros((n, T))
    jumps = rng.uniform(lo, hi, (128, T // 2, 3))
    targets[:128] = np.repeat(jumps, 2, 1)
    yaw[:128] = np.repeat(rng.uniform(-np.pi, np.pi, (128, T // 2)), 2, 1)
    grip[:128] = np.repeat(rng.integers(0, 2, (128, T // 2)), 2, 1)
    acts = rng.uniform(-1, 1, (128, T, 5)).astype(np.float32)
    acts[rng.random(acts.shape) < 0.01] = np.nan
    clean, nans = jax.vmap(actions.sanitize)(jnp.asarray(acts))
    assert int(nans.sum()) > 0
    start_targets = actions.init_target(jnp.asarray(starts[128:], jnp.float32), jnp.zeros(128), jnp.zeros(128))
    _, per_step = jax.vmap(lambda t, a: actions.apply_chunk(t, a, b))(start_targets, clean)
    targets[128:], yaw[128:], grip[128:] = (
        np.asarray(per_step.pos),
        np.asarray(per_step.yaw),
        np.asarray(per_step.gripper),
    )
    out = cdpr_rollout("warp", n, T, use_hold=True).run(starts, targets, yaw=yaw, gripper=grip)
    assert np.all(np.isfinite(out["qpos"])) and np.all(np.isfinite(out["ten"]))
    ee = out["ee"]
    assert np.all(ee >= lo - 0.05) and np.all(ee <= hi + 0.05)  # never leaves the workspace box
    slack = idx.cable_max_length - out["ten"]
    assert slack.max() < 5e-3, slack.max()  # even violent jumps stay within 5 mm
    sliders = out["qpos"][..., idx.slider_qpos_adr]
    assert np.all(np.abs(sliders) < 4.5)
    # episodes: the EE follows the policy's target (it moves <= 1.5 cm per 0.05 s)
    lag = np.linalg.norm(ee[128:] - targets[128:], axis=-1)
    assert lag.max() < 0.05 and np.median(lag) < 0.015, (lag.max(), np.median(lag))
    assert slack[128:].max() < SLACK_TOL, slack[128:].max()


def test_controller_outputs_are_finite_and_bounded(cdpr_model):
    """10^4 random controller inputs (EE anywhere incl. outside the workspace, slack or stretched
    cables, extreme integrator/reference states, targets anywhere): finite, clipped commands."""
    m, idx = cdpr_model
    params = controller.DEFAULT_PARAMS
    n = 10_000
    key = iter(jax.random.split(jax.random.PRNGKey(3), 16))
    u = lambda k, shape, a, b: jax.random.uniform(next(key), shape, minval=a, maxval=b)
    ee = u(0, (n, 3), jnp.array([-0.8, -0.8, 0.0]), jnp.array([0.8, 0.8, 1.2]))
    qpos = jnp.tile(jnp.asarray(m.qpos0, jnp.float32), (n, 1))
    qpos = qpos.at[:, idx.ee_qpos_adr : idx.ee_qpos_adr + 3].set(ee)
    qpos = qpos.at[:, idx.slider_qpos_adr].set(u(0, (n, 4), -4.0, 4.0))
    ten = idx.cable_max_length + u(0, (n, 4), -0.2, 0.01)
    state = controller.ControllerState(
        integral=u(0, (n, 4), -1.0, 1.0),
        prev_error=u(0, (n, 4), -1.0, 1.0),
        ref_pos=ee + u(0, (n, 3), -0.3, 0.3),
        ref_vel=u(0, (n, 3), -2.0, 2.0),
        ref_yaw=u(0, (n,), -4.0, 4.0),
    )
    target = u(0, (n, 3), jnp.array([-1.0, -1.0, -0.2]), jnp.array([1.0, 1.0, 1.5]))
    yaw = u(0, (n,), -10.0, 10.0)
    grip = u(0, (n,), -1.0, 2.0)

    def one(s, t, q, tp, ty, tg):
        return controller.control(params, idx, s, Data(ten_length=t, qpos=q), tp, ty, tg)

    ctrl, new = jax.jit(jax.vmap(one))(state, ten, qpos, target, yaw, grip)
    ctrl, new = np.asarray(ctrl), jax.tree.map(np.asarray, new)
    assert np.all(np.isfinite(ctrl)) and all(np.all(np.isfinite(x)) for x in jax.tree.leaves(new))
    lo, hi = idx.slider_ctrl_range[:, 0], idx.slider_ctrl_range[:, 1]
    assert np.all((ctrl[:, idx.slider_act_ids] >= lo) & (ctrl[:, idx.slider_act_ids] <= hi))
    assert np.all(np.abs(ctrl[:, idx.yaw_act_id]) <= np.pi + 1e-6)
    assert np.all(
        np.abs(ctrl[:, idx.yaw_act_id] - np.clip(np.asarray(state.ref_yaw), -np.pi, np.pi))
        <= params.max_yaw_rate * idx.timestep + 1e-6
    )
    grip_cmd = ctrl[:, idx.gripper_act_id]
    assert np.all(np.isclose(grip_cmd, idx.gripper_open) | np.isclose(grip_cmd, idx.gripper_closed))
    assert np.all(np.abs(new.integral) <= params.integral_limit + 1e-9)
    assert np.all(np.linalg.norm(new.ref_vel, axis=1) <= params.max_speed + 1e-5)


def test_control_law_pieces(cdpr_model):
    """At a taut rest pose on target the command is the feed-forward (taut position + static-tension
    servo lag); a cable error moves its slider by Kp e; slack adds reel-in; saturation clips."""
    m, idx = cdpr_model
    params = controller.DEFAULT_PARAMS
    p = jnp.array([0.1, -0.2, 0.45])
    qpos, _ = robot.reset_qpos(idx, p, 0.0, idx.park_positions)
    ten = jnp.asarray(idx.cable_max_length, jnp.float32)
    data = Data(ten_length=ten, qpos=qpos)
    state = controller.init_controller_state(params, idx, p, data)
    np.testing.assert_allclose(state.prev_error, 0.0, atol=2e-6)
    f = jax.jit(lambda s, d, tp: controller.control(params, idx, s, d, tp, 0.3, 1.0))
    ctrl, new = f(state, data, p)
    q = np.asarray(qpos[idx.slider_qpos_adr])
    lag = np.asarray(cables.static_tensions(idx, p)) / idx.slider_kp
    np.testing.assert_allclose(np.asarray(ctrl[idx.slider_act_ids]), q + lag, atol=2e-5)
    # yaw: towards 0.3 rad at the slew limit; gripper closed
    assert float(ctrl[idx.yaw_act_id]) == pytest.approx(params.max_yaw_rate * idx.timestep)
    assert float(ctrl[idx.gripper_act_id]) == 0.0
    np.testing.assert_allclose(new.ref_pos, p, atol=1e-6)  # target == reference: it stays put
    # a 1 mm error on cable 0 only (its tendon 1 mm longer, still taut)
    data2 = Data(ten_length=ten.at[0].add(1e-3), qpos=qpos)
    ctrl2, _ = f(state, data2, p)
    du = np.asarray(ctrl2[idx.slider_act_ids] - ctrl[idx.slider_act_ids])
    expect = (params.kp + params.ki * idx.timestep) * 1e-3 + params.kd * 1e-3 / idx.timestep
    np.testing.assert_allclose(du, [expect, 0, 0, 0], atol=2e-6)
    # 1 mm of slack on cable 1: reel in by (slack_gain - kp - ki dt) * 1 mm relative to taut
    data3 = Data(ten_length=ten.at[1].add(-1e-3), qpos=qpos)
    ctrl3, _ = f(state, data3, p)
    du = np.asarray(ctrl3[idx.slider_act_ids] - ctrl[idx.slider_act_ids])
    assert du[1] == pytest.approx((params.slack_gain - params.kp - params.ki * idx.timestep) * 1e-3, abs=2e-6)
    # a huge error saturates at the servo range, and the integral does not wind up while saturated
    data4 = Data(ten_length=ten + 10.0, qpos=qpos)
    ctrl4, new4 = f(state, data4, p)
    np.testing.assert_allclose(np.asarray(ctrl4[idx.slider_act_ids]), idx.slider_ctrl_range[:, 1])
    np.testing.assert_allclose(new4.integral, state.integral)


def test_reference_respects_cable_tension_limits(cdpr_model):
    """From rest at a workspace corner, the reference's first acceleration towards a far target is
    scaled so that every cable keeps >= min_tension; near the centre it is not limited."""
    m, idx = cdpr_model
    params = controller.DEFAULT_PARAMS
    qpos, _ = robot.reset_qpos(idx, jnp.zeros(3), 0.0, idx.park_positions)
    data = Data(ten_length=jnp.asarray(idx.cable_max_length, jnp.float32), qpos=qpos)
    f = jax.jit(lambda s, tp: controller.control(params, idx, s, data, tp, 0.0, 0.0)[1])
    for start, goal, limited in [
        ((0.45, 0.45, 0.336), (-0.45, -0.45, 0.6), True),
        ((0.0, 0.0, 0.45), (0.0, 0.0, 0.4499), False),
    ]:
        start, goal = jnp.array(start), jnp.array(goal)
        s = controller.init_controller_state(params, idx, start)
        new = f(s, goal)
        acc = (np.asarray(new.ref_vel) - 0.0) / idx.timestep
        desired = params.ref_omega**2 * np.asarray(goal - start)
        u = cables.cable_directions(idx, start + idx.attach_offset)
        force = jnp.array([0, 0, idx.ee_mass * idx.gravity]) + idx.ee_mass * jnp.asarray(acc)
        t = np.asarray(cables.tension_split(u, force))
        if limited:
            assert np.linalg.norm(acc) < 0.5 * np.linalg.norm(desired)
            assert t.min() >= params.min_tension - 0.05
        else:
            np.testing.assert_allclose(acc, desired, rtol=1e-3, atol=1e-3)
