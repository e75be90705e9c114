"""Cable-space PID for the CDPR (spec/cdpr.md section 2). Pure JAX, run every physics substep.

Public API:

- ``ControllerParams``: frozen dataclass of gains (hashable; pass it as a static/closure constant).
- ``DEFAULT_PARAMS``: the tuned gains for the default model (timestep 0.01 s, implicitfast).
- ``ControllerState``: pytree (integral (4,), prev_error (4,), ref_pos (3,), ref_vel (3,), ref_yaw ());
  batch it with ``jax.vmap``.
- ``init_controller_state(params, index, ee_pos, data=None, ee_yaw=None) -> ControllerState``: at rest
  at ``ee_pos`` (the EE start position of ``robot.reset_qpos``); with ``data`` the previous error is the
  current one. The yaw reference starts at ``ee_yaw``, else at the hinge angle in ``data``, else 0.
- ``control(params, index, state, data, target_pos, target_yaw, gripper) -> (ctrl, state)``: one
  controller update; ``data`` is an MJX ``Data`` (jax or warp impl), a ``mujoco.MjData`` or anything with
  ``ten_length`` and ``qpos``; ``gripper`` >= 0.5 means closed.
- ``hold(mx, data, ctrl_state, target_pos, target_yaw, gripper, n_substeps, params, index) ->
  (data, ctrl_state)``: ``n_substeps`` of (control, ``mjx.step``) in a ``lax.scan``.

The law, every substep (cable lengths are the EE-side lengths of ``cables.cable_lengths``):

1. Reference: p* moves towards the commanded target through a critically damped second-order filter
   (``ref_omega``, speed limited to ``max_speed``), its acceleration scaled down where needed so that
   the tension split for
   m (g + a) keeps every cable above ``min_tension`` (a suspended CDPR can pull down-and-outward only
   as hard as gravity lets it; without this a step at a workspace corner slackens the far cables).
2. IK: l*_i = L_i(p* + attach offset), the exact MuJoCo wrap over the top pulley (to first order
   |anchor_i - (p* + attach offset)|); measured l_i from ``data.ten_length`` minus the slider travel.
3. PID in cable space, e_i = l_i - l*_i:
     u_i = q_ff,i + (Kp e_i + Ki int e_i + Kd de_i/dt + K_slack slack_i) / (dL/dq)_i
   where q_ff,i is the feed-forward geometric mapping: the slider position that puts the tendon at its
   length limit for p* (via dL/dq), plus the servo's lag for the cable tension, slider velocity and
   acceleration the reference needs. ``slack_i`` = max(0, limit - tendon length) takes up slack (the
   PID alone would pay a slack cable out further, since its geometric length is short). The integral
   is clamped (anti-windup) and frozen while the command saturates; u is clipped to the servo range.
4. Yaw: target yaw, clipped to the joint range, to the yaw servo through a slew-rate limit
   (``max_yaw_rate``; the policy commands at most 0.08 rad per 0.05 s = 1.6 rad/s, but a jump of the
   target would otherwise spin the light tool at ~400 rad/s). Gripper: binary open 0.03 / closed 0.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct
from mujoco import mjx

from mjx_cdpr import cables
from mjx_cdpr.robot import ModelIndex


@dataclasses.dataclass(frozen=True)
class ControllerParams:
    """Gains. Errors are in m of cable, commands in m of slider travel."""

    kp: float = 1.0  # slider m per m of cable error
    ki: float = 20.0  # 1/s
    kd: float = 0.0  # s
    integral_limit: float = 5e-4  # |int e dt| clamp, m s (Ki * limit = 1 cm of slider command)
    slack_gain: float = 10.0  # reel-in per m of slack
    ref_omega: float = 30.0  # reference filter natural frequency, rad/s (critically damped)
    max_speed: float = 0.5  # reference speed limit, m/s (policy steps command <= 0.3 m/s)
    max_yaw_rate: float = 6.0  # rad/s slew limit of the yaw servo target
    max_accel: float = 6.0  # reference acceleration limit, m/s^2 (< g: braking an upward move
    # needs downward acceleration, which only gravity provides)
    min_tension: float = 1.0  # N; reference accelerations keep every cable at least this tight
    feasibility_iters: int = 8  # bisection steps of the acceleration scaling
    dynamic_feedforward: bool = True  # tension / velocity / acceleration terms of the feed-forward


DEFAULT_PARAMS = ControllerParams()


@struct.dataclass
class ControllerState:
    integral: jax.Array  # (4,) integral of the cable error, m s
    prev_error: jax.Array  # (4,) cable error at the previous update, m
    ref_pos: jax.Array  # (3,) reference EE position p*
    ref_vel: jax.Array  # (3,) reference EE velocity
    ref_yaw: jax.Array  # () yaw servo target after the slew limit


def cable_error(index: ModelIndex, data: Any, ref_pos: jax.Array) -> jax.Array:
    """e = measured EE-side cable length - IK length for the EE at ``ref_pos`` (4,)."""
    target = cables.cable_lengths(index, jnp.asarray(ref_pos) + index.attach_offset)
    return cables.measured_cable_lengths(index, data) - target


def init_controller_state(
    params: ControllerParams, index: ModelIndex, ee_pos: jax.Array, data: Any = None, ee_yaw: Any = None
) -> ControllerState:
    del params  # same state layout for every gain set
    ee_pos = jnp.asarray(ee_pos, jnp.float32)
    zeros = jnp.zeros(cables.NUM_CABLES, jnp.float32)
    prev = zeros if data is None else cable_error(index, data, ee_pos).astype(jnp.float32)
    if ee_yaw is None:
        ee_yaw = 0.0 if data is None else jnp.asarray(data.qpos)[index.yaw_qpos_adr]
    return ControllerState(
        integral=zeros,
        prev_error=prev,
        ref_pos=ee_pos,
        ref_vel=jnp.zeros(3, jnp.float32),
        ref_yaw=jnp.asarray(ee_yaw, jnp.float32),
    )


def _reference_step(params: ControllerParams, index: ModelIndex, state: ControllerState, target_pos: jax.Array):
    """Advance the reference one substep.

    Returns (pos, vel, acc, cable directions at the old reference, cable tensions for that motion).
    """
    dt = index.timestep
    w = params.ref_omega
    r, v = state.ref_pos, state.ref_vel
    acc = w * w * (target_pos - r) - 2.0 * w * v
    norm = jnp.linalg.norm(acc)
    acc = acc * jnp.minimum(1.0, params.max_accel / jnp.maximum(norm, 1e-9))
    u = cables.cable_directions(index, r + index.attach_offset)  # (4, 3)
    pinv, null = cables.tension_basis(u)
    m = index.ee_mass
    weight = jnp.array([0.0, 0.0, m * index.gravity])

    def min_tension(scale):
        return jnp.min(cables.split_force(pinv, null, weight + index.ee_damping * v + scale * m * acc))

    # largest scale in [0, 1] with min tension >= floor (concave in scale: bisection). The floor gives
    # way where even standing still is looser than min_tension (outside the workspace), so the
    # reference can always move.
    floor = jnp.minimum(params.min_tension, 0.5 * min_tension(0.0))

    def bisect(_, lohi):
        lo, hi = lohi
        mid = 0.5 * (lo + hi)
        ok = min_tension(mid) >= floor
        return jnp.where(ok, mid, lo), jnp.where(ok, hi, mid)

    full_ok = min_tension(1.0) >= floor
    lo, _ = jax.lax.fori_loop(0, params.feasibility_iters, bisect, (jnp.zeros(()), jnp.ones(())))
    acc = acc * jnp.where(full_ok, 1.0, lo)
    v_new = v + dt * acc
    speed = jnp.linalg.norm(v_new)
    v_new = v_new * jnp.minimum(1.0, params.max_speed / jnp.maximum(speed, 1e-9))
    acc = (v_new - v) / dt
    r = r + dt * v_new
    tension = cables.split_force(pinv, null, weight + m * acc + index.ee_damping * v_new)
    return r, v_new, acc, u, tension


def control(
    params: ControllerParams,
    index: ModelIndex,
    state: ControllerState,
    data: Any,
    target_pos: jax.Array,
    target_yaw: jax.Array,
    gripper: jax.Array,
) -> tuple[jax.Array, ControllerState]:
    """One controller update -> (ctrl (nu,), new state). See the module docstring for the law."""
    dt = index.timestep
    target_pos = jnp.asarray(target_pos, jnp.float32)
    r, v, acc, u_dir, tension = _reference_step(params, index, state, target_pos)

    target_len = cables.cable_lengths(index, r + index.attach_offset)
    e = cables.measured_cable_lengths(index, data) - target_len
    dl_dq = index.slider_dl_dq
    q_ff = (index.cable_max_length - index.cable_const - target_len) / dl_dq
    if params.dynamic_feedforward:
        tension = jnp.maximum(tension, 0.0)
        q_dot = (u_dir @ v) / dl_dq  # reeling in as the EE moves towards the pulley
        q_ddot = (u_dir @ acc) / dl_dq
        servo = tension + (index.slider_kv + index.slider_damping) * q_dot + index.slider_mass * q_ddot
        q_ff = q_ff + servo / index.slider_kp
    ten = jnp.asarray(data.ten_length)[index.tendon_ids]
    slack = jnp.maximum(index.cable_max_length - ten, 0.0)
    clamp = lambda x: jnp.clip(x, -params.integral_limit, params.integral_limit)  # noqa: E731
    integral = clamp(state.integral + e * dt)
    de = (e - state.prev_error) / dt
    u = q_ff + (params.kp * e + params.ki * integral + params.kd * de + params.slack_gain * slack) / dl_dq
    lo, hi = index.slider_ctrl_range[:, 0], index.slider_ctrl_range[:, 1]
    saturated = (u <= lo) | (u >= hi)
    integral = jnp.where(saturated, clamp(state.integral), integral)  # conditional integration
    u = jnp.clip(u, lo, hi)

    ctrl = jnp.zeros(index.nu, jnp.float32)
    ctrl = ctrl.at[index.slider_act_ids].set(u)
    clip_yaw = lambda y: jnp.clip(y, index.yaw_range[0], index.yaw_range[1])  # noqa: E731
    max_turn = params.max_yaw_rate * dt
    yaw = clip_yaw(state.ref_yaw + jnp.clip(clip_yaw(target_yaw) - state.ref_yaw, -max_turn, max_turn))
    ctrl = ctrl.at[index.yaw_act_id].set(yaw)
    grip = jnp.where(jnp.asarray(gripper) >= 0.5, index.gripper_closed, index.gripper_open)
    ctrl = ctrl.at[index.gripper_act_id].set(grip)
    new_state = ControllerState(
        integral=integral.astype(jnp.float32),
        prev_error=e.astype(jnp.float32),
        ref_pos=r.astype(jnp.float32),
        ref_vel=v.astype(jnp.float32),
        ref_yaw=jnp.asarray(yaw, jnp.float32),
    )
    return ctrl, new_state


def hold(
    mx: mjx.Model,
    data: mjx.Data,
    ctrl_state: ControllerState,
    target_pos: jax.Array,
    target_yaw: jax.Array,
    gripper: jax.Array,
    n_substeps: int,
    params: ControllerParams,
    index: ModelIndex,
) -> tuple[mjx.Data, ControllerState]:
    """Hold one target for ``n_substeps`` physics steps, updating the controller every step."""

    def substep(carry, _):
        d, s = carry
        ctrl, s = control(params, index, s, d, target_pos, target_yaw, gripper)
        d = mjx.step(mx, d.replace(ctrl=ctrl.astype(d.ctrl.dtype)))
        return (d, s), None

    (data, ctrl_state), _ = jax.lax.scan(substep, (data, ctrl_state), None, length=n_substeps)
    return data, ctrl_state
