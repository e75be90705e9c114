"""Reward terms (spec section 6), Playground style: a dict of named terms whose sum is the reward.

    r_t = w_p (d_{t-1} - d_t) + b_s 1[success_t] - w_a P(a_t) + w_prox / (1 + (d_t / s)^2)
    P(a) = mean over dx, dy, dz, dyaw of clip((|a| - 0.95) / 0.05, 0, 1)^2

API:
    TERM_NAMES                              the metric names, "reward/<term>".
    saturation_penalty(action, threshold)   P(a) for one sub-action (5,) (or a leading batch).
    reward_terms(prev_distance, distance, success, action, config) -> dict of float32 terms.
    total_reward(terms)                     the sum of the terms.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mjx_cdpr.config import EnvConfig

TERM_NAMES = ("reward/progress", "reward/success", "reward/saturation", "reward/proximity")


def saturation_penalty(action: jax.Array, threshold: float = 0.95) -> jax.Array:
    motion = jnp.abs(action[..., :4])
    excess = jnp.clip((motion - threshold) / (1.0 - threshold), 0.0, 1.0)
    return jnp.mean(excess**2, axis=-1)


def reward_terms(prev_distance, distance, success, action, config: EnvConfig) -> dict[str, jax.Array]:
    proximity = 1.0 / (1.0 + (distance / config.proximity_scale) ** 2)
    terms = {
        "reward/progress": config.progress_weight * (prev_distance - distance),
        "reward/success": config.success_bonus * success,
        "reward/saturation": -config.saturation_weight * saturation_penalty(action, config.saturation_threshold),
        "reward/proximity": config.proximity_weight * proximity,
    }
    return {name: jnp.asarray(value, jnp.float32) for name, value in terms.items()}


def total_reward(terms: dict[str, jax.Array]) -> jax.Array:
    return sum(terms[name] for name in TERM_NAMES)
