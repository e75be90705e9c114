"""PPO on chunk decisions: GAE targets, clipped surrogate, clipped value loss, entropy bonus."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mjx_cdpr.config import TARGET_OFFSET_DIM
from mjx_cdpr.tasks import direction_axis, is_object_instruction
from train.algos.gae import compute_gae
from train.algos.rollout import Transition, world_major

AUX_SCALE = 0.1  # m: the auxiliary head predicts the target's offset in units of 10 cm (entries of order 1)


def normalize(x, eps: float = 1e-8):
    return (x - jnp.mean(x)) / (jnp.std(x) + eps)


def clipped_surrogate(log_prob, old_log_prob, advantages, clip: float):
    """-E[min(r A, clip(r, 1-eps, 1+eps) A)] with r = exp(log_prob - old_log_prob)."""
    ratio = jnp.exp(log_prob - old_log_prob)
    unclipped = ratio * advantages
    clipped = jnp.clip(ratio, 1.0 - clip, 1.0 + clip) * advantages
    loss = -jnp.mean(jnp.minimum(unclipped, clipped))
    stats = {
        "approx_kl": jnp.mean((ratio - 1.0) - (log_prob - old_log_prob)),
        "clip_fraction": jnp.mean((jnp.abs(ratio - 1.0) > clip).astype(jnp.float32)),
    }
    return loss, stats


def clipped_value_loss(values, old_values, returns, clip: float):
    """0.5 E[max((V - R)^2, (V_old + clip(V - V_old) - R)^2)]."""
    clipped = old_values + jnp.clip(values - old_values, -clip, clip)
    return 0.5 * jnp.mean(jnp.maximum(jnp.square(values - returns), jnp.square(clipped - returns)))


def ppo_loss_terms(log_prob, entropy, values, batch, cfg):
    """Total loss and named terms for one minibatch of per-sample arrays."""
    advantages = normalize(batch["advantages"]) if cfg.normalize_advantages else batch["advantages"]
    policy_loss, stats = clipped_surrogate(log_prob, batch["log_prob"], advantages, cfg.clip)
    value_loss = clipped_value_loss(values, batch["value"], batch["returns"], cfg.value_clip)
    entropy_mean = jnp.mean(entropy)
    loss = policy_loss + cfg.vf_coef * value_loss - cfg.ent_coef * entropy_mean
    return loss, dict(stats, policy_loss=policy_loss, value_loss=value_loss, entropy=entropy_mean)


# aux_target_loss's errors -> the stat counting their samples (an error of no samples is left out of a record).
AUX_SAMPLES = {"aux_error_m": "aux_object_samples", "aux_direction_error_m": "aux_direction_samples"}


def aux_labels(obs, direction_axis_m: float = 0.0) -> jax.Array:
    """The auxiliary head's labels (B, 3) in units of AUX_SCALE: obs["critic"][:, :3], the target's offset from the
    tool. With direction_axis_m > 0 a direction's label is instead its axis times that many metres: what the
    instruction says, the same at every step. Its goal point's offset shrinks as the tool moves, and after the first
    decision depends on where the episode started, which the policy never sees, so a head regressing it learns the
    mean over starts and tells the action head to stop short of far goals."""
    target = obs["critic"][:, :TARGET_OFFSET_DIM] / AUX_SCALE
    if direction_axis_m <= 0:
        return target
    axis = direction_axis(obs["instruction"])
    along = jnp.pad(axis, ((0, 0), (0, TARGET_OFFSET_DIM - axis.shape[-1]))) * (direction_axis_m / AUX_SCALE)
    return jnp.where(is_object_instruction(obs["instruction"])[:, None], target, along)


def aux_target_loss(prediction, obs, direction_weight: float = 0.0, direction_axis_m: float = 0.0):
    """Weighted mean squared error of the auxiliary head against aux_labels(obs, direction_axis_m): weight 1 on
    "move to <object>" samples, `direction_weight` on the directions'. Returns (loss, stats). Stats: the loss, and
    the RMS planar error in metres on the "move to <object>" samples (aux_error_m: whether the policy's features
    locate the named object, whatever the weights) and, with a direction_weight > 0, on the directions'
    (aux_direction_error_m); and their sample counts (AUX_SAMPLES)."""
    target = aux_labels(obs, direction_axis_m)
    is_object = is_object_instruction(obs["instruction"]).astype(jnp.float32)
    weight = is_object + direction_weight * (1.0 - is_object)
    squared = jnp.square(prediction[:, :TARGET_OFFSET_DIM] - target)
    loss = jnp.sum(weight * jnp.sum(squared, axis=-1)) / jnp.maximum(jnp.sum(weight), 1.0)

    def planar_rms_m(mask):
        return AUX_SCALE * jnp.sqrt(jnp.sum(mask * jnp.sum(squared[:, :2], axis=-1)) / jnp.maximum(jnp.sum(mask), 1.0))

    stats = {"aux_loss": loss, "aux_error_m": planar_rms_m(is_object), AUX_SAMPLES["aux_error_m"]: jnp.sum(is_object)}
    if direction_weight > 0:
        stats["aux_direction_error_m"] = planar_rms_m(1.0 - is_object)
        stats[AUX_SAMPLES["aux_direction_error_m"]] = jnp.sum(1.0 - is_object)
    return loss, stats


def with_aux(loss, stats, out, obs, section):
    """loss + section.aux_coef * the auxiliary loss (its direction samples weighted section.aux_direction_weight,
    labelled by section.aux_direction_axis_m), when the policy has the head and aux_coef > 0."""
    if section.aux_coef <= 0 or out.aux is None:
        return loss, stats
    aux, aux_stats = aux_target_loss(out.aux, obs, section.aux_direction_weight, section.aux_direction_axis_m)
    return loss + section.aux_coef * aux, dict(stats, **aux_stats)


def ppo_batch(transitions: Transition, last_value, cfg) -> dict:
    """Flattens a (T, B) rollout into per-sample training arrays with GAE targets."""
    truncation = transitions.truncation if cfg.bootstrap_truncation else jnp.zeros_like(transitions.truncation)
    advantages, returns = compute_gae(
        transitions.reward,
        transitions.value,
        last_value,
        transitions.done,
        truncation,
        transitions.bootstrap_value,
        cfg.gamma,
        cfg.lam,
    )
    fields = {
        "obs": transitions.obs,
        "action": transitions.action,
        "log_prob": transitions.log_prob,
        "value": transitions.value,
        "advantages": advantages,
        "returns": returns,
    }
    return world_major(fields)


def make_ppo_loss(agent, frozen, cfg):
    def loss_fn(trainable, batch):
        out = agent.forward((trainable, frozen), batch["obs"])
        log_prob = agent.log_prob_fn(out.mean, out.log_std, batch["action"])
        entropy = agent.entropy_fn(out.mean, out.log_std)
        loss, stats = ppo_loss_terms(log_prob, entropy, out.value, batch, cfg)
        return with_aux(loss, stats, out, batch["obs"], cfg)

    return loss_fn
