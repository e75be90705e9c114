"""Action interface semantics (spec section 3) on constructed inputs: pure JAX, no physics."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_cdpr import actions as A

# A hand-made box (the model-derived one is checked in test_workspace_bounds_from_model).
BOUNDS = A.Bounds(lo=(-0.45, -0.45, 0.32), hi=(0.45, 0.45, 0.60), yaw_lo=-np.pi, yaw_hi=np.pi)
apply = jax.jit(A.apply_subaction, static_argnums=2)
sanitize = jax.jit(A.sanitize)


def target(pos=(0.0, 0.0, 0.45), yaw=0.0, gripper=0.0):
    return A.init_target(pos, yaw, gripper)


def test_workspace_bounds_from_model(cdpr_model):
    _, index = cdpr_model
    b = A.workspace_bounds(index)
    assert b.lo[:2] == (-0.45, -0.45) and b.hi == (0.45, 0.45, 0.60)
    # z floor = table top + EE bottom clearance + 0.05, all read off the model
    assert index.table_top == pytest.approx(0.15)
    assert 0.08 < index.ee_bottom_clearance < 0.2
    assert b.lo[2] == pytest.approx(index.table_top + index.ee_bottom_clearance + 0.05)
    assert (b.yaw_lo, b.yaw_hi) == pytest.approx((-np.pi, np.pi))
    with pytest.raises(ValueError, match="empty workspace"):
        A.workspace_bounds(index, z_max=0.2)


def test_position_step_and_axis_locking():
    t = target()
    out = apply(t, jnp.array([1.0, -0.5, 0.2, 0.0, 0.0]), BOUNDS)
    np.testing.assert_allclose(out.pos, [0.015, -0.0075, 0.45 + 0.003], atol=1e-7)
    # |a| < 0.05 keeps the axis; exactly 0.05 moves it (threshold edge on both signs)
    out = apply(t, jnp.array([0.0499, -0.0499, 0.05, 0.0, 0.0]), BOUNDS)
    np.testing.assert_allclose(out.pos, [0.0, 0.0, 0.45 + 0.05 * 0.015], atol=1e-7)
    out = apply(t, jnp.array([-0.05, 0.04, -0.06, 0.0, 0.0]), BOUNDS)
    np.testing.assert_allclose(out.pos, [-0.05 * 0.015, 0.0, 0.45 - 0.06 * 0.015], atol=1e-7)


def test_workspace_clamp():
    t = target(pos=(0.44, -0.44, 0.595))
    out = apply(t, jnp.array([1.0, -1.0, 1.0, 0.0, 0.0]), BOUNDS)
    np.testing.assert_allclose(out.pos, [0.45, -0.45, 0.60], atol=1e-7)
    t = target(pos=(-0.44, 0.44, 0.325))
    out = apply(t, jnp.array([-1.0, 1.0, -1.0, 0.0, 0.0]), BOUNDS)
    np.testing.assert_allclose(out.pos, [-0.45, 0.45, 0.32], atol=1e-7)
    # many steps in one direction saturate and stay at the wall
    final, per_step = jax.jit(A.apply_chunk, static_argnums=2)(
        target(), jnp.tile(jnp.array([1.0, 0, 0, 0, 0]), (40, 1)), BOUNDS
    )
    assert float(final.pos[0]) == pytest.approx(0.45)
    assert per_step.pos.shape == (40, 3)
    np.testing.assert_allclose(per_step.pos[:3, 0], [0.015, 0.03, 0.045], atol=1e-6)


def test_yaw_step_and_clip():
    out = apply(target(yaw=0.1), jnp.array([0, 0, 0, 0.5, 0]), BOUNDS)
    assert float(out.yaw) == pytest.approx(0.1 + 0.04)
    out = apply(target(yaw=0.1), jnp.array([0, 0, 0, -1.0, 0]), BOUNDS)
    assert float(out.yaw) == pytest.approx(0.1 - 0.08)
    out = apply(target(yaw=np.pi - 0.01), jnp.array([0, 0, 0, 1.0, 0]), BOUNDS)
    assert float(out.yaw) == pytest.approx(np.pi)
    out = apply(target(yaw=-np.pi + 0.01), jnp.array([0, 0, 0, -1.0, 0]), BOUNDS)
    assert float(out.yaw) == pytest.approx(-np.pi)


@pytest.mark.parametrize("start", [0.0, 1.0])
def test_gripper_hysteresis(start):
    t = target(gripper=start)
    for a, expect in [
        (0.2, 1.0),
        (1.0, 1.0),
        (-0.2, 0.0),
        (-1.0, 0.0),
        (0.1999, start),
        (-0.1999, start),
        (0.0, start),
    ]:
        out = apply(t, jnp.array([0, 0, 0, 0, a]), BOUNDS)
        assert float(out.gripper) == expect, (a, start)
    # a closed gripper stays closed through a band of small commands, then opens
    seq = jnp.array([[0, 0, 0, 0, g] for g in [0.5, 0.1, -0.1, 0.19, -0.19, -0.3, 0.15]])
    _, per_step = A.apply_chunk(t, seq, BOUNDS)
    np.testing.assert_array_equal(np.asarray(per_step.gripper), [1, 1, 1, 1, 1, 0, 0])


def test_sanitize_replaces_non_finite_and_clips():
    a = jnp.array([[np.nan, 2.0, -3.0, np.inf, -np.inf], [0.5, -0.5, 1.0, -1.0, 0.0]])
    clean, n = sanitize(a)
    np.testing.assert_array_equal(np.asarray(clean), [[0, 1, -1, 0, 0], [0.5, -0.5, 1, -1, 0]])
    assert int(n) == 3 and n.dtype == jnp.int32
    clean, n = sanitize(jnp.zeros((8, 5)))
    assert int(n) == 0 and clean.shape == (8, 5)


def test_vmapped_over_worlds():
    n = 1000
    key = jax.random.PRNGKey(0)
    acts = jax.random.uniform(key, (n, 5), minval=-1.5, maxval=1.5)
    acts = acts.at[::7, 2].set(jnp.nan)
    clean, nans = jax.vmap(sanitize)(acts)
    starts = A.init_target(jnp.zeros((n, 3)) + jnp.array([0, 0, 0.45]), jnp.zeros(n), jnp.zeros(n))
    out = jax.vmap(lambda t, a: A.apply_subaction(t, a, BOUNDS))(starts, clean)
    assert int(nans.sum()) == len(range(0, n, 7))
    assert bool(jnp.all(jnp.isfinite(out.pos)))
    assert bool(jnp.all((out.pos >= jnp.array(BOUNDS.lo)) & (out.pos <= jnp.array(BOUNDS.hi))))
    step = jnp.abs(out.pos - starts.pos)
    assert float(step.max()) <= 0.015 + 1e-7
