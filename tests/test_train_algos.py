"""Trainer algorithms on fixed numbers: GAE, PPO and GRPO losses/advantages, config validation."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from train.algos import gae, grpo, ppo
from train.run.config import (
    CONFIG_DIR,
    ConfigError,
    GRPOSection,
    PPOSection,
    TrainConfig,
    apply_overrides,
    load_config,
)


def reference_gae(rewards, values, last_value, dones, truncs, boots, gamma, lam):
    """Plain-python GAE, one world at a time."""
    T, B = rewards.shape
    adv = np.zeros((T, B))
    for b in range(B):
        running = 0.0
        for t in reversed(range(T)):
            if dones[t, b]:
                next_v = boots[t, b] if truncs[t, b] else 0.0
                running = 0.0
            else:
                next_v = values[t + 1, b] if t + 1 < T else last_value[b]
            delta = rewards[t, b] + gamma * next_v - values[t, b]
            running = delta + gamma * lam * running
            adv[t, b] = running
    return adv


def test_gae_matches_reference_with_terminations_and_truncations():
    rewards = np.array([[1.0, 0.5], [0.0, 2.0], [3.0, -1.0], [0.5, 0.25]])
    values = np.array([[0.2, 0.1], [0.4, 0.3], [0.6, -0.2], [0.1, 0.7]])
    dones = np.array([[0, 0], [1, 0], [0, 1], [0, 0]], float)  # world 0 terminates at t=1
    truncs = np.array([[0, 0], [0, 0], [0, 1], [0, 0]], float)  # world 1 is truncated at t=2
    boots = np.array([[0, 0], [0, 0], [0, 5.0], [0, 0]])  # V(final obs) of the truncated step
    last = np.array([0.9, -0.4])
    adv, ret = gae.compute_gae(*map(jnp.asarray, (rewards, values, last, dones, truncs, boots)), 0.99, 0.95)
    expected = reference_gae(rewards, values, last, dones, truncs, boots, 0.99, 0.95)
    np.testing.assert_allclose(adv, expected, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(ret, expected + values, rtol=1e-6, atol=1e-6)
    # By hand: terminated step bootstraps with 0, truncated step with its final-obs value.
    assert math.isclose(float(adv[1, 0]), 0.0 - 0.4, abs_tol=1e-6)
    assert math.isclose(float(adv[2, 1]), -1.0 + 0.99 * 5.0 + 0.2, rel_tol=1e-6)
    assert math.isclose(float(adv[3, 0]), 0.5 + 0.99 * 0.9 - 0.1, rel_tol=1e-6)


def test_ppo_loss_terms_match_hand_computation():
    cfg = PPOSection(clip=0.2, value_clip=0.2, ent_coef=0.01, vf_coef=0.5, normalize_advantages=False)
    log_prob = jnp.array([0.0, 0.5, -0.5, 0.1])
    old = jnp.array([0.0, 0.0, 0.0, 0.0])
    adv = jnp.array([1.0, 2.0, -1.0, -3.0])
    values = jnp.array([1.0, 0.0, 2.0, -1.0])
    old_values = jnp.array([0.5, 0.1, 1.0, -1.0])
    returns = jnp.array([1.5, 1.0, 0.0, 0.0])
    entropy = jnp.array([1.0, 2.0, 3.0, 4.0])
    batch = {"advantages": adv, "log_prob": old, "value": old_values, "returns": returns}
    loss, terms = ppo.ppo_loss_terms(log_prob, entropy, values, batch, cfg)
    r = np.exp(np.array([0.0, 0.5, -0.5, 0.1]))
    surr = np.minimum(r * adv, np.clip(r, 0.8, 1.2) * adv)
    pg = -surr.mean()
    v_clip = old_values + np.clip(values - old_values, -0.2, 0.2)
    vf = 0.5 * np.maximum((values - returns) ** 2, (v_clip - returns) ** 2).mean()
    np.testing.assert_allclose(terms["policy_loss"], pg, rtol=1e-6)
    np.testing.assert_allclose(terms["value_loss"], vf, rtol=1e-6)
    np.testing.assert_allclose(loss, pg + 0.5 * vf - 0.01 * 2.5, rtol=1e-6)
    np.testing.assert_allclose(terms["clip_fraction"], 0.5)  # ratios e^0.5, e^-0.5 clip


def test_ppo_advantage_normalisation():
    cfg = PPOSection(normalize_advantages=True, ent_coef=0.0, vf_coef=0.0)
    adv = jnp.array([1.0, 3.0, 5.0, 7.0])
    batch = {"advantages": adv, "log_prob": jnp.zeros(4), "value": jnp.zeros(4), "returns": jnp.zeros(4)}
    _, terms = ppo.ppo_loss_terms(jnp.zeros(4), jnp.zeros(4), jnp.zeros(4), batch, cfg)
    assert abs(float(terms["policy_loss"])) < 1e-6  # ratio 1: loss = -mean(normalised adv) = 0


def test_group_advantages_use_exactly_each_group():
    scores = jnp.array([[1.0, 3.0], [10.0, 10.0], [0.0, 100.0]])
    adv = grpo.group_advantages(scores, clip=6.0)
    np.testing.assert_allclose(adv[0], [-1.0, 1.0], rtol=1e-6)
    np.testing.assert_allclose(adv[1], [0.0, 0.0])  # std 0 -> floored, no NaN
    np.testing.assert_allclose(adv[2], [-1.0, 1.0], rtol=1e-6)
    # Changing another group's members leaves a group's advantages untouched.
    changed = scores.at[2].set(jnp.array([5.0, -7.0]))
    np.testing.assert_allclose(grpo.group_advantages(changed)[:2], adv[:2])
    # Clipping to +-6 (a big outlier in a group of 40).
    many = jnp.concatenate([jnp.zeros(39), jnp.array([1.0])])[None]
    assert float(grpo.group_advantages(many, clip=6.0).max()) == 6.0


def test_grpo_loss_matches_reference_with_mask_and_kl():
    cfg = GRPOSection(clip=0.2, ent_coef=0.1, kl_coef=0.04)
    log_prob = jnp.array([[0.1, -0.3], [0.4, 0.0]])
    old = jnp.array([[0.0, 0.0], [0.0, 0.2]])
    ref = jnp.array([[0.05, -0.1], [0.0, 0.0]])
    adv = jnp.array([[1.0, -1.0], [2.0, 0.5]])
    mask = jnp.array([[1.0, 1.0], [1.0, 0.0]])
    entropy = jnp.array([1.0, 3.0])
    batch = {"log_prob": old, "advantages": adv, "mask": mask}
    loss, terms = grpo.grpo_loss_terms(log_prob, ref, entropy, batch, cfg)
    lp, o, a, m = map(np.asarray, (log_prob, old, adv, mask))
    r = np.exp(lp - o)
    surr = np.minimum(r * a, np.clip(r, 0.8, 1.2) * a)
    pg = -(surr * m).sum() / m.sum()
    d = np.asarray(ref) - lp
    kl = ((np.exp(d) - d - 1) * m).sum() / m.sum()
    np.testing.assert_allclose(terms["policy_loss"], pg, rtol=1e-6)
    np.testing.assert_allclose(terms["kl_ref"], kl, rtol=1e-5)
    np.testing.assert_allclose(loss, pg - 0.1 * 2.0 + 0.04 * kl, rtol=1e-5)


def test_bad_config_values_fail_fast():
    with pytest.raises(ConfigError, match="ppo.lr"):
        load_config("cpu", ["ppo.lr=0"])
    with pytest.raises(ConfigError, match="unknown config key"):
        load_config("cpu", ["ppo.learning_rate=1e-3"])
    with pytest.raises(ConfigError, match="num_worlds"):
        load_config("cpu", ["num_worlds=0"])
    with pytest.raises(ConfigError, match="env.impl"):
        load_config("cpu", ["env.impl=cuda"])
    with pytest.raises(ConfigError, match="grpo.group_size"):
        load_config("gpu_grpo", ["grpo.group_size=1"])
    with pytest.raises(ConfigError, match="minibatches"):
        load_config("cpu", ["ppo.minibatches=7"])
    with pytest.raises(ConfigError, match="stage"):
        load_config("cpu", ["stage=sft"])
    with pytest.raises(ConfigError, match="not found"):
        load_config("no_such_config")
    with pytest.raises(ConfigError, match="dotted.key=value"):
        apply_overrides({}, ["ppo.lr"])
    cfg = load_config("cpu", ["ppo.lr=3e-4", "num_worlds=64"])
    assert cfg.ppo.lr == 3e-4 and cfg.num_worlds == 64 and isinstance(cfg, TrainConfig)


def test_gradient_accumulation_equals_the_full_batch_gradient():
    from train.algos.update import accumulated_grads

    w = {"a": jnp.array([0.5, -1.0]), "b": jnp.array(2.0)}
    batch = {"x": jnp.arange(8.0).reshape(4, 2), "y": jnp.array([1.0, -2.0, 0.5, 3.0])}

    def loss_fn(params, mb):
        err = mb["x"] @ params["a"] + params["b"] - mb["y"]
        return jnp.mean(err**2), {"err": jnp.mean(err)}

    full_loss, _, full_grads = accumulated_grads(loss_fn, w, batch, 1)
    acc_loss, _, acc_grads = accumulated_grads(loss_fn, w, batch, 2)
    np.testing.assert_allclose(acc_loss, full_loss, rtol=1e-6)
    for k in w:
        np.testing.assert_allclose(acc_grads[k], full_grads[k], rtol=1e-6)


def test_value_gradients_do_not_shrink_the_policy_step():
    """Policy and value-head gradients are clipped by their own norms (make_optimizer)."""
    from train.algos.update import make_optimizer

    params = {"action_head": jnp.ones(3), "value_head": jnp.ones(2)}
    opt = make_optimizer(1e-2, max_grad_norm=1.0, value_lr=1e-2)
    policy_grad = jnp.array([0.3, -0.2, 0.1])

    def policy_update(value_grad, steps=3):
        state, p = opt.init(params), params
        for _ in range(steps):  # Adam's moments see the clipped gradients: several steps tell them apart
            updates, state = opt.update(
                {"action_head": policy_grad * (1 + 0.5 * _), "value_head": value_grad}, state, p
            )
            p = jax.tree.map(jnp.add, p, updates)
        return p["action_head"]

    small, huge = policy_update(jnp.zeros(2)), policy_update(jnp.array([1e4, -1e4]))
    np.testing.assert_allclose(huge, small, rtol=0, atol=1e-7)
    assert np.abs(np.asarray(small) - 1).min() > 1e-3


def test_truncation_bootstrap_can_be_turned_off():
    """ppo.bootstrap_truncation=false: a truncated step's return stops there, like a termination."""
    from train.algos.rollout import Transition

    T, B = 3, 1
    ones = jnp.ones((T, B))
    trunc = jnp.array([[0.0], [1.0], [0.0]])
    tr = Transition(
        obs={"proprio": jnp.zeros((T, B, 5))},
        action=jnp.zeros((T, B, 8, 5)),
        log_prob=jnp.zeros((T, B)),
        value=0.5 * ones,
        reward=ones,
        done=trunc,
        truncation=trunc,
        success=0 * ones,
        bootstrap_value=10.0 * trunc,
        episode_return=0 * ones,
        nan_actions=0 * ones,
    )
    last = jnp.zeros(B)
    on = ppo.ppo_batch(tr, last, PPOSection(gamma=0.9, lam=1.0, bootstrap_truncation=True))
    off = ppo.ppo_batch(tr, last, PPOSection(gamma=0.9, lam=1.0, bootstrap_truncation=False))
    np.testing.assert_allclose(on["returns"], [1 + 0.9 * (1 + 0.9 * 10), 1 + 0.9 * 10, 1], rtol=1e-6)
    np.testing.assert_allclose(off["returns"], [1 + 0.9, 1, 1], rtol=1e-6)


