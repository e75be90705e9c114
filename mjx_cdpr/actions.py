"""The policy's action interface (spec/cdpr.md section 3). Pure JAX, jit/vmap friendly.

A policy action is a chunk of sub-actions, each ``config.ACTION_DIM``-D in [-1, 1]: (dx, dy, dz, dyaw, gripper).

Public API:

- ``TargetState``: pytree (pos (3,), yaw (), gripper ()), the controller's set-point; ``gripper`` is
  0.0 open / 1.0 closed.
- ``init_target(pos, yaw=0.0, gripper=0.0) -> TargetState``.
- ``Bounds``: frozen dataclass (lo (3,), hi (3,), yaw_lo, yaw_hi) of python floats (hashable, static).
- ``workspace_bounds(index, xy_limit=WORKSPACE_XY_LIMIT, z_max=WORKSPACE_Z_MAX, z_margin=Z_MARGIN) -> Bounds``:
  x, y in [-xy_limit, xy_limit], z in [table top + EE bottom clearance + z_margin, z_max], yaw in the yaw
  joint's range, all derived from the built model (``robot.ModelIndex``); the box is ``config``'s.
- ``apply_subaction(target, a, bounds) -> TargetState``: one sub-action:
  position += a_xyz * POSITION_STEP, where an axis with |a| < LOCK_THRESHOLD keeps its target (lock
  non-commanded axes), then clamped to the workspace box; yaw += a_yaw * YAW_STEP, clipped to the joint
  range; gripper: a >= GRIPPER_THRESHOLD closes, a <= -GRIPPER_THRESHOLD opens, otherwise unchanged.
- ``apply_chunk(target, chunk, bounds) -> (final TargetState, TargetState stacked per sub-action)``.
- ``sanitize(action) -> (clean_action, nan_count)``: NaN/inf -> 0, then clip to [-1, 1]; ``nan_count``
  (int32) counts the non-finite entries. Works on any shape.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from mjx_cdpr.config import WORKSPACE_XY_LIMIT, WORKSPACE_Z_MAX
from mjx_cdpr.robot import ModelIndex

POSITION_STEP = 0.015  # m per unit action per sub-action
YAW_STEP = 0.08  # rad per unit action per sub-action
LOCK_THRESHOLD = 0.05  # |a| below this keeps the axis' previous target
GRIPPER_THRESHOLD = 0.2  # a >= +this closes, a <= -this opens
Z_MARGIN = 0.05  # m, lowest target above the EE's lowest point resting on the table


@struct.dataclass
class TargetState:
    pos: jax.Array  # (3,) target EE base position, m
    yaw: jax.Array  # () target tool yaw, rad
    gripper: jax.Array  # () 0.0 open, 1.0 closed


@dataclasses.dataclass(frozen=True)
class Bounds:
    lo: tuple  # (3,) lower corner of the target box
    hi: tuple  # (3,) upper corner
    yaw_lo: float
    yaw_hi: float


def init_target(pos, yaw=0.0, gripper=0.0) -> TargetState:
    return TargetState(
        pos=jnp.asarray(pos, jnp.float32), yaw=jnp.asarray(yaw, jnp.float32), gripper=jnp.asarray(gripper, jnp.float32)
    )


def workspace_bounds(
    index: ModelIndex, xy_limit: float = WORKSPACE_XY_LIMIT, z_max: float = WORKSPACE_Z_MAX, z_margin: float = Z_MARGIN
) -> Bounds:
    z_lo = index.table_top + index.ee_bottom_clearance + z_margin
    if not z_lo < z_max:
        raise ValueError(f"empty workspace: z_lo={z_lo:.3f} >= z_max={z_max:.3f}")
    return Bounds(
        lo=(-xy_limit, -xy_limit, float(z_lo)),
        hi=(xy_limit, xy_limit, float(z_max)),
        yaw_lo=float(index.yaw_range[0]),
        yaw_hi=float(index.yaw_range[1]),
    )


def apply_subaction(target: TargetState, a: jax.Array, bounds: Bounds) -> TargetState:
    a = jnp.asarray(a, jnp.float32)
    axyz = a[:3]
    move = jnp.where(jnp.abs(axyz) < LOCK_THRESHOLD, 0.0, axyz * POSITION_STEP)
    pos = jnp.clip(target.pos + move, jnp.asarray(bounds.lo, jnp.float32), jnp.asarray(bounds.hi, jnp.float32))
    yaw = jnp.clip(target.yaw + a[3] * YAW_STEP, bounds.yaw_lo, bounds.yaw_hi)
    g = a[4]
    gripper = jnp.where(g >= GRIPPER_THRESHOLD, 1.0, jnp.where(g <= -GRIPPER_THRESHOLD, 0.0, target.gripper))
    return TargetState(pos=pos, yaw=yaw.astype(jnp.float32), gripper=gripper.astype(jnp.float32))


def apply_chunk(target: TargetState, chunk: jax.Array, bounds: Bounds):
    """Apply sub-actions ``chunk`` (n, ACTION_DIM) in order; returns (final target, targets stacked (n, ...))."""

    def one(t, a):
        t = apply_subaction(t, a, bounds)
        return t, t

    return jax.lax.scan(one, target, jnp.asarray(chunk, jnp.float32))


def sanitize(action: jax.Array) -> tuple[jax.Array, jax.Array]:
    action = jnp.asarray(action, jnp.float32)
    finite = jnp.isfinite(action)
    clean = jnp.clip(jnp.where(finite, action, 0.0), -1.0, 1.0)
    return clean, jnp.sum(~finite).astype(jnp.int32)
