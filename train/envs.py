"""The batched training env: CDPREnv + brax EpisodeWrapper + vmap, reset by the trainer.

The trainer does its own auto-reset (see rollout.auto_reset) instead of brax's
AutoResetWrapper, for two reasons: brax's wrapper replays each world's *first*
scene forever, and it overwrites the final observation that a truncated step must
bootstrap from. Reset keys come from the trainer's RNG stream, so each episode
gets a fresh scene.
"""
from __future__ import annotations

import jax
from brax.envs.base import Wrapper
from brax.envs.wrappers.training import EpisodeWrapper


class _ResetWith(Wrapper):
    """Makes `reset(key)` mean `reset_with(key, instruction)` so EpisodeWrapper can add its fields."""

    def __init__(self, env, instruction):
        super().__init__(env)
        self._instruction = instruction

    def reset(self, rng):
        return self.env.reset_with(rng, self._instruction)


class BatchedEnv:
    """reset(keys (N, 2)), reset_with(keys, instructions (N,)), step(state, actions (N, chunk, 5))."""

    def __init__(self, env_cfg, num_worlds: int, base_env=None, split: str = "train"):
        if base_env is None:
            from mjx_cdpr import CDPREnv
            base_env = CDPREnv(env_cfg, num_worlds=num_worlds, split=split)
        self.cfg = env_cfg
        self.num_worlds = num_worlds
        self.base = base_env
        self.episode_length = env_cfg.episode_decisions
        self._episodes = EpisodeWrapper(base_env, self.episode_length, 1)

    @property
    def instructions(self) -> tuple[str, ...]:
        return tuple(self.base.instructions)

    def reset(self, keys):
        return jax.vmap(self._episodes.reset)(keys)

    def reset_with(self, keys, instructions):
        def one(key, instruction):
            return EpisodeWrapper(_ResetWith(self.base, instruction), self.episode_length, 1).reset(key)
        return jax.vmap(one)(keys, instructions)

    def step(self, state, actions):
        return jax.vmap(self._episodes.step)(state, actions)
