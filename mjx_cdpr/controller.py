"""Cable-space PID for the CDPR (spec/cdpr.md section 2). Pure JAX, run every physics substep.

Public API:

- ``ControllerParams``: frozen dataclass of gains (hashable; pass it as a static/closure constant).
- ``ControllerState``: pytree ``(integral (4,), prev_error (4,))``; batch it with ``jax.vmap``.
- ``init_controller_state(params, index, data=None, target_pos=None) -> ControllerState``: zero error
  history; with ``target_pos`` the integral is pre-loaded with the static-tension share so a freshly
  reset robot (``robot.reset_qpos``) holds still instead of sagging (only matters when
  ``params.tension_feedforward`` is off); with ``data`` too the previous error is the current one
  (no derivative kick on the first step).
- ``control(params, index, state, data, target_pos, target_yaw, gripper) -> (ctrl, state)``: one
  controller update; ``data`` is an MJX ``Data`` (jax or warp impl) or anything with ``ten_length`` and
  ``qpos``; ``gripper`` >= 0.5 means closed.
- ``hold(mx, data, ctrl_state, target_pos, target_yaw, gripper, n_substeps, params, index) ->
  (data, ctrl_state)``: ``n_substeps`` of (control, ``mjx.step``) in a ``lax.scan``.
- ``DEFAULT_PARAMS``: the tuned gains for the default model (timestep 0.01 s, implicitfast).

The law, per cable i (lengths are the EE-side cable lengths of ``robot.cable_lengths``):
  l*_i = L_i(p* + attach offset)         IK: exact MuJoCo wrap over the top pulley
  e_i  = l_i - l*_i                      l_i measured from data.ten_length and the slider position
  u_i  = q_ff,i + (T_ff,i / k_servo)     feed-forward: the slider travel that puts the tendon at its
                                         length limit for the target (via dL/dq), plus the servo lag of
                                         the static tension the cable must carry there
         + (Kp e_i + Ki int e_i + Kd de_i/dt) / (dL/dq)
  clipped to the servo range; the integral is clamped (anti-windup) and frozen while saturated.
Yaw: target yaw -> yaw servo, clipped to the joint range. Gripper: binary open (0.03) / closed (0).
"""
from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct
from mujoco import mjx

from mjx_cdpr import robot
from mjx_cdpr.robot import ModelIndex


@dataclasses.dataclass(frozen=True)
class ControllerParams:
    """PID gains in cable space (errors in m, slider commands in m)."""

    kp: float = 3.0                   # slider m per m of cable error
    ki: float = 20.0                  # 1/s
    kd: float = 0.0                   # s
    integral_limit: float = 5e-4      # |int e dt| clamp, m*s (Ki * limit = 1 cm of slider command)
    tension_feedforward: bool = True  # add the static-tension servo lag to the feed-forward


DEFAULT_PARAMS = ControllerParams()


@struct.dataclass
class ControllerState:
    integral: jax.Array    # (4,) integral of the cable error, m*s
    prev_error: jax.Array  # (4,) cable error at the previous update, m


def _dt(index: ModelIndex) -> float:
    return index.timestep


def cable_error(index: ModelIndex, data: Any, target_pos: jax.Array) -> jax.Array:
    """e = measured EE-side cable length - IK length for ``target_pos`` (4,)."""
    target = robot.cable_lengths(index, jnp.asarray(target_pos) + index.attach_offset)
    return robot.measured_cable_lengths(index, data) - target


def init_controller_state(params: ControllerParams, index: ModelIndex, data: Any = None,
                          target_pos: jax.Array = None) -> ControllerState:
    zeros = jnp.zeros(robot.NUM_CABLES, jnp.float32)
    integral = zeros
    if target_pos is not None and not params.tension_feedforward and params.ki > 0:
        lag = robot.static_tensions(index, target_pos) / index.slider_kp
        integral = jnp.clip(lag / params.ki, -params.integral_limit, params.integral_limit)
    prev = zeros
    if data is not None and target_pos is not None:
        prev = cable_error(index, data, target_pos)
    return ControllerState(integral=integral.astype(jnp.float32), prev_error=prev.astype(jnp.float32))


def control(params: ControllerParams, index: ModelIndex, state: ControllerState, data: Any,
            target_pos: jax.Array, target_yaw: jax.Array, gripper: jax.Array
            ) -> tuple[jax.Array, ControllerState]:
    """One controller update -> (ctrl (nu,), new state). See the module docstring for the law."""
    dt = _dt(index)
    target_pos = jnp.asarray(target_pos)
    target_len = robot.cable_lengths(index, target_pos + index.attach_offset)
    e = robot.measured_cable_lengths(index, data) - target_len
    dl_dq = index.slider_dl_dq
    q_ff = (index.cable_max_length - index.cable_const - target_len) / dl_dq
    if params.tension_feedforward:
        q_ff = q_ff + robot.static_tensions(index, target_pos) / index.slider_kp
    integral = jnp.clip(state.integral + e * dt, -params.integral_limit, params.integral_limit)
    de = (e - state.prev_error) / dt
    u = q_ff + (params.kp * e + params.ki * integral + params.kd * de) / dl_dq
    lo, hi = index.slider_ctrl_range[:, 0], index.slider_ctrl_range[:, 1]
    saturated = (u <= lo) | (u >= hi)
    integral = jnp.where(saturated, state.integral, integral)  # conditional integration
    u = jnp.clip(u, lo, hi)

    ctrl = jnp.zeros(index.nu, u.dtype)
    ctrl = ctrl.at[index.slider_act_ids].set(u)
    yaw = jnp.clip(target_yaw, index.yaw_range[0], index.yaw_range[1])
    ctrl = ctrl.at[index.yaw_act_id].set(yaw)
    grip = jnp.where(jnp.asarray(gripper) >= 0.5, index.gripper_closed, index.gripper_open)
    ctrl = ctrl.at[index.gripper_act_id].set(grip)
    return ctrl, ControllerState(integral=integral, prev_error=e)


def hold(mx: mjx.Model, data: mjx.Data, ctrl_state: ControllerState, target_pos: jax.Array,
         target_yaw: jax.Array, gripper: jax.Array, n_substeps: int, params: ControllerParams,
         index: ModelIndex) -> tuple[mjx.Data, ControllerState]:
    """Hold one target for ``n_substeps`` physics steps, updating the controller every step."""

    def substep(carry, _):
        d, s = carry
        ctrl, s = control(params, index, s, d, target_pos, target_yaw, gripper)
        d = mjx.step(mx, d.replace(ctrl=ctrl.astype(d.ctrl.dtype)))
        return (d, s), None

    (data, ctrl_state), _ = jax.lax.scan(substep, (data, ctrl_state), None, length=n_substeps)
    return data, ctrl_state
