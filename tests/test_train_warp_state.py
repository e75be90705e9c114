"""MJX-Warp data holds scratch buffers shared by all worlds (contacts, constraint rows): per-world
selection (auto-reset) and GRPO's state branching must leave them whole and sized for the batch."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from train.rollout import select_where


def test_select_where_keeps_leaves_without_a_world_axis():
    mask = jnp.array([1.0, 0.0, 1.0])
    new = {"per_world": jnp.array([[1.0], [2.0], [3.0]]), "shared": jnp.arange(8.0)}
    old = {"per_world": jnp.array([[7.0], [8.0], [9.0]]), "shared": -jnp.arange(8.0)}
    out = select_where(mask, new, old)
    np.testing.assert_array_equal(out["per_world"], [[1.0], [8.0], [3.0]])
    np.testing.assert_array_equal(out["shared"], old["shared"])


@pytest.fixture(scope="module")
def warp_batched_env():
    from mjx_cdpr import EnvConfig
    from train.envs import BatchedEnv

    env = BatchedEnv(EnvConfig(impl="warp", render=False, domain_randomization=False), 2)
    state = jax.jit(env.reset)(jax.random.split(jax.random.PRNGKey(0), 2))
    return env, state


def test_branch_then_pick_round_trips_per_world_state_and_resizes_shared_buffers(warp_batched_env):
    env, state = warp_batched_env
    group = 3
    branched = env.branch(state, group)
    big = env._base_for(2 * group)._data_template
    for leaf, template in zip(jax.tree.leaves(branched.pipeline_state.data), jax.tree.leaves(big)):
        assert leaf.shape == template.shape or leaf.shape[0] == 2 * group
    np.testing.assert_array_equal(
        branched.pipeline_state.data.qpos[group : 2 * group],
        np.repeat(state.pipeline_state.data.qpos[1:2], group, axis=0),
    )
    picked = env.pick_branch(branched, group, jnp.array([2, 0]))
    assert jax.tree.structure(picked) == jax.tree.structure(state)
    small = env._base_for(2)._data_template
    for a, b, template in zip(
        jax.tree.leaves(picked.pipeline_state.data), jax.tree.leaves(state.pipeline_state.data), jax.tree.leaves(small)
    ):
        if b.shape == template.shape:  # shared scratch buffer: fresh, sized for 2 worlds
            assert a.shape == b.shape
        else:
            np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(picked.obs["proprio"], state.obs["proprio"])
