"""What made the GPU iteration faster, pinned where a CPU can check it: the small policy's size, dtype and
token count, the prompt table cut to its longest prompt, and one render and one policy forward per
decision in the rollouts (the loop before rendered twice and ran the policy twice per decision)."""

import jax
import jax.numpy as jnp
from conftest import train_test_config
from train_pointmass import PointMassEnv

from mjx_cdpr.batched import BatchedEnv
from policies import get_config
from policies.flops import forward_flops_per_sample
from train.algos import grpo as grpo_lib
from train.algos.rollout import rollout, world_keys
from train.run.config import load_config
from train.run.trainer import build_policy, policy_config


def test_small_policy_is_bf16_and_about_a_gigaflop_per_decision():
    cfg = load_config("gpu")
    pcfg = policy_config(cfg, cfg.env, value_head=True)
    assert pcfg.name == "small" and pcfg.dtype == "bfloat16" and pcfg.param_dtype == "float32"
    assert pcfg.proprio_dim == 0 and pcfg.camera_size == pcfg.tower_size == 64 and pcfg.patch_size == 8
    prompt = 17  # BOS + "in : what action should the robot take to move to baseball ? out :" + marker
    assert pcfg.sequence_length(prompt) == 186  # 1 + 2 x 64 image tokens + 16 + 40 action tokens + EOS
    assert forward_flops_per_sample(pcfg, prompt) < 1.2e9  # the 2026-12-13 small policy: 4.1e9
    before = get_config("small", **load_config("bench/configs/gpu-2026-12-13.yaml").policy.overrides)
    assert forward_flops_per_sample(before, prompt) > 3.5 * forward_flops_per_sample(pcfg, prompt)


def test_prompt_table_is_cut_to_the_longest_prompt():
    cfg = train_test_config("unused")
    agent, *_ = build_policy(cfg, cfg.env, value_head=True)
    widths = agent.mask_table.sum(axis=1)
    assert agent.token_table.shape == (12, int(widths.max())) < (12, cfg.policy.max_prompt_len)


class Counting:
    """Counts, at trace time, the renders and policy forwards a rollout program contains."""

    def __init__(self, env, agent):
        self.observes = self.forwards = 0
        self.env, self.agent = env, agent
        observe, forward = env.observe, agent.forward

        def counted_observe(state):
            self.observes += 1
            return observe(state)

        def counted_forward(params, obs):
            self.forwards += 1
            return forward(params, obs)

        env.observe = counted_observe
        object.__setattr__(agent, "forward", counted_forward)


def _parts(cfg):
    env = BatchedEnv(cfg.env, 4, base_env_factory=PointMassEnv)
    agent, trainable, frozen, _ = build_policy(cfg, cfg.env, value_head=True)
    keys = world_keys(jax.random.PRNGKey(0), 3, 4)
    state = env.reset(jax.random.split(jax.random.PRNGKey(1), 4))
    return env, agent, (trainable, frozen), state, keys


def test_rollout_renders_once_and_runs_the_policy_once_per_decision():
    cfg = train_test_config("unused")
    for bootstrap, observes, forwards in ((False, 1, 2), (True, 2, 3)):
        env, agent, params, state, keys = _parts(cfg)
        count = Counting(env, agent)
        jax.make_jaxpr(lambda p, s, k: rollout(env, agent, p, s, k, k, bootstrap))(params, state, keys)
        # The scan body is traced once: per decision one observe (two with the bootstrap's final view);
        # forwards: the decision's, the bootstrap's, and the last value after the scan.
        assert (count.observes, count.forwards) == (observes, forwards), bootstrap


def test_step_groups_render_only_the_continuing_candidate():
    cfg = train_test_config("unused", stage="grpo")
    env, agent, params, state, keys = _parts(cfg)
    count = Counting(env, agent)
    renders = []
    observe = env.observe
    env.observe = lambda s: (renders.append(s.reward.shape[0]), observe(s))[1]
    cand = jax.vmap(lambda k: k.reshape(4, 2, 2))(world_keys(jax.random.PRNGKey(2), 3, 8))
    jax.make_jaxpr(lambda p, s: grpo_lib.step_group_rollout(env, agent, p, s, cand, keys, keys, cfg.grpo))(
        params, state
    )
    assert renders == [4] and count.forwards == 1  # B worlds rendered, not B x G; one forward per decision
    assert jnp.asarray(cand).shape == (3, 4, 2, 2)
