"""Tanh-squashed diagonal Gaussian over a whole action chunk.

mean: (..., chunk, action_dim) pre-tanh; log_std: broadcastable to it. Log-probs and entropies are summed
over the chunk and action dims, giving one number per sample.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

ACTION_EPS = 1e-6  # actions are clipped to +-(1 - ACTION_EPS) before atanh
_EVENT_AXES = (-2, -1)
_HERMITE_NODES, _HERMITE_WEIGHTS = np.polynomial.hermite_e.hermegauss(32)  # for E over a standard normal


def _log_one_minus_tanh_sq(u):
    """log(1 - tanh(u)^2), stable for large |u|."""
    return 2.0 * (math.log(2.0) - u - jax.nn.softplus(-2.0 * u))


def _gaussian_log_density(u, mean, log_std):
    z = (u - mean) * jnp.exp(-log_std)
    return -0.5 * z * z - log_std - 0.5 * math.log(2 * math.pi)


def log_prob(mean, log_std, action):
    """log pi(action) with the tanh change of variables; (B,)."""
    mean = mean.astype(jnp.float32)
    log_std = jnp.broadcast_to(log_std.astype(jnp.float32), mean.shape)
    action = jnp.clip(action.astype(jnp.float32), -1.0 + ACTION_EPS, 1.0 - ACTION_EPS)
    u = jnp.arctanh(action)
    per_dim = _gaussian_log_density(u, mean, log_std) - _log_one_minus_tanh_sq(u)
    return per_dim.sum(axis=_EVENT_AXES)


def sample(key, mean, log_std):
    """(action in (-1, 1) with mean's shape, log_prob (B,))."""
    mean = mean.astype(jnp.float32)
    log_std = jnp.broadcast_to(log_std.astype(jnp.float32), mean.shape)
    u = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape, jnp.float32)
    action = jnp.clip(jnp.tanh(u), -1.0 + ACTION_EPS, 1.0 - ACTION_EPS)
    # Same path as log_prob, so a stored action's log-prob is reproduced exactly (PPO ratio 1 at start).
    return action, log_prob(mean, log_std, action)


def entropy(mean, log_std):
    """Entropy of the squashed distribution, (B,).

    tanh acts per dimension, so H = sum_i [H(N_i) + E_{u~N_i} log(1 - tanh(u)^2)]; each 1-D expectation
    uses 32-point Gauss-Hermite quadrature (deterministic, differentiable)."""
    mean = mean.astype(jnp.float32)
    log_std = jnp.broadcast_to(log_std.astype(jnp.float32), mean.shape)
    gaussian = 0.5 * math.log(2 * math.pi * math.e) + log_std
    nodes = jnp.asarray(_HERMITE_NODES, jnp.float32)
    weights = jnp.asarray(_HERMITE_WEIGHTS / np.sqrt(2 * np.pi), jnp.float32)
    u = mean[..., None] + jnp.exp(log_std)[..., None] * nodes
    correction = (_log_one_minus_tanh_sq(u) * weights).sum(-1)
    return (gaussian + correction).sum(axis=_EVENT_AXES)


def deterministic(mean):
    return jnp.tanh(mean.astype(jnp.float32))
