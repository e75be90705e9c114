"""brax's own training pieces on CDPREnv (state-only: impl="warp" on Warp's CPU device, render off, 2 worlds).

What this file pins down (docs/brax.md says the same in prose), for brax 0.14.2 + jax 0.10.2:
  * works as it is: brax's training wrappers (VmapWrapper + EpisodeWrapper + AutoResetWrapper) stepping
    CDPREnv under jit, brax's PPO networks acting on obs["state"], brax's acting.generate_unroll;
  * `brax.training.agents.ppo.train` itself stops at `jax.device_put_replicated` (removed in jax 0.10.0;
    brax 0.14.2 is the newest brax, and flax 0.12.8 needs jax >= 0.10.0: no pair within the pins);
  * two env-side gaps, each with a small wrapper: CDPREnv.step rebuilds `metrics`, dropping the "reward"
    key brax's EvalWrapper (the Evaluator) adds, so the EpisodeWrapper's scan carry changes structure;
    and brax's running-statistics init reads `shape[-1:]` of every obs leaf, so the scalar
    obs["instruction"] gets a (num_envs,) shape and the first PPO update fails a shape check;
  * with the drop-in for device_put_replicated and those two wrappers, brax's PPO trains on CDPREnv.
Bugs caught: a CDPREnv change that breaks brax's wrappers, networks or unrolls; a brax/jax change that
makes the documented failures or workarounds wrong (then update docs/brax.md).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

brax = pytest.importorskip("brax")

from brax.envs.base import Wrapper  # noqa: E402
from brax.envs.wrappers import training  # noqa: E402
from brax.training import acting  # noqa: E402
from brax.training.acme import running_statistics, specs  # noqa: E402
from brax.training.agents.ppo import networks as ppo_networks  # noqa: E402
from brax.training.agents.ppo import train as ppo  # noqa: E402

from mjx_cdpr import CDPREnv, EnvConfig  # noqa: E402

WORLDS, EPISODE = 2, 3


class StateOnly(Wrapper):
    """obs = {"state": obs["state"]}: every leaf has a feature axis, as brax's normalizer assumes."""

    def reset(self, rng):
        state = self.env.reset(rng)
        return state.replace(obs={"state": state.obs["state"]})

    def step(self, state, action):
        stepped = self.env.step(state, action)
        return stepped.replace(obs={"state": stepped.obs["state"]})


def device_put_replicated(x, devices):
    """The drop-in for the removed jax.device_put_replicated (jax's pmap migration guide): stack one copy
    per device, sharded over them."""
    from jax.sharding import Mesh, NamedSharding
    from jax.sharding import PartitionSpec as P

    sharding = NamedSharding(Mesh(np.array(devices), ("d",)), P("d"))
    return jax.tree.map(lambda a: jax.device_put(jnp.stack([jnp.asarray(a)] * len(devices)), sharding), x)


@pytest.fixture(scope="module")
def env():
    # two sub-actions a decision instead of eight: brax's wiring is under test, not the physics (a quarter of
    # the Warp CPU steps in brax's PPO, unrolls and evaluator)
    cfg = EnvConfig(
        impl="warp",
        render=False,
        instructions="directions",
        domain_randomization=False,
        episode_decisions=EPISODE,
        chunk=2,
    )
    return CDPREnv(cfg, num_worlds=WORLDS)


@pytest.fixture(scope="module")
def wrapped(env):
    return training.wrap(env, episode_length=EPISODE)


@pytest.fixture(scope="module")
def networks(env):
    """brax's PPO networks on the env's dict observation (policy_obs_key / value_obs_key default "state")."""
    net = ppo_networks.make_ppo_networks(env.observation_size, env.action_size)
    key_p, key_v = jax.random.split(jax.random.PRNGKey(0))
    normalizer = running_statistics.init_state({"state": specs.Array((env.state_size,), jnp.dtype("float32"))})
    params = (normalizer, net.policy_network.init(key_p), net.value_network.init(key_v))
    return net, params


def test_env_observation_has_the_state_vector_brax_reads(env):
    sizes = env.observation_size
    assert sizes["state"] == (env.state_size,) == (env.config.proprio_size + len(env.instructions),)
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    one_hot = state.obs["state"][env.config.proprio_size :]
    assert float(one_hot.sum()) == 1.0 and int(jnp.argmax(one_hot)) == int(state.obs["instruction"])


def test_training_wrappers_step_cdpr_env_under_jit(env, wrapped):
    state = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(1), WORLDS))
    assert state.obs["state"].shape == (WORLDS, env.state_size)
    step = jax.jit(wrapped.step)
    zeros = jnp.zeros((WORLDS, env.action_size))
    steps = []
    for _ in range(EPISODE + 1):
        state = step(state, zeros)
        steps.append(np.asarray(state.info["steps"]))
    # EpisodeWrapper counts decisions and ends the episode at the limit; AutoResetWrapper starts a new one
    np.testing.assert_array_equal(np.stack(steps)[:, 0], [1, 2, EPISODE, 1])
    assert set(state.info["episode_metrics"]) >= {"sum_reward", "length", "success", "reward/progress"}
    assert np.all(np.isfinite(np.asarray(state.obs["state"])))