# ---- The shipped configs: what loading does not check (loading already validates every value and that the
# update's samples split into minibatches x micro-batches).
SHIPPED = sorted(p.stem for p in CONFIG_DIR.glob("*.yaml"))
# Per GPU config, as its comments state: decisions per update, per minibatch, per micro-batch.
GPU_BATCHES = {
    "gpu": (32768, 4096, 2048),
    "gpu_all": (32768, 4096, 2048),
    "gpu_grpo": (32768, 4096, 2048),
    "gpu_7b": (4096, 1024, 64),
    "gpu_7b_grpo": (4096, 1024, 64),
}
GPU_DEVICE_COUNTS = (1, 2, 4, 8)  # one host (mesh.devices, bench --devices)


def _decisions_per_update(cfg) -> int:
    """The update's samples as the Trainer counts them (GRPO episode mode: the episode length)."""
    from types import SimpleNamespace

    from train.run.trainer import Trainer

    view = SimpleNamespace(cfg=cfg, env_cfg=cfg.env, is_grpo=cfg.stage == "grpo")
    return cfg.num_worlds * Trainer.decisions_per_update.fget(view)


def test_every_shipped_gpu_config_has_its_batch_sizes_listed():
    assert sorted(GPU_BATCHES) == [name for name in SHIPPED if name.startswith("gpu")]


