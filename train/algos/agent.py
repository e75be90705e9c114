"""The policy as pure functions over pytrees: obs -> policy inputs -> (action, log-prob, value).

An `Agent` holds what is static for a run (the nnx graphdef, the tokenised
instruction table, which obs keys are images) and the distribution functions.
Parameters travel separately as (trainable, frozen) nnx.State pytrees, so jitted
code differentiates w.r.t. `trainable` only.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from mjx_cdpr.config import IMAGE_KEYS


@dataclasses.dataclass(frozen=True, eq=False)
class Agent:
    graphdef: Any
    token_table: jax.Array  # (num_instructions, L) int32
    mask_table: jax.Array  # (num_instructions, L) bool/int
    num_images: int
    camera_size: int
    reads_critic: bool  # the value head takes obs["critic"] (simulator state); the action never does
    sample_fn: Callable
    log_prob_fn: Callable
    entropy_fn: Callable
    deterministic_fn: Callable

    def model(self, params):
        trainable, frozen = params
        return nnx.merge(self.graphdef, trainable, frozen)

    def inputs(self, obs: dict):
        ids = obs["instruction"]
        tokens = self.token_table[ids]
        mask = self.mask_table[ids]
        proprio = obs["proprio"]
        batch = proprio.shape[0]
        present = [obs[k] for k in IMAGE_KEYS if k in obs][: self.num_images]
        if present:
            images = jnp.stack(present, axis=1)
            if images.shape[1] < self.num_images:
                raise ValueError(f"policy wants {self.num_images} images, obs has {images.shape[1]}")
        else:  # render=False envs (fast CPU tests): constant blank images
            images = jnp.zeros((batch, self.num_images, self.camera_size, self.camera_size, 3), jnp.uint8)
        return images, tokens, mask, proprio

    def forward(self, params, obs):
        critic_obs = obs["critic"] if self.reads_critic else None
        return self.model(params)(*self.inputs(obs), critic_obs=critic_obs)

    def value(self, params, obs):
        return self.forward(params, obs).value

    def act(self, params, obs, keys):
        """keys: (B, 2) one per world, so results do not depend on how worlds are sharded."""
        out = self.forward(params, obs)
        action, log_prob = jax.vmap(lambda k, m: self.sample_fn(k, m[None], out.log_std))(keys, out.mean)
        return action[:, 0], log_prob[:, 0], out.value

    def act_deterministic(self, params, obs):
        return self.deterministic_fn(self.forward(params, obs).mean)


def trainable_filter(model):
    return model.trainable_filter()


def split_model(model):
    """(graphdef, trainable State, frozen State) by the policy's own trainable filter."""
    graphdef, trainable, frozen = nnx.split(model, trainable_filter(model), ...)
    return graphdef, trainable, frozen


def path_string(path) -> str:
    parts = []
    for key in path:
        for attr in ("key", "name", "idx"):
            if hasattr(key, attr):
                parts.append(str(getattr(key, attr)))
                break
        else:
            parts.append(str(key))
    return "/".join(parts)


def is_value_head_path(path: str) -> bool:
    return any(part.startswith("value") for part in path.split("/"))


def param_labels(trainable):
    """'value' for value-head leaves (own learning rate), 'policy' for the rest."""
    return jax.tree_util.tree_map_with_path(
        lambda p, _: "value" if is_value_head_path(path_string(p)) else "policy",
        trainable,
        is_leaf=lambda x: isinstance(x, nnx.Variable),
    )


def build_agent(model, instructions, tokenize: Callable, distribution, num_images: int, camera_size: int):
    """tokenize(instructions) -> (tokens (n, L), mask (n, L)). The table is cut to its longest prompt:
    padding columns only lengthen the sequence every forward pass runs over."""
    graphdef, trainable, frozen = split_model(model)
    tokens, mask = tokenize(instructions)
    width = int(np.max(np.sum(np.asarray(mask), axis=1)))
    tokens, mask = np.asarray(tokens)[:, :width], np.asarray(mask)[:, :width]
    agent = Agent(
        graphdef=graphdef,
        token_table=jnp.asarray(tokens, jnp.int32),
        mask_table=jnp.asarray(mask),
        num_images=num_images,
        camera_size=camera_size,
        reads_critic=bool(model.cfg.critic_dim),
        sample_fn=distribution.sample,
        log_prob_fn=distribution.log_prob,
        entropy_fn=distribution.entropy,
        deterministic_fn=distribution.deterministic,
    )
    return agent, trainable, frozen
