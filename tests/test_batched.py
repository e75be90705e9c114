"""mjx_cdpr.batched: per-world selection, GRPO branch / pick, and MJX-Warp's shared scratch buffers
(contacts, constraint rows) kept whole and sized for the batch through auto-reset and branching."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_cdpr.batched import branch_leaf, pick_leaf, select_where


def test_select_where_keeps_leaves_without_a_world_axis():
    mask = jnp.array([1.0, 0.0, 1.0])
    new = {"per_world": jnp.array([[1.0], [2.0], [3.0]]), "shared": jnp.arange(8.0)}
    old = {"per_world": jnp.array([[7.0], [8.0], [9.0]]), "shared": -jnp.arange(8.0)}
    out = select_where(mask, new, old)
    np.testing.assert_array_equal(out["per_world"], [[1.0], [8.0], [3.0]])
    np.testing.assert_array_equal(out["shared"], old["shared"])


def test_branch_copies_each_world_and_pick_keeps_the_chosen_candidate():
    """Candidates made distinct after branching, so a wrong index or a wrong group layout is caught."""
    q = jnp.arange(6.0).reshape(3, 2)
    copies = branch_leaf(q, 4)
    assert copies.shape == (12, 2)
    for w in range(3):
        for g in range(4):
            np.testing.assert_array_equal(copies[w * 4 + g], q[w])
    candidates = copies + 100.0 * jnp.tile(jnp.arange(4.0), 3)[:, None]  # candidate g of every world: +100 g
    choice = jnp.array([3, 0, 2])
    picked = pick_leaf(candidates, 4, choice)
    np.testing.assert_array_equal(picked, q + 100.0 * choice[:, None])


@pytest.fixture(scope="module")
def warp_batched_env():
    from mjx_cdpr import EnvConfig
    from mjx_cdpr.batched import BatchedEnv

    env = BatchedEnv(EnvConfig(impl="warp", render=False, domain_randomization=False), 2)
    state = jax.jit(env.reset)(jax.random.split(jax.random.PRNGKey(0), 2))
    return env, state


def test_branch_then_pick_resizes_shared_buffers_and_keeps_the_chosen_world_state(warp_batched_env):
    env, state = warp_batched_env
    group = 3
    branched = env.branch(state, group)
    big = env._base_for(2 * group).data_template
    for leaf, template in zip(jax.tree.leaves(branched.pipeline_state.data), jax.tree.leaves(big)):
        assert leaf.shape == template.shape or leaf.shape[0] == 2 * group
    np.testing.assert_array_equal(
        branched.pipeline_state.data.qpos[group : 2 * group],
        np.repeat(state.pipeline_state.data.qpos[1:2], group, axis=0),
    )
    offset = jnp.tile(jnp.arange(group, dtype=jnp.float32), 2)  # candidate g: qpos + g
    marked = branched.replace(
        pipeline_state=branched.pipeline_state.replace(
            data=branched.pipeline_state.data.replace(qpos=branched.pipeline_state.data.qpos + offset[:, None])
        )
    )
    choice = jnp.array([2, 0])
    picked = env.pick(marked, group, choice)
    assert jax.tree.structure(picked) == jax.tree.structure(state)
    small = env._base_for(2).data_template
    np.testing.assert_array_equal(
        picked.pipeline_state.data.qpos, state.pipeline_state.data.qpos + choice[:, None].astype(jnp.float32)
    )
    for a, b, template in zip(
        jax.tree.leaves(picked.pipeline_state.data), jax.tree.leaves(state.pipeline_state.data), jax.tree.leaves(small)
    ):
        if b.shape == template.shape:  # shared scratch buffer: fresh, sized for 2 worlds
            assert a.shape == b.shape
    np.testing.assert_array_equal(picked.obs["proprio"], state.obs["proprio"])


def test_branched_candidates_score_by_their_own_actions(warp_batched_env):
    """Real MJX-Warp env: candidates branched from one state and given the same chunk score the same; the
    one given another chunk scores differently (a branch that mixed up worlds or buffers would not)."""
    env, state = warp_batched_env
    group = 3
    chunk = env.config.chunk
    towards = jnp.zeros((2, chunk, 5)).at[:, :, 0].set(0.8)
    actions = jnp.repeat(towards, group, axis=0).at[1, :, 0].set(-0.8)  # world 0, candidate 1 goes the other way
    stepped = jax.jit(lambda s, a: env.advance(env.branch(s, group), a))(state, actions)
    start = jnp.repeat(state.info["privileged"]["ee_pos"], group, axis=0)
    moved = np.asarray(stepped.info["privileged"]["ee_pos"] - start)
    reward = np.asarray(stepped.reward)
    assert moved[1, 0] < -0.05 < 0.05 < moved[0, 0]
    for a, b in ((0, 2), (3, 4), (3, 5)):
        np.testing.assert_allclose(moved[a], moved[b], atol=1e-6)
        assert reward[a] == pytest.approx(reward[b], abs=1e-5)
    assert reward[1] != pytest.approx(reward[0], abs=1e-3)
