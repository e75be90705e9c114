"""Generalised advantage estimation over one rollout, time-major.

Truncation is kept apart from termination: a terminated step bootstraps with 0,
a truncated step with the value of its final (pre-reset) observation, and the
advantage recursion is cut at every episode end.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def next_values(values, last_value, dones, truncations, bootstrap_values):
    """Value of the state after each step: V(s_{t+1}) inside an episode, the
    final-observation value on truncation, 0 on termination. All (T, B)."""
    following = jnp.concatenate([values[1:], last_value[None]], axis=0)
    terminated = dones * (1.0 - truncations)
    ended_value = truncations * bootstrap_values
    return jnp.where(dones > 0, ended_value, following) * (1.0 - terminated)


def compute_gae(
    rewards, values, last_value, dones, truncations, bootstrap_values, gamma: float = 0.99, lam: float = 0.95
):
    """Returns (advantages, returns), both (T, B).

    rewards, values, dones, truncations, bootstrap_values: (T, B); last_value: (B,),
    the value of the observation the rollout stopped on (used only where step T-1
    did not end its episode).
    """
    values_next = next_values(values, last_value, dones, truncations, bootstrap_values)
    deltas = rewards + gamma * values_next - values
    continues = 1.0 - dones

    def backward(carry, xs):
        delta, cont = xs
        advantage = delta + gamma * lam * cont * carry
        return advantage, advantage

    _, advantages = jax.lax.scan(backward, jnp.zeros_like(last_value), (deltas, continues), reverse=True)
    return advantages, advantages + values
