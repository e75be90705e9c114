"""Reward terms (spec section 6), Playground style: a dict of named terms whose sum is the reward.

    r_t = w_p (d_{t-1} - d_t) + b_s 1[success_t] - w_a P(a_t) + w_prox / (1 + (d_t / s)^2)
    P(a) = mean over dx, dy, dz, dyaw of clip((|a| - 0.95) / 0.05, 0, 1)^2

API:
    RewardConfig(...)                       the weights above (EnvConfig.reward; YAML env.reward.<name>).
    TERM_NAMES                              the metric names, "reward/<term>".
    saturation_penalty(action, threshold)   P(a) for one sub-action (5,) (or a leading batch).
    reward_terms(prev_distance, distance, success, action, config: RewardConfig) -> dict of float32 terms.
    total_reward(terms)                     the sum of the terms.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    """The reward's weights; validated on construction (ValueError naming the field and its allowed range)."""

    progress_weight: float = 10.0  # w_p, per metre of progress towards the target
    success_bonus: float = 1.0  # b_s, per decision in success
    saturation_weight: float = 0.1  # w_a
    saturation_threshold: float = 0.95  # |a| above which P(a) counts
    proximity_weight: float = 0.0  # w_prox (0: off)
    proximity_scale: float = 0.05  # s, m

    def __post_init__(self):
        self.validate()

    def replace(self, **changes) -> RewardConfig:
        return dataclasses.replace(self, **changes)

    def validate(self) -> RewardConfig:
        def check(name: str, ok: bool, allowed: str):
            if not ok:
                raise ValueError(f"RewardConfig.{name}={getattr(self, name)!r} is invalid: must be {allowed}")

        for field in dataclasses.fields(self):  # kinds first: the range checks below compare numbers
            value = getattr(self, field.name)
            number = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
            check(field.name, number, "a finite number")
        for name in ("progress_weight", "success_bonus", "saturation_weight", "proximity_weight"):
            check(name, getattr(self, name) >= 0, "a finite number >= 0")
        check("saturation_threshold", 0 <= self.saturation_threshold < 1, "in [0, 1)")
        check("proximity_scale", self.proximity_scale > 0, "a finite number > 0")
        return self


TERM_NAMES = ("reward/progress", "reward/success", "reward/saturation", "reward/proximity")


def saturation_penalty(action: jax.Array, threshold: float = 0.95) -> jax.Array:
    motion = jnp.abs(action[..., :4])
    excess = jnp.clip((motion - threshold) / (1.0 - threshold), 0.0, 1.0)
    return jnp.mean(excess**2, axis=-1)


def reward_terms(prev_distance, distance, success, action, config: RewardConfig) -> dict[str, jax.Array]:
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
