"""CDPREnv / make_env (Contract 1): structure, oracle rollouts, auto-reset, determinism, bad input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_cdpr import INSTRUCTIONS, EnvConfig
from mjx_cdpr.rewards import TERM_NAMES
from mjx_cdpr.tasks import DIRECTION_AXES

N = 4


def direction_oracle(instructions, magnitude=0.9, chunk=8):
    axes = np.asarray(DIRECTION_AXES)[np.asarray(instructions)]
    action = np.zeros((len(instructions), chunk, 5), np.float32)
    action[:, :, :2] = magnitude * axes[:, None, :]
    return jnp.asarray(action)


@pytest.mark.parametrize(
    "changes,field",
    [
        ({"impl": "cuda"}, "impl"),
        ({"impl": "jax", "render": True}, "render"),
        ({"camera_size": 4}, "camera_size"),
        ({"min_objects": 3, "max_objects": 2}, "max_objects"),
        ({"instructions": "everything"}, "instructions"),
        ({"object_xy_bound": 0.9}, "object_xy_bound"),
        ({"direction_success_distance": 0.3}, "direction_success_distance"),
        ({"light_intensity_range": (1.2, 0.8)}, "light_intensity_range"),
        ({"test_stream": 0}, "test_stream"),
        ({"val_stream": "2"}, "val_stream"),
        ({"ctrl_dt": -0.05}, "ctrl_dt"),
        ({"views": "top"}, "views"),
        ({"object_share": 1.5, "instructions": "all"}, "object_share"),
        ({"object_share": 0.5}, "object_share"),  # directions only: no object instruction to draw
    ],
)
def test_config_rejects_out_of_range(changes, field):
    with pytest.raises(ValueError, match=rf"EnvConfig\.{field}=.*must be"):
        EnvConfig(**{"impl": "warp", **changes})


def test_config_defaults_match_spec():
    cfg = EnvConfig()
    assert (cfg.impl, cfg.chunk, cfg.ctrl_dt, cfg.episode_decisions) == ("warp", 8, 0.05, 4)
    assert (cfg.min_objects, cfg.max_objects, cfg.min_object_gap, cfg.min_ee_distance) == (2, 3, 0.03, 0.12)
    assert (cfg.object_xy_bound, cfg.ee_start_xy_bound, cfg.ee_start_z) == (0.30, 0.18, 0.40)
    assert (cfg.direction_success_distance, cfg.object_success_radius, cfg.reward.proximity_weight) == (0.20, 0.05, 0.0)
    assert cfg.action_size == 40


def test_reset_matches_contract(warp_env):
    env = warp_env.env
    assert env.instructions == INSTRUCTIONS and env.action_size == 40
    state = warp_env.reset(warp_env.keys(0))
    obs = state.obs
    for cam in ("overview", "wrist"):
        assert obs[f"pixels/{cam}"].shape == (N, 48, 48, 3) and obs[f"pixels/{cam}"].dtype == jnp.uint8
    assert obs["proprio"].shape == (N, 5) and obs["proprio"].dtype == jnp.float32
    assert obs["instruction"].shape == (N,) and obs["instruction"].dtype == jnp.int32
    priv = state.info["privileged"]
    assert priv["object_pos"].shape == (N, 3, 3) and priv["target_pos"].shape == (N, 3)
    np.testing.assert_allclose(priv["ee_pos"], obs["proprio"][:, :3], atol=1e-6)
    np.testing.assert_allclose(obs["proprio"][:, 2], 0.40, atol=2e-3)
    assert set(TERM_NAMES) | {"success", "distance", "nan_actions"} <= set(state.metrics)
    assert float(jnp.abs(state.reward).sum()) == 0 and float(state.done.sum()) == 0
    # obs["critic"]: the target's offset from the tool and the tool's position (simulator state, training only)
    np.testing.assert_allclose(obs["critic"][:, :3], priv["target_pos"] - priv["tool_pos"], atol=1e-6)
    np.testing.assert_allclose(obs["critic"][:, 3:], priv["tool_pos"], atol=1e-6)
    # "move to <object>" is only ever drawn for objects in the scene.
    ids = np.asarray(state.pipeline_state.scene.object_ids)
    for world, instruction in enumerate(np.asarray(obs["instruction"])):
        if instruction >= 4:
            assert instruction - 4 in ids[world]


def test_unknown_instruction_and_wrong_action_shape(warp_env):
    key = jax.random.PRNGKey(0)
    with pytest.raises(ValueError, match="unknown instruction 'move up'"):
        warp_env.env.reset_with(key, "move up")
    with pytest.raises(ValueError, match="out of range"):
        warp_env.env.reset_with(key, 12)
    state = warp_env.reset(warp_env.keys(0))
    with pytest.raises(ValueError, match=r"action shape \(7, 5\) is wrong"):
        jax.eval_shape(warp_env.batched.step, state, jnp.zeros((N, 7, 5)))


def test_directional_oracle_succeeds_then_worlds_auto_reset(warp_env):
    instructions = np.arange(4)
    state = warp_env.reset_with(warp_env.keys(1), instructions)
    start = np.asarray(state.info["privileged"]["start_pos"])
    action = direction_oracle(instructions)
    finished = np.zeros(N, bool)
    for _ in range(3):
        before = state
        state = warp_env.step(state, action)
        reward = np.asarray(state.reward)
        terms = sum(np.asarray(state.metrics[name]) for name in TERM_NAMES)
        np.testing.assert_allclose(reward, terms, rtol=1e-5, atol=1e-6)
        live = ~finished
        assert np.all(reward[live] > 0), reward  # progress towards the goal is rewarded
        done = np.asarray(state.done) > 0
        success = np.asarray(state.info["success"]) > 0
        np.testing.assert_array_equal(done[live] & ~success[live], np.asarray(state.info["truncation"])[live] > 0)
        for w in np.flatnonzero(done & live):
            # The next observation is a fresh episode: new scene, EE back at a start pose, steps reset.
            fresh = np.asarray(state.info["privileged"]["start_pos"][w])
            assert not np.allclose(fresh, np.asarray(before.info["privileged"]["start_pos"][w]))
            np.testing.assert_allclose(np.asarray(state.obs["proprio"][w, :3]), fresh, atol=1e-5)
        finished |= success
    assert finished.all(), "a scripted move along the commanded axis must reach 0.20 m within 3 decisions"
    assert state.info["steps"].shape == (N,)
    del start


def test_move_to_object_progress(warp_env):
    instructions = 4 + np.array([0, 3, 5, 7])
    state = warp_env.reset_with(warp_env.keys(2), instructions)
    priv = state.info["privileged"]
    delta = np.asarray(priv["target_pos"][:, :2] - priv["ee_pos"][:, :2])
    per_sub = np.clip(delta / 8 / 0.015, -0.9, 0.9)
    action = np.zeros((N, 8, 5), np.float32)
    action[:, :, :2] = per_sub[:, None, :]
    nxt = warp_env.step(state, jnp.asarray(action))
    assert np.all(np.asarray(nxt.metrics["distance"]) < np.asarray(state.metrics["distance"]))
    assert np.all(np.asarray(nxt.metrics["reward/progress"]) > 0)


def test_nan_actions_are_sanitised_and_counted(warp_env):
    state = warp_env.reset_with(warp_env.keys(3), np.arange(4))
    action = np.zeros((N, 8, 5), np.float32)
    action[0, 0, 0] = np.nan
    action[0, 3, 4] = np.nan
    action[1, 5, 2] = np.inf
    nxt = warp_env.step(state, jnp.asarray(action))
    np.testing.assert_array_equal(nxt.metrics["nan_actions"], [2, 1, 0, 0])
    for leaf in jax.tree.leaves((nxt.obs["proprio"], nxt.reward, nxt.pipeline_state.data.qpos)):
        assert np.all(np.isfinite(np.asarray(leaf)))


def test_same_key_same_trajectory(warp_env):
    keys, instructions = warp_env.keys(4), np.array([0, 5, 2, 9])
    action = direction_oracle([1, 2, 3, 0], magnitude=0.6)
    a = warp_env.step(warp_env.reset_with(keys, instructions), action)
    b = warp_env.step(warp_env.reset_with(keys, instructions), action)
    for x, y in zip(
        jax.tree.leaves((a.obs, a.reward, a.info["privileged"])),
        jax.tree.leaves((b.obs, b.reward, b.info["privileged"])),
    ):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    other = warp_env.reset_with(warp_env.keys(5), instructions)
    assert not np.allclose(
        np.asarray(other.info["privileged"]["start_pos"]), np.asarray(a.info["privileged"]["start_pos"])
    )


@pytest.mark.slow
def test_jax_impl_physics():
    """impl="jax" (state only): a scripted move goes the commanded way, deterministically."""
    from mjx_cdpr import CDPREnv

    env = CDPREnv(EnvConfig(impl="jax", render=False), num_worlds=2)
    instructions = np.array([1, 2])
    action = direction_oracle(instructions)

    @jax.jit
    def reset_and_step(keys):  # one compile for both (MJX-JAX compiles slowly on CPU)
        state = jax.vmap(env.reset_with)(keys, jnp.asarray(instructions))
        return state, jax.vmap(env.step)(state, action)

    keys = jax.random.split(jax.random.PRNGKey(6), 2)
    state, nxt = reset_and_step(keys)
    assert "pixels/overview" not in state.obs and nxt.obs["proprio"].shape == (2, 5)
    moved = np.asarray(nxt.obs["proprio"][:, :2] - state.obs["proprio"][:, :2])
    axes = np.asarray(DIRECTION_AXES)[instructions]
    along = np.sum(moved * axes, axis=-1)
    assert np.all(along > 0.08) and np.all(np.abs(np.sum(moved * axes[:, ::-1], axis=-1)) < 0.02), moved
    assert np.all(np.asarray(nxt.reward) > 0)
    _, again = reset_and_step(keys)
    np.testing.assert_array_equal(np.asarray(again.obs["proprio"]), np.asarray(nxt.obs["proprio"]))


def test_parked_objects_hover_untouched_and_placed_objects_fall(warp_env):
    """Parked objects are gravity-compensated (no contacts, they never move); a scene's objects are not:
    lifted 2 cm above the table they drop back onto it."""
    env = warp_env.env
    idx = env.index
    state = warp_env.reset(warp_env.keys(11))
    scene = state.pipeline_state.scene
    lifted = scene.object_pos.at[..., 2].add(jnp.where(scene.present, 0.02, 0.0))
    state = warp_env.reset_to(scene.replace(object_pos=lifted), state.obs["instruction"])
    step = jax.jit(jax.vmap(env.step))
    for _ in range(2):
        state = step(state, jnp.zeros((N, env.config.chunk, 5)))
    data = state.pipeline_state.data
    pos = np.asarray(data.xpos[:, idx.object_body_ids])
    present = np.asarray(scene.present)
    assert present.sum(axis=1).min() >= 2 and (~present).sum(axis=1).min() >= 5
    park = np.broadcast_to(idx.park_positions.astype(pos.dtype), pos.shape)
    np.testing.assert_array_equal(pos[~present], park[~present])
    rest_z = np.broadcast_to(idx.object_rest_z, present.shape)
    np.testing.assert_allclose(pos[..., 2][present], rest_z[present], atol=4e-3)
    np.testing.assert_allclose(pos[..., :2][present], np.asarray(lifted)[..., :2][present], atol=5e-3)


def test_warp_linesearch_notice_off_overflow_warnings_on(warp_env):
    from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType

    flags = OverflowType(int(warp_env.env.mx.opt._impl.warn_overflow))
    assert OverflowType.LS_ITERATIONS not in flags
    for kept in (OverflowType.NEFC, OverflowType.NARROWPHASE, OverflowType.BROADPHASE):
        assert kept in flags


def _object_oracle_episode(compiled, seed):
    """Three decisions of the privileged oracle (straight at the target) on move-to-<object> scenes."""
    from train.eval.validator import oracle_actions

    state = compiled.reset_with(compiled.keys(seed), 4 + np.array([0, 2, 5, 7]))
    steps = []
    for _ in range(3):
        state = compiled.step(state, oracle_actions(state, compiled.env.config.chunk))
        steps.append(state)
    return steps


def test_hold_runs_past_first_passage_and_pays_every_subaction_inside(warp_env):
    """env.hold (ours): a training episode that reaches the object must go on to its limit, and each sub-action
    within the radius earns the success bonus; the paper's (warp_env) ends it there, paying the bonus once. Without
    hold's two changes nothing in training pays for stopping at the object."""
    from conftest import CompiledEnv

    radius = warp_env.env.config.object_success_radius
    hold = CompiledEnv(warp_env.env.config.replace(render=False, hold=True), N)
    for step_no, state in enumerate(_object_oracle_episode(hold, seed=5)):
        inside = np.asarray(state.info["subaction_distance"]) <= radius
        np.testing.assert_allclose(np.asarray(state.metrics["reward/success"]), inside.sum(axis=1), rtol=1e-6)
        expected_done = step_no == 2  # the limit, not success, ends a held episode
        assert np.all((np.asarray(state.done) > 0) == expected_done)
    assert np.sum(inside.sum(axis=1) > 1) >= 2, "the oracle must hold the tool inside the radius in most worlds"
    for state in _object_oracle_episode(warp_env, seed=5):
        assert np.all(np.asarray(state.metrics["reward/success"]) <= 1.0 + 1e-6)
        success = np.asarray(state.info["success"]) > 0
        assert np.all(np.asarray(state.done)[success] > 0)  # the paper's: first passage ends the episode
