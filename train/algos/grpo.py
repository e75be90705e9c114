"""GRPO: group-relative advantages, no value head.

Two group forms (rl.md):
  * episode groups: G worlds start from one identical reset (same key and instruction),
    sample with different keys; advantage from the group's episode returns.
  * step groups (the paper's): at every decision the batched state is copied G times,
    G candidate chunks run from the bit-identical copies, each is scored by its reward
    relative to its group, and one candidate continues the episode.
Loss: PPO-clip on the chunk log-prob + entropy bonus + optional k3 KL to the frozen
starting policy.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from train.algos.ppo import with_aux
from train.algos.rollout import EpisodeEnds, EpisodeTrace, policy_obs, success_of, world_major

STD_FLOOR = 1e-6


def group_advantages(scores, clip: float = 6.0):
    """scores (..., G): (s - mean) / max(std, 1e-6) within the last axis, clipped to +-clip."""
    mean = jnp.mean(scores, axis=-1, keepdims=True)
    std = jnp.std(scores, axis=-1, keepdims=True)
    return jnp.clip((scores - mean) / jnp.maximum(std, STD_FLOOR), -clip, clip)


class GroupBatch(NamedTuple):
    obs: dict  # (T, B, ...)
    action: jax.Array  # (T, B, K, chunk, 5): K candidates per obs (K = G step mode, 1 episode mode)
    log_prob: jax.Array  # (T, B, K)
    advantages: jax.Array  # (T, B, K)
    mask: jax.Array  # (T, B, K) 1 where the sample counts
    reward: jax.Array  # (T, B) reward of the path actually followed
    done: jax.Array  # (T, B)
    success: jax.Array  # (T, B)
    episode_return: jax.Array  # (T, B) return of the followed episode where it ended, else 0
    nan_actions: jax.Array  # (T, B) non-finite action entries the env replaced by 0 (all candidates)
    ends: EpisodeEnds | None = None  # (T, B) distances of the followed episodes that ended there


def step_group_rollout(env, agent, params, state, candidate_keys, choice_keys, reset_keys, cfg):
    """candidate_keys (T, B, G, 2); choice_keys, reset_keys (T, B, 2)."""
    group = cfg.group_size

    def step(carry, keys):
        state, trace = carry
        cand_key, choice_key, reset_key = keys
        out = agent.forward(params, state.obs)
        sample = jax.vmap(jax.vmap(lambda k, m: agent.sample_fn(k, m[None], out.log_std), (0, None)))
        action, log_prob = sample(cand_key, out.mean)
        action, log_prob = action[:, :, 0], log_prob[:, :, 0]  # (B, G, ...), (B, G)
        stepped = env.advance(env.branch(state, group), action.reshape((-1,) + action.shape[2:]))
        rewards = stepped.reward.reshape(-1, group)
        advantages = group_advantages(rewards, cfg.adv_clip)
        if cfg.continue_with == "best":
            choice = jnp.argmax(rewards, axis=-1)
        else:
            choice = jax.vmap(lambda k: jax.random.randint(k, (), 0, group))(choice_key)
        # Only the continuing candidate is rendered, after the worlds that ended restart.
        next_state = env.observe(env.reset_done(env.pick(stepped, group, choice), reset_key))
        done = next_state.done.astype(jnp.float32)
        trace, episode_return, ends = trace.advance(next_state)
        record = GroupBatch(
            obs=policy_obs(state.obs),
            action=action,
            log_prob=log_prob,
            advantages=advantages,
            mask=jnp.ones_like(log_prob),
            reward=next_state.reward,
            done=done,
            success=success_of(next_state),
            episode_return=episode_return,
            nan_actions=jnp.sum(stepped.metrics["nan_actions"].reshape(-1, group), axis=-1),
            ends=ends,
        )
        return (next_state, trace), record

    start = (state, EpisodeTrace.begin(state))
    (state, _), batch = jax.lax.scan(step, start, (candidate_keys, choice_keys, reset_keys))
    return state, batch


def episode_group_rollout(env, agent, params, group_reset_keys, instructions, sample_keys, cfg):
    """group_reset_keys (B // G, 2) and instructions (B // G,) per group; sample_keys (T, B, 2).

    Runs one episode per world (T = episode length, no auto-reset); steps after a
    world's episode ended are masked out.
    """
    group = cfg.group_size
    state = env.reset_with(jnp.repeat(group_reset_keys, group, axis=0), jnp.repeat(instructions, group, axis=0))

    def step(carry, keys):
        state, alive, trace = carry
        action, log_prob, _ = agent.act(params, state.obs, keys)
        next_state = env.observe(env.advance(state, action))  # one episode per world: no auto-reset
        done = next_state.done.astype(jnp.float32)
        ended = next_state.replace(done=done * alive, reward=next_state.reward * alive)
        trace, _, ends = trace.advance(ended)
        record = (
            policy_obs(state.obs),
            action,
            log_prob,
            next_state.reward * alive,
            done * alive,
            success_of(next_state) * alive,
            alive,
            next_state.metrics["nan_actions"] * alive,
            ends,
        )
        return (next_state, alive * (1.0 - done), trace), record

    alive = jnp.ones(sample_keys.shape[1], jnp.float32)
    (state, _, _), (obs, action, log_prob, reward, done, success, mask, nan, ends) = jax.lax.scan(
        step, (state, alive, EpisodeTrace.begin(state)), sample_keys
    )
    returns = jnp.sum(reward, axis=0)
    advantages = group_advantages(returns.reshape(-1, group), cfg.adv_clip).reshape(-1)
    batch = GroupBatch(
        obs=obs,
        action=action[:, :, None],
        log_prob=log_prob[:, :, None],
        advantages=(advantages[None, :] * mask)[:, :, None],
        mask=mask[:, :, None],
        reward=reward,
        done=done,
        success=success,
        episode_return=done * returns[None, :],
        nan_actions=nan,
        ends=ends,
    )
    return state, batch, returns


def grpo_loss_terms(log_prob, ref_log_prob, entropy, batch, cfg):
    """log_prob, ref_log_prob: (N, K); entropy: (N,). Masked PPO-clip + entropy + k3 KL."""
    mask = batch["mask"]
    denom = jnp.maximum(jnp.sum(mask), 1.0)
    ratio = jnp.exp(log_prob - batch["log_prob"])
    advantages = batch["advantages"]
    surrogate = jnp.minimum(ratio * advantages, jnp.clip(ratio, 1.0 - cfg.clip, 1.0 + cfg.clip) * advantages)
    policy_loss = -jnp.sum(surrogate * mask) / denom
    obs_mask = jnp.max(mask, axis=-1)
    entropy_mean = jnp.sum(entropy * obs_mask) / jnp.maximum(jnp.sum(obs_mask), 1.0)
    log_ratio_ref = ref_log_prob - log_prob
    kl = jnp.sum((jnp.exp(log_ratio_ref) - log_ratio_ref - 1.0) * mask) / denom
    loss = policy_loss - cfg.ent_coef * entropy_mean + cfg.kl_coef * kl
    stats = {
        "policy_loss": policy_loss,
        "entropy": entropy_mean,
        "kl_ref": kl,
        "clip_fraction": jnp.sum((jnp.abs(ratio - 1.0) > cfg.clip) * mask) / denom,
        "approx_kl": jnp.sum(((ratio - 1.0) - (log_prob - batch["log_prob"])) * mask) / denom,
    }
    return loss, stats


def candidate_log_probs(agent, out, actions):
    """actions (N, K, chunk, 5) -> (N, K) under one forward pass per obs."""
    return jax.vmap(lambda a: agent.log_prob_fn(out.mean, out.log_std, a), in_axes=1, out_axes=1)(actions)


def grpo_batch(batch: GroupBatch) -> dict:
    fields = {
        "obs": batch.obs,
        "action": batch.action,
        "log_prob": batch.log_prob,
        "advantages": batch.advantages,
        "mask": batch.mask,
    }
    return world_major(fields)


def make_grpo_loss(agent, frozen, ref_trainable, cfg):
    def loss_fn(trainable, batch):
        out = agent.forward((trainable, frozen), batch["obs"])
        log_prob = candidate_log_probs(agent, out, batch["action"])
        if cfg.kl_coef > 0:
            ref_out = agent.forward((jax.lax.stop_gradient(ref_trainable), frozen), batch["obs"])
            ref_log_prob = jax.lax.stop_gradient(candidate_log_probs(agent, ref_out, batch["action"]))
        else:
            ref_log_prob = jax.lax.stop_gradient(log_prob)
        entropy = agent.entropy_fn(out.mean, out.log_std)
        loss, stats = grpo_loss_terms(log_prob, ref_log_prob, entropy, batch, cfg)
        return with_aux(loss, stats, out, batch["obs"], cfg)

    return loss_fn
