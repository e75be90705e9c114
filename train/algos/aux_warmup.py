"""Perception warm-up: supervised steps of the auxiliary target loss on freshly reset scenes, before RL.

The auxiliary head (ppo.aux_coef) learns the instructed object's offset from the tool out of the policy's own
features; on "move to <object>" the towers need far more gradient steps to find the named object than the
RL updates of a CPU budget give (docs/move-to-object.md). Reset scenes cost one render and no physics, and with
the head on the vision tokens (policy aux_source "vision") a step runs no LLM pass, so a few minutes of these
steps precede the first update. Training-time help only: the labels are simulator state, the actor's inputs
stay the cameras and the instruction, and the action head is untouched.

    collect_scenes(reset, keys, batch) -> dict      observations of freshly reset scenes, batch by batch
    warm_up(agent, trainable, frozen, scenes, held_out, steps, batch, lr, seed, direction_weight, extra, log)
        -> (trainable, curve)
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

from train.algos.ppo import aux_target_loss

EVAL_POINTS = 6  # error measurements over a warm-up (and one before it)


def collect_scenes(reset, keys, batch: int, privileged: bool = False) -> dict:
    """The observations of one freshly reset scene per key, `batch` worlds per call of the jitted batch reset
    `reset`; keys (N, 2) with N a multiple of `batch`. With `privileged`, also the simulator state (under
    "privileged": the probe's references read it; the policy and the loss never do)."""
    parts = []
    for start in range(0, len(keys), batch):
        state = reset(keys[start : start + batch])
        part = {k: v for k, v in state.obs.items() if k != "state"}
        if privileged:
            part["privileged"] = state.info["privileged"]
        parts.append(jax.device_get(part))
    return jax.tree.map(lambda *x: np.concatenate(x), *parts)


def warm_up(
    agent,
    trainable,
    frozen,
    scenes: dict,
    held_out: dict,
    steps: int,
    batch: int,
    lr: float,
    seed: int,
    direction_weight: float = 0.0,
    extra: tuple[dict, int] | None = None,
    log=print,
):
    """`steps` Adam steps (own optimiser state, dropped afterwards) of the auxiliary loss on batches drawn from
    `scenes` (`batch` a step), each with `extra` = (more scenes, how many a step) drawn from a second pool (the
    directions' scenes beside the objects', so that they add to the object samples of a step instead of taking
    their place); the error on `held_out` scenes (never trained on) is measured EVAL_POINTS times. Returns the new
    trainable params and the curve [{step, error_m, held_out_error_m, [held_out_direction_error_m,] seconds}]: the
    errors on the "move to <object>" scenes, and with a direction_weight > 0 on the directions' too."""

    def loss_fn(params, data):
        return aux_target_loss(agent.forward((params, frozen), data).aux, data, direction_weight)

    opt = optax.adam(lr)

    @jax.jit
    def step(params, opt_state, data):
        (_, stats), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, data)
        updates, opt_state = opt.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, stats["aux_error_m"]

    errors = jax.jit(lambda params, data: {k: v for k, v in loss_fn(params, data)[1].items() if k != "aux_loss"})
    rng = np.random.default_rng(seed)
    count = len(scenes["instruction"])
    params, opt_state = trainable, opt.init(trainable)
    curve, recent, start = [], [], time.perf_counter()
    every = max(steps // EVAL_POINTS, 1)
    for i in range(steps + 1):
        if i % every == 0 or i == steps:
            held = {k: float(v) for k, v in errors(params, held_out).items()}
            row = {
                "step": i,
                # on the training batches since the last row (read here: no device sync in the step loop)
                "error_m": float(np.mean(jax.device_get(recent))) if recent else None,
                "held_out_error_m": held["aux_error_m"],
            }
            directions = ""
            if "aux_direction_error_m" in held:
                row["held_out_direction_error_m"] = held["aux_direction_error_m"]
                directions = f", directions {held['aux_direction_error_m']:.3f} m"
            row["seconds"] = round(time.perf_counter() - start, 1)
            curve.append(row)
            recent = []
            trained = "" if row["error_m"] is None else f"training batches {row['error_m']:.3f} m, "
            log(
                f"[aux warm-up] step {i}/{steps}: {trained}held-out scenes {row['held_out_error_m']:.3f} m"
                f"{directions} ({row['seconds']:.0f} s)"
            )
        if i < steps:
            idx = rng.integers(0, count, batch)
            data = jax.tree.map(lambda x: x[idx], scenes)
            if extra is not None:
                more, per_step = extra
                jdx = rng.integers(0, len(more["instruction"]), per_step)
                data = jax.tree.map(lambda a, b: np.concatenate([a, b[jdx]]), data, more)
            params, opt_state, err = step(params, opt_state, jax.tree.map(jnp.asarray, data))
            recent.append(err)
    return params, curve
