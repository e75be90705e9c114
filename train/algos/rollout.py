"""Batched rollouts: one jitted lax.scan over decisions for every world at once.

Per decision: obs -> policy sample (one chunk) -> env step (physics, auto-reset of the worlds that
ended, one render). Keys are given per world and per step ((T, B, 2) arrays), so the same worlds get
the same randomness however the batch is sharded over devices.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from mjx_cdpr.tasks import NUM_DIRECTIONS
from train.algos.agent import IMAGE_KEYS

# What a rollout keeps of each observation. "critic" (simulator state) reaches only the value head and the
# auxiliary loss (Agent.forward), never the action.
POLICY_OBS_KEYS = IMAGE_KEYS + ("proprio", "instruction", "critic")
FAMILIES = {"dir": lambda ids: ids < NUM_DIRECTIONS, "obj": lambda ids: ids >= NUM_DIRECTIONS}


class EpisodeEnds(NamedTuple):
    """Per (step, world): the distances of the episode that ended there (0 where none ended)."""

    start_distance: jax.Array  # distance to the target at the episode's reset
    closest: jax.Array  # closest approach over the episode's sub-actions
    final_distance: jax.Array  # distance when it ended


class EpisodeTrace(NamedTuple):
    """Running per-world facts of the episodes in progress, carried through a rollout scan."""

    episode_return: jax.Array
    start_distance: jax.Array
    closest: jax.Array

    @classmethod
    def begin(cls, state) -> EpisodeTrace:
        start = state.info["start_distance"]
        return cls(jnp.zeros_like(start), start, start)

    def advance(self, next_state) -> tuple[EpisodeTrace, jax.Array, EpisodeEnds]:
        """After a step (auto-reset included): the new trace, the ended episodes' returns and their ends."""
        done = next_state.done.astype(jnp.float32)
        episode_return = self.episode_return + next_state.reward
        closest = jnp.minimum(self.closest, next_state.metrics["closest_distance"])
        ends = EpisodeEnds(self.start_distance * done, closest * done, next_state.metrics["distance"] * done)
        fresh = next_state.info["start_distance"]  # the next episode's, where one ended and restarted
        trace = EpisodeTrace(
            episode_return * (1.0 - done),
            jnp.where(done > 0, fresh, self.start_distance),
            jnp.where(done > 0, fresh, closest),
        )
        return trace, episode_return * done, ends


class Transition(NamedTuple):
    obs: dict  # uint8 images, int32 instruction ids, float32 proprio
    action: jax.Array  # (B, chunk, 5) in (-1, 1)
    log_prob: jax.Array  # (B,) chunk log-prob
    value: jax.Array  # (B,)
    reward: jax.Array  # (B,) sum over the chunk
    done: jax.Array  # (B,) episode ended at this step (success or truncation)
    truncation: jax.Array  # (B,) ended by the time limit (not a termination)
    success: jax.Array  # (B,)
    bootstrap_value: jax.Array  # (B,) V(final obs) where truncated, else 0
    episode_return: jax.Array  # (B,) return of the episode that ended here, else 0
    nan_actions: jax.Array  # (B,) non-finite action entries the env replaced by 0
    ends: EpisodeEnds | None = None  # distances of the episodes that ended here (per-family metrics)


def policy_obs(obs: dict) -> dict:
    return {k: obs[k] for k in POLICY_OBS_KEYS if k in obs}


def world_major(tree):
    """(T, B, ...) leaves -> (B * T, ...): one row per sample, each world's steps contiguous."""
    return jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1).reshape((-1,) + x.shape[2:]), tree)


def success_of(state):
    return state.info["success"].astype(jnp.float32)


def world_keys(key, num_steps: int, num_worlds: int):
    """(T, B, 2) keys: one per (step, world), independent of the device layout."""
    return jax.vmap(lambda t: jax.random.split(jax.random.fold_in(key, t), num_worlds))(jnp.arange(num_steps))


def rollout(env, agent, params, state, sample_keys, reset_keys, bootstrap_truncation: bool = False):
    """Runs T = sample_keys.shape[0] decisions. Returns (final_state, Transition (T, B), last_value (B,)).

    `bootstrap_truncation`: also render the final observation of worlds whose episode hit the limit and
    record its value (a second render and policy forward per decision); otherwise bootstrap_value is 0."""

    def step(carry, keys):
        state, trace = carry
        sample_key, reset_key = keys
        action, log_prob, value = agent.act(params, state.obs, sample_key)
        if bootstrap_truncation:
            stepped = env.observe(env.advance(state, action))
            truncated = stepped.info["truncation"] > 0
            bootstrap = jax.lax.cond(
                jnp.any(truncated), lambda: agent.value(params, stepped.obs), lambda: jnp.zeros_like(value)
            )
            next_state = env.observe(env.reset_done(stepped, reset_key))
        else:
            bootstrap = jnp.zeros_like(value)
            next_state = env.step(state, action, reset_key)
        done = next_state.done.astype(jnp.float32)
        truncation = next_state.info["truncation"].astype(jnp.float32)
        trace, episode_return, ends = trace.advance(next_state)
        transition = Transition(
            obs=policy_obs(state.obs),
            action=action,
            log_prob=log_prob,
            value=value,
            reward=next_state.reward,
            done=done,
            truncation=truncation,
            success=success_of(next_state),
            bootstrap_value=bootstrap * truncation,
            episode_return=episode_return,
            nan_actions=next_state.metrics["nan_actions"],
            ends=ends,
        )
        return (next_state, trace), transition

    (state, _), transitions = jax.lax.scan(step, (state, EpisodeTrace.begin(state)), (sample_keys, reset_keys))
    return state, transitions, agent.value(params, state.obs)


def episode_stats(transitions) -> dict:
    """Means over the episodes that ended inside the rollout, pooled and per family ("dir/...", "obj/..."):
    success, return, net progress (start minus final distance, m) and closest approach (m, median-free mean).
    `transitions`: anything with obs["instruction"], done, success, episode_return, reward, nan_actions, ends."""
    done = transitions.done
    finished = jnp.sum(done)
    denom = jnp.maximum(finished, 1.0)
    stats = {
        "episodes": finished,
        "success": jnp.sum(done * transitions.success) / denom,
        "episode_return": jnp.sum(transitions.episode_return) / denom,
        "reward_per_decision": jnp.mean(transitions.reward),
        "nan_actions": jnp.sum(transitions.nan_actions),
    }
    ends, ids = transitions.ends, transitions.obs.get("instruction")
    if ends is None or ids is None:
        return stats
    for family, member in FAMILIES.items():
        weight = done * member(ids).astype(jnp.float32)
        count = jnp.sum(weight)
        mean = lambda x: jnp.sum(weight * x) / jnp.maximum(count, 1.0)
        stats[f"{family}/episodes"] = count
        stats[f"{family}/success"] = mean(transitions.success)
        stats[f"{family}/return"] = mean(transitions.episode_return)
        stats[f"{family}/net_progress"] = mean(ends.start_distance - ends.final_distance)
        stats[f"{family}/closest"] = mean(ends.closest)
    return stats