@pytest.mark.parametrize("name", sorted(GPU_BATCHES))
def test_shipped_gpu_config_batches_are_as_documented_and_split_over_devices(name):
    cfg = load_config(name)
    section = cfg.grpo if cfg.stage == "grpo" else cfg.ppo
    decisions = _decisions_per_update(cfg)
    minibatch = decisions // section.minibatches
    micro = minibatch // section.grad_accum
    assert (decisions, minibatch, micro) == GPU_BATCHES[name]
    for devices in GPU_DEVICE_COUNTS:
        assert cfg.num_worlds % devices == 0, f"{name}: num_worlds not divisible over {devices} devices"
        assert micro % devices == 0, f"{name}: a micro-batch of {micro} does not split over {devices} devices"
        if cfg.stage == "grpo" and cfg.grpo.mode == "episode":
            assert (cfg.num_worlds // cfg.grpo.group_size) % devices == 0


def _gpu_plan():
    """The stages a bare `mjx-cdpr-train` runs on a GPU machine."""
    from unittest import mock

    from train.run import backend

    with mock.patch.object(backend.jax, "devices", lambda: [mock.Mock(platform="gpu")]):
        return backend.default_plan()


def test_bare_train_command_on_a_cpu_trains_from_pixels():
    """`make train` on a CPU once ran the blank-image proprio demo, then the directions alone: the default CPU
    plan must give the policy the paper's observation (rendered cameras and the instruction, no proprio) and
    train every instruction, "move to <object>" too."""
    from unittest import mock

    from train.run import backend
    from train.run.trainer import policy_config

    with mock.patch.object(backend.jax, "devices", lambda: [mock.Mock(platform="cpu")]):
        plan = backend.default_plan()
    for name in plan:
        cfg = load_config(name, [])
        assert cfg.env.render, name
        assert policy_config(cfg, cfg.env, value_head=True).proprio_dim == 0, name
        assert cfg.env.instructions == "all" and cfg.eval.test_per_object > 0, name


# (PPO config, the GRPO config that continues it): the GPU default plan, the 7B pair, and the CPU pair when shipped
STAGE_PAIRS = [tuple(_gpu_plan()), ("gpu_7b", "gpu_7b_grpo")] + [("cpu", "cpu_grpo")] * ("cpu_grpo" in SHIPPED)


@pytest.mark.parametrize("ppo_name,grpo_name", STAGE_PAIRS)
def test_shipped_grpo_configs_continue_from_their_ppo_config(ppo_name, grpo_name):
    """`--init-from` the PPO run must pass: same frozen base and settings (the resume check's keys), and every
    parameter the GRPO model trains exists in the PPO checkpoint with the same shape."""
    from policies.weights import expected_shapes
    from train.run.loop import _run_settings
    from train.run.trainer import policy_config

    ppo_cfg, grpo_cfg = load_config(ppo_name), load_config(grpo_name)
    assert (ppo_cfg.stage, grpo_cfg.stage) == ("ppo", "grpo")
    # what a new stage may change: the algorithm (value head) and the task it trains on (instructions widen)
    settings = lambda cfg: {k: v for k, v in _run_settings(cfg).items() if k not in ("stage", "instructions")}
    assert settings(grpo_cfg) == settings(ppo_cfg)
    assert grpo_cfg.policy.random_weights == ppo_cfg.policy.random_weights
    shapes = lambda cfg, value_head: expected_shapes(policy_config(cfg, cfg.env, value_head=value_head))
    ppo_shapes, grpo_shapes = shapes(ppo_cfg, True), shapes(grpo_cfg, False)
    assert grpo_shapes.items() <= ppo_shapes.items(), sorted(set(grpo_shapes.items()) - set(ppo_shapes.items()))[:5]


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_config_eval_and_checkpoint_schedule(name):
    cfg = load_config(name)
    assert cfg.checkpoint.every <= cfg.num_updates
    if cfg.eval.every:
        # the best checkpoint is chosen among validated updates: each of them must also be a saved update
        assert cfg.eval.every % cfg.checkpoint.every == 0, (cfg.eval.every, cfg.checkpoint.every)
        assert cfg.eval.every <= cfg.num_updates
        if cfg.env.instructions == "all":  # validation covers what the run trains on
            assert cfg.eval.episodes_per_object > 0
    # the validator forwards at most as many worlds at once as the rollout does (the size known to fit)
    assert cfg.eval.batch_size <= cfg.num_worlds


def test_aux_target_loss_on_fixed_numbers_counts_only_object_samples():
    """The auxiliary target: squared error of the offset in units of 10 cm, over "move to" samples only (a
    direction's target depends on where its episode started, which the images do not show)."""
    obs = {
        "critic": jnp.array([[0.1, -0.2, 0.05, 0, 0, 0.4], [0.3, 0.3, 0.3, 0, 0, 0.4], [0.0, 0.1, 0.0, 0, 0, 0.4]]),
        "instruction": jnp.array([5, 0, 11]),  # move to baseball, move left, move to plate
    }
    prediction = jnp.array([[1.0, -1.0, 0.5], [9.0, 9.0, 9.0], [0.0, 0.0, 0.0]])
    loss, stats = ppo.aux_target_loss(prediction, obs)
    per_sample = [(1 - 1) ** 2 + (-1 + 2) ** 2 + (0.5 - 0.5) ** 2, 0.0**2 + 1.0**2 + 0.0**2]
    assert float(loss) == pytest.approx(np.mean(per_sample), rel=1e-5)
    planar = np.sqrt(np.mean([1.0, 1.0])) * ppo.AUX_SCALE
    assert float(stats["aux_error_m"]) == pytest.approx(planar, rel=1e-5)
    # a direction weight: the direction's sample (its goal point's offset) counts too, at that weight
    loss_all, stats_all = ppo.aux_target_loss(prediction, obs, 0.5)
    direction = 3 * (9.0 - 3.0) ** 2
    assert float(loss_all) == pytest.approx((sum(per_sample) + 0.5 * direction) / 2.5, rel=1e-5)
    # the error stays the objects' (comparable across runs); the directions' is reported apart
    assert float(stats_all["aux_error_m"]) == pytest.approx(planar, rel=1e-5)
    assert float(stats_all["aux_direction_error_m"]) == pytest.approx(np.sqrt(72.0) * ppo.AUX_SCALE, rel=1e-5)
    assert "aux_direction_error_m" not in stats


def test_episode_trace_reports_each_episode_across_auto_resets():
    """Per-family metrics: start distance, closest approach and final distance belong to the episode that
    ended, not to the one the auto-reset began (its start distance is the next episode's)."""
    from types import SimpleNamespace

    from train.algos.rollout import EpisodeTrace

    def state(done, reward, distance, closest, start):
        return SimpleNamespace(
            done=jnp.array(done, jnp.float32),
            reward=jnp.array(reward, jnp.float32),
            metrics={"distance": jnp.array(distance), "closest_distance": jnp.array(closest)},
            info={"start_distance": jnp.array(start)},
        )

    trace = EpisodeTrace.begin(state([0.0], [0.0], [0.30], [0.30], [0.30]))
    trace, ret, ends = trace.advance(state([0.0], [1.0], [0.20], [0.15], [0.30]))
    assert float(ends.final_distance[0]) == 0.0 and float(ret[0]) == 0.0  # nothing ended yet
    trace, ret, ends = trace.advance(state([1.0], [0.5], [0.25], [0.18], [0.40]))  # ends; next starts at 0.40
    np.testing.assert_allclose([ends.start_distance[0], ends.closest[0], ends.final_distance[0]], [0.30, 0.15, 0.25])
    assert float(ret[0]) == pytest.approx(1.5)
    trace, ret, ends = trace.advance(state([1.0], [2.0], [0.10], [0.05], [0.22]))
    np.testing.assert_allclose([ends.start_distance[0], ends.closest[0], ends.final_distance[0]], [0.40, 0.05, 0.10])
    assert float(ret[0]) == pytest.approx(2.0)


def test_training_options_size_the_policy_and_the_camera_reaches_the_towers():
    """ppo.critic=privileged and ppo.aux_coef add the critic input and the auxiliary head; the towers take
    the camera's resolution (no silent resize), and a different explicit tower size is refused in one line."""
    from mjx_cdpr.config import CRITIC_OBS_DIM, TARGET_OFFSET_DIM
    from train.run.trainer import policy_config

    cfg = load_config("cpu_pixels_objects")
    pcfg = policy_config(cfg, cfg.env, value_head=True)
    assert (pcfg.critic_dim, pcfg.aux_dim) == (CRITIC_OBS_DIM, TARGET_OFFSET_DIM)
    assert pcfg.tower_size == pcfg.camera_size == cfg.env.camera_size
    wide = load_config("cpu_pixels", ["env.camera_size=48"])
    assert policy_config(wide, wide.env, value_head=True).tower_size == 48
    plain = policy_config(load_config("cpu_pixels"), load_config("cpu_pixels").env, value_head=True)
    assert (plain.critic_dim, plain.aux_dim) == (0, 0)
    bad = load_config("cpu_pixels", ["env.camera_size=48", "policy.overrides.tower_size=32"])
    with pytest.raises(ConfigError, match=r"policy.overrides.tower_size=32 differs from env.camera_size=48"):
        policy_config(bad, bad.env, value_head=True)
    with pytest.raises(ConfigError, match="ppo.critic"):
        load_config("cpu", ["ppo.critic=oracle"])


def test_aux_direction_axis_label_is_the_instruction_not_the_unseen_goal_point():
    """aux_direction_axis_m > 0: a direction's label is its axis times that many metres at every step, whatever the
    tool has moved (bug caught: the goal point's offset, which shrinks with the unseen start, kept as the label;
    or the object samples relabelled too)."""
    obs = {
        # move right, 0.1 m short of its goal point; move backward at its start; move to plate
        "critic": jnp.array([[0.1, 0.0, 0.0, 0.3, 0, 0.4], [0.0, -0.25, 0.0, 0, 0, 0.4], [0.05, 0.1, 0.0, 0, 0, 0.4]]),
        "instruction": jnp.array([1, 3, 11]),
    }
    labels = np.asarray(ppo.aux_labels(obs, 0.25)) * ppo.AUX_SCALE
    np.testing.assert_allclose(labels, [[0.25, 0, 0], [0, -0.25, 0], [0.05, 0.1, 0.0]], atol=1e-6)
    np.testing.assert_allclose(
        np.asarray(ppo.aux_labels(obs)) * ppo.AUX_SCALE, np.asarray(obs["critic"][:, :3]), atol=1e-6
    )
    prediction = jnp.asarray(labels / ppo.AUX_SCALE)
    loss, stats = ppo.aux_target_loss(prediction, obs, 0.1, 0.25)
    assert float(loss) == pytest.approx(0.0, abs=1e-9) and float(stats["aux_direction_error_m"]) < 1e-6
    loss_goal, _ = ppo.aux_target_loss(prediction, obs, 0.1)  # the same prediction against the goal points
    assert float(loss_goal) == pytest.approx(0.1 * (1.5**2) / 1.2, rel=1e-5)


def test_aux_direction_axis_is_checked_in_one_line():
    from train.run.config import load_config

    with pytest.raises(ValueError, match=r"ppo.aux_direction_axis_m=-1.0 is invalid"):
        load_config("cpu_pixels_objects", ["ppo.aux_direction_axis_m=-1"])
    assert load_config("cpu_pixels_objects", ["ppo.aux_direction_axis_m=0.25"]).ppo.aux_direction_axis_m == 0.25