def test_ppo_networks_act_on_the_state_observation(env, wrapped, networks):
    net, params = networks
    policy = ppo_networks.make_inference_fn(net)(params, deterministic=False)
    state = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(2), WORLDS))
    actions, extras = jax.jit(policy)(state.obs, jax.random.PRNGKey(3))
    assert actions.shape == (WORLDS, env.action_size)
    assert float(jnp.abs(actions).max()) <= 1.0  # tanh-normal: the env's action range
    assert {"log_prob", "raw_action"} <= set(extras)
    # the policy reads obs["state"] only: changing the instruction's one-hot changes the action
    flipped = dict(state.obs, state=state.obs["state"].at[:, env.config.proprio_size :].set(0.0))
    det = ppo_networks.make_inference_fn(net)(params, deterministic=True)
    a, _ = det(state.obs, jax.random.PRNGKey(0))
    b, _ = det(flipped, jax.random.PRNGKey(0))
    assert float(jnp.abs(a - b).max()) > 0


def test_generate_unroll_collects_transitions(env, wrapped, networks):
    net, params = networks
    policy = ppo_networks.make_inference_fn(net)(params)
    state = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(4), WORLDS))
    unroll = jax.jit(lambda s, k: acting.generate_unroll(wrapped, s, policy, k, EPISODE, extra_fields=("truncation",)))
    final, data = unroll(state, jax.random.PRNGKey(5))
    assert data.observation["state"].shape == (EPISODE, WORLDS, env.state_size)
    assert data.action.shape == (EPISODE, WORLDS, env.action_size)
    assert data.reward.shape == (EPISODE, WORLDS) and np.all(np.isfinite(np.asarray(data.reward)))
    truncated = np.asarray(data.extras["state_extras"]["truncation"])[-1]
    assert np.all(truncated + np.asarray(data.discount)[-1] >= 1)  # each world ended (limit) or is running on


def test_evaluator_runs_on_the_env_as_it_is(env, networks):
    """Catches CDPREnv.step dropping metric keys that outer wrappers add (EvalWrapper's "reward"): the
    evaluator's scan then fails with a pytree-structure TypeError."""
    net, params = networks
    make_policy = ppo_networks.make_inference_fn(net)
    evaluator = acting.Evaluator(training.wrap(env, EPISODE), make_policy, WORLDS, EPISODE, 1, jax.random.PRNGKey(6))
    metrics = evaluator.run_evaluation(params, {})
    assert np.isfinite(metrics["eval/episode_reward"])
    assert 0.0 <= metrics["eval/episode_success"] <= EPISODE


def _ppo_kwargs(progress):
    return dict(
        num_timesteps=3 * WORLDS * 4 * 2,  # 3 training steps of batch_size * unroll_length * minibatches
        num_envs=WORLDS,
        episode_length=EPISODE,
        unroll_length=4,
        batch_size=WORLDS,
        num_minibatches=2,
        num_updates_per_batch=1,
        num_evals=2,
        num_eval_envs=WORLDS,
        max_devices_per_host=1,
        seed=0,
        progress_fn=lambda step, metrics: progress.append((step, metrics)),
    )


def test_brax_ppo_train_stops_at_device_put_replicated(env):
    """The pinned pair as a brax user meets it: jax 0.10 removed what brax 0.14.2's PPO calls."""
    assert not hasattr(jax, "device_put_replicated")
    with pytest.raises(AttributeError, match="device_put_replicated"):
        ppo.train(StateOnly(env), **_ppo_kwargs([]))


@pytest.mark.slow
def test_brax_ppo_trains_with_the_drop_in_and_two_wrappers(env, monkeypatch):
    monkeypatch.setattr(jax, "device_put_replicated", device_put_replicated, raising=False)
    progress = []
    make_policy, params, _ = ppo.train(StateOnly(env), **_ppo_kwargs(progress))
    assert [step for step, _ in progress] == [0, 3 * WORLDS * 4 * 2]  # the first eval, and after 3 updates
    for _, metrics in progress:
        assert np.isfinite(metrics["eval/episode_reward"])
    policy = make_policy(params, deterministic=True)
    obs = {"state": jnp.zeros((WORLDS, env.state_size))}
    actions, _ = jax.jit(policy)(obs, jax.random.PRNGKey(0))
    assert actions.shape == (WORLDS, env.action_size) and np.all(np.isfinite(np.asarray(actions)))
