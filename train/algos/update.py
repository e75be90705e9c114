"""Optimiser and the epochs x shuffled-minibatches x gradient-accumulation loop, all inside jit."""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import optax

from train.algos.agent import param_labels


def make_optimizer(lr: float, max_grad_norm: float, value_lr: float | None = None):
    """AdamW (eps 1e-5, no weight decay); the value head gets `value_lr`.

    Policy (LoRA, action head, log-std) and value-head gradients are clipped to `max_grad_norm` each,
    by their own global norms, so a growing value loss cannot scale the policy step down."""

    def clipped_adamw(rate):
        return optax.chain(optax.clip_by_global_norm(max_grad_norm), optax.adamw(rate, eps=1e-5, weight_decay=0.0))

    value_lr = lr if value_lr is None else value_lr
    return optax.multi_transform({"policy": clipped_adamw(lr), "value": clipped_adamw(value_lr)}, param_labels)


def _split_leading(tree, parts: int):
    return jax.tree.map(lambda x: x.reshape((parts, x.shape[0] // parts) + x.shape[1:]), tree)


def accumulated_grads(loss_fn: Callable, trainable, batch, accum: int):
    """Mean loss/metrics/grads over `accum` equal micro-batches of `batch` (lax.scan)."""
    grad_fn = jax.value_and_grad(loss_fn, has_aux=True)
    if accum == 1:
        (loss, metrics), grads = grad_fn(trainable, batch)
        return loss, metrics, grads

    def body(acc, micro):
        (loss, metrics), grads = grad_fn(trainable, micro)
        return jax.tree.map(jnp.add, acc, (loss, metrics, grads)), None

    micro = _split_leading(batch, accum)
    first = jax.tree.map(lambda x: x[0], micro)
    (loss_shape, metrics_shape), grads_shape = jax.eval_shape(grad_fn, trainable, first)
    zeros = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), (loss_shape, metrics_shape, grads_shape))
    total, _ = jax.lax.scan(body, zeros, micro)
    return jax.tree.map(lambda x: x / accum, total)


def sgd_epochs(
    loss_fn: Callable,
    optimizer,
    trainable,
    opt_state,
    batch,
    key,
    *,
    epochs: int,
    minibatches: int,
    accum: int,
    batch_constraint: Callable = lambda x: x,
):
    """loss_fn(trainable, minibatch) -> (loss, metrics). `batch` leaves share the leading sample axis.

    Returns (trainable, opt_state, metrics averaged over all minibatch steps).
    """
    num_samples = jax.tree.leaves(batch)[0].shape[0]

    def minibatch_step(carry, minibatch):
        trainable, opt_state = carry
        loss, metrics, grads = accumulated_grads(loss_fn, trainable, minibatch, accum)
        updates, opt_state = optimizer.update(grads, opt_state, trainable)
        trainable = optax.apply_updates(trainable, updates)
        metrics = dict(metrics, loss=loss, grad_norm=optax.global_norm(grads))
        return (trainable, opt_state), metrics

    def epoch(carry, epoch_key):
        order = jax.random.permutation(epoch_key, num_samples)
        shuffled = jax.tree.map(lambda x: batch_constraint(jnp.take(x, order, axis=0)), batch)
        carry, metrics = jax.lax.scan(minibatch_step, carry, _split_leading(shuffled, minibatches))
        return carry, metrics

    (trainable, opt_state), metrics = jax.lax.scan(epoch, (trainable, opt_state), jax.random.split(key, epochs))
    return trainable, opt_state, jax.tree.map(jnp.mean, metrics)
