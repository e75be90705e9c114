"""Perception warm-up: supervised steps of the auxiliary target loss on freshly reset scenes, before RL.

The auxiliary head (ppo.aux_coef) learns the instructed object's offset from the tool out of the policy's own
features; on "move to <object>" the towers need far more gradient steps to find the named object than the
RL updates of a CPU budget give (docs/move-to-object.md). Reset scenes cost one render and no physics, and with
the head on the vision tokens (policy aux_source "vision") a step runs no LLM pass, so a few minutes of these
steps precede the first update. Training-time help only: the labels are simulator state, the actor's inputs
stay the cameras and the instruction, and the action head is untouched.

    collect_scenes(reset, keys, batch, privileged) -> dict   observations of freshly reset scenes, batch by batch
    every_object_a_target(scenes) -> dict   each present object of each "move to <object>" scene as a target
    warm_up(agent, trainable, frozen, scenes, held_out, steps, batch, lr, seed, direction_weight, extra, log,
            targets) -> (trainable, curve)
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

from mjx_cdpr.instructions import NUM_DIRECTIONS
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


def every_object_a_target(scenes: dict) -> dict:
    """Each present object of each scene as a target of its own: rows (scene index, the instruction naming it, its
    obs["critic"]: its offset from the tool, the tool's position), from the privileged state collect_scenes keeps.
    Sampled in place of the scenes' own instructions, one image comes with as many answers as it has objects, so
    the loss can only fall by reading the instruction (with one instruction per scene, predicting the most
    salient object also lowers it)."""
    priv = scenes["privileged"]
    scene, slot = np.nonzero(priv["object_ids"] >= 0)
    tool = priv["tool_pos"][scene]
    offset = priv["object_pos"][scene, slot] - tool
    return {
        "scene": scene,
        "instruction": (NUM_DIRECTIONS + priv["object_ids"][scene, slot]).astype(np.int32),
        "critic": np.concatenate([offset, tool], axis=-1).astype(np.float32),
    }


def _draw(rng, scenes: dict, count: int, targets: dict | None) -> dict:
    """`count` samples of the pool: scenes as collected, or (targets) rows of every_object_a_target."""
    if targets is None:
        idx = rng.integers(0, len(scenes["instruction"]), count)
        return {k: v[idx] for k, v in scenes.items() if k != "privileged"}
    rows = rng.integers(0, len(targets["scene"]), count)
    idx = targets["scene"][rows]
    data = {k: v[idx] for k, v in scenes.items() if k != "privileged"}
    data.update(instruction=targets["instruction"][rows], critic=targets["critic"][rows])
    return data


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
    targets: dict | None = None,
    direction_axis_m: float = 0.0,
):
    """`steps` Adam steps (own optimiser state, dropped afterwards) of the auxiliary loss on batches drawn from
    `scenes` (`batch` a step), each with `extra` = (more scenes, how many a step) drawn from a second pool (the
    directions' scenes beside the objects', so that they add to the object samples of a step instead of taking
    their place); the error on `held_out` scenes (never trained on) is measured EVAL_POINTS times. Returns the new
    trainable params and the curve [{step, error_m, held_out_error_m, [held_out_direction_error_m,] seconds}]: the
    errors on the "move to <object>" scenes, and with a direction_weight > 0 on the directions' too. With `targets`
    (every_object_a_target of `scenes`) the object samples are drawn from its rows; held-out scenes keep their own
    instructions either way. `direction_axis_m`: the directions' labels (train.algos.ppo.aux_labels)."""

    def loss_fn(params, data):
        return aux_target_loss(agent.forward((params, frozen), data).aux, data, direction_weight, direction_axis_m)

    opt = optax.adam(lr)

    @jax.jit
    def step(params, opt_state, data):
        (_, stats), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, data)
        updates, opt_state = opt.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, stats["aux_error_m"]

    errors = jax.jit(lambda params, data: {k: v for k, v in loss_fn(params, data)[1].items() if k != "aux_loss"})
    rng = np.random.default_rng(seed)
    held_out = {k: v for k, v in held_out.items() if k != "privileged"}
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
            left = f", about {row['seconds'] / i * (steps - i):.0f} s left" if 0 < i < steps else ""
            curve.append(row)
            recent = []
            trained = "" if row["error_m"] is None else f"training batches {row['error_m']:.3f} m, "
            log(
                f"[aux warm-up] step {i}/{steps}: {trained}held-out scenes {row['held_out_error_m']:.3f} m"
                f"{directions} ({row['seconds']:.0f} s{left})"
            )
        if i < steps:
            data = _draw(rng, scenes, batch, targets)
            if extra is not None:
                more, per_step = extra
                data = jax.tree.map(lambda a, b: np.concatenate([a, b]), data, _draw(rng, more, per_step, None))
            params, opt_state, err = step(params, opt_state, jax.tree.map(jnp.asarray, data))
            recent.append(err)
    return params, curve
