"""A tiny pure-JAX stand-in for CDPREnv (Contract 1 shapes and the base-env protocol of
mjx_cdpr.batched): a point mass told to move in one of four directions. Used only to test the
trainer's algorithms on a cheap, fast env."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State

DIRECTIONS = ("move left", "move right", "move forward", "move backward")
AXES = jnp.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


class PointMassEnv(Env):
    def __init__(
        self,
        cfg,
        num_worlds: int = 1,
        observed: bool = True,
        step_size: float = 0.015,
        goal: float = 0.25,
        success: float = 0.20,
    ):
        self.cfg = cfg
        self.instructions = DIRECTIONS
        self._step, self._goal, self._success = step_size, goal, success

    @property
    def observation_size(self):
        return 5

    @property
    def action_size(self):
        return self.cfg.chunk * 5

    @property
    def backend(self):
        return "jax"

    def reset(self, rng, stream=None, observe=True):
        instruction = jax.random.randint(jax.random.fold_in(rng, 1), (), 0, len(self.instructions))
        return self.reset_with(rng, instruction, stream)

    def reset_with(self, rng, instruction, stream=None, observe=True):
        rng = rng if stream is None else jax.random.fold_in(rng, stream)
        start = jax.random.uniform(rng, (2,), minval=-0.18, maxval=0.18)
        instruction = jnp.asarray(instruction, jnp.int32)
        target = start + AXES[instruction] * self._goal
        zero = jnp.zeros(())
        info = {"success": zero, "privileged": self._privileged(start, start, target, instruction)}
        distance = jnp.linalg.norm(target - start)
        metrics = {
            "success": zero,
            "distance": distance,
            "closest_distance": distance,
            "success_tight": zero,
            "nan_actions": zero,
        }
        return State(
            pipeline_state={"pos": start},
            obs=self._obs(start, instruction),
            reward=zero,
            done=zero,
            metrics=metrics,
            info=info,
        )

    def observe(self, state):
        return state

    def step(self, state, action):
        return self.advance(state, action)

    def advance(self, state, action):
        action = jnp.reshape(action, (self.cfg.chunk, 5))
        priv = state.info["privileged"]
        start, target, instruction = priv["start_pos"][:2], priv["target_pos"][:2], priv["instruction"]
        pos0 = state.pipeline_state["pos"]
        pos = jnp.clip(pos0 + self._step * jnp.sum(action[:, :2], axis=0), -0.45, 0.45)
        progress = jnp.linalg.norm(target - pos0) - jnp.linalg.norm(target - pos)
        success = (jnp.dot(pos - start, AXES[instruction]) >= self._success).astype(jnp.float32)
        reward = 10.0 * progress + success
        info = dict(state.info, success=success, privileged=self._privileged(pos, start, target, instruction))
        distance = jnp.linalg.norm(target - pos)
        metrics = {
            "success": success,
            "distance": distance,
            "closest_distance": distance,
            "success_tight": success,
            "nan_actions": jnp.sum(~jnp.isfinite(action)).astype(jnp.float32),
        }
        return state.replace(
            pipeline_state={"pos": pos},
            obs=self._obs(pos, instruction),
            reward=reward,
            done=success,
            metrics=metrics,
            info=info,
        )

    @staticmethod
    def _obs(pos, instruction):
        proprio = jnp.concatenate([pos, jnp.array([0.4, 0.0, 0.03])])
        return {"proprio": proprio, "instruction": instruction}

    @staticmethod
    def _privileged(pos, start, target, instruction):
        lift = lambda p: jnp.concatenate([p, jnp.array([0.4])])
        return {
            "ee_pos": lift(pos),
            "tool_pos": lift(pos),
            "start_pos": lift(start),
            "target_pos": lift(target),
            "object_pos": jnp.zeros((3, 3)),
            "object_start_pos": jnp.zeros((3, 3)),
            "object_ids": jnp.full((3,), -1, jnp.int32),
            "instruction": instruction,
        }
