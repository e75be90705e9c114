"""Reward terms on constructed values."""

import jax.numpy as jnp
import numpy as np
import pytest

from mjx_cdpr import rewards
from mjx_cdpr.rewards import RewardConfig

CFG = RewardConfig(progress_weight=2.0, success_bonus=5.0, saturation_weight=0.5)


def test_saturation_penalty_edges_and_gripper_ignored():
    assert float(rewards.saturation_penalty(jnp.array([0.95, -0.95, 0.0, 0.5, 1.0]))) == 0.0
    assert float(rewards.saturation_penalty(jnp.array([1.0, 1.0, -1.0, -1.0, 0.0]))) == pytest.approx(1.0)
    # One axis at 0.975 -> ((0.025/0.05)^2)/4
    assert float(rewards.saturation_penalty(jnp.array([0.975, 0.0, 0.0, 0.0, 1.0]))) == pytest.approx(0.0625, rel=1e-4)
    batch = rewards.saturation_penalty(jnp.ones((3, 8, 5)))
    assert batch.shape == (3, 8)


def test_terms_sum_to_reward_and_signs():
    action = jnp.array([1.0, 0.0, 0.0, 0.0, 1.0])
    terms = rewards.reward_terms(0.30, 0.25, 1.0, action, CFG)
    assert set(terms) == set(rewards.TERM_NAMES)
    assert float(terms["reward/progress"]) == pytest.approx(2.0 * 0.05)
    assert float(terms["reward/success"]) == 5.0
    assert float(terms["reward/saturation"]) == pytest.approx(-0.5 * 0.25)
    assert float(terms["reward/proximity"]) == 0.0  # off by default
    total = rewards.total_reward(terms)
    assert float(total) == pytest.approx(0.1 + 5.0 - 0.125, rel=1e-5)
    # Moving away is penalised.
    assert float(rewards.reward_terms(0.2, 0.3, 0.0, action * 0, CFG)["reward/progress"]) < 0


def test_proximity_term():
    cfg = CFG.replace(proximity_weight=3.0, proximity_scale=0.1)
    terms = rewards.reward_terms(0.1, 0.1, 0.0, jnp.zeros(5), cfg)
    assert float(terms["reward/proximity"]) == pytest.approx(1.5)
    np.testing.assert_allclose(rewards.total_reward(terms), 1.5, rtol=1e-6)
