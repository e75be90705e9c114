"""Perception probe: how fast do the policy's own features learn where the instructed object is?

Supervised regression of the auxiliary head (the target's offset from the tool, `ppo.aux_target_loss`) on
freshly reset "move to <object>" scenes: no physics beyond the reset and no RL, so a vision option (camera
views, resolution and patch size, FiLM, batch size, learning rate) can be judged in minutes before a training
run is spent on it. The held-out error (RMS planar, metres) is read against two references on the same scenes:
  constant   one offset for every scene (the training mean): the features know nothing
  objects    the mean offset of the objects in the scene: they find the objects, not the one named
A policy that can act on "move to <object>" needs an error well below both.

  python bench/perception_probe.py [config] [dotted overrides] [--steps 600] [--batch 256] [--pool 4096]
      [--lr 1e-3] [--out probe.json]
"""

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp

from mjx_cdpr.batched import BatchedEnv
from train.algos.aux_warmup import collect_scenes, warm_up
from train.run.config import ConfigError, load_config
from train.run.trainer import build_policy

RESET_BATCH = 256  # worlds reset (and rendered) at once while collecting scenes


def collect(reset, count: int, seed: int) -> dict:
    """Observations and privileged state of `count` freshly reset scenes; `reset` is the jitted batch reset."""
    batches = -(-count // RESET_BATCH)
    keys = jnp.concatenate(
        [jax.random.split(jax.random.PRNGKey(seed * 100_003 + i), RESET_BATCH) for i in range(batches)]
    )
    scenes = collect_scenes(reset, keys, RESET_BATCH, privileged=True)
    return jax.tree.map(lambda x: jnp.asarray(x[:count]), scenes)


def policy_inputs(data: dict) -> dict:
    """What the policy and the loss read: everything but the privileged state the references use."""
    return {k: v for k, v in data.items() if k != "privileged"}


def planar_rms(error) -> float:
    return float(jnp.sqrt(jnp.mean(jnp.sum(jnp.square(error[:, :2]), axis=-1))))


def references(train: dict, test: dict) -> dict:
    """RMS planar error on the test scenes of the two reference predictors (module docstring)."""
    offset = test["critic"][:, :3]
    constant = jnp.mean(train["critic"][:, :3], axis=0)
    priv = test["privileged"]
    present = (priv["object_ids"] >= 0).astype(jnp.float32)[..., None]
    object_offsets = priv["object_pos"] - priv["tool_pos"][:, None, :]
    mean_object = jnp.sum(present * object_offsets, axis=1) / jnp.maximum(jnp.sum(present, axis=1), 1.0)
    return {"constant": planar_rms(offset - constant), "objects": planar_rms(offset - mean_object)}


def probe(cfg, steps: int, batch: int, pool: int, lr: float, log=print) -> dict:
    env_cfg = cfg.env
    agent, trainable, frozen, _ = build_policy(cfg, env_cfg)
    reset = jax.jit(BatchedEnv(env_cfg, RESET_BATCH).reset)  # one compile for both pools
    start = time.time()
    train, test = collect(reset, pool, seed=1), collect(reset, 512, seed=2)
    refs = references(train, test)
    log(
        f"[probe] {pool} + 512 scenes in {time.time() - start:.0f} s; references on the test scenes: "
        f"constant {refs['constant']:.3f} m, objects (not which) {refs['objects']:.3f} m"
    )
    train, test = policy_inputs(train), policy_inputs(test)
    # the trainer's perception warm-up (ppo.aux_warmup_steps) is these steps; the probe adds the references
    _, curve = warm_up(agent, trainable, frozen, train, test, steps, batch, lr, seed=0, log=log)
    return {"references_m": refs, "curve": curve, "steps": steps, "batch": batch, "pool": pool, "lr": lr}


def main(argv=None):
    p = argparse.ArgumentParser(
        prog="perception_probe", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("items", nargs="*", help="[config name] then dotted overrides")
    p.add_argument("--steps", type=int, default=600)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--pool", type=int, default=4096, help="training scenes, sampled with replacement")
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--out", type=Path)
    args = p.parse_args(argv)
    name, overrides = "cpu_pixels_objects", list(args.items)
    if overrides and "=" not in overrides[0]:
        name = overrides.pop(0)
    # every probe scene is "move to <object>", and the policy needs the auxiliary head
    overrides += ["env.instructions=all", "env.object_share=1.0", "ppo.aux_coef=1.0"]
    try:
        cfg = load_config(name, overrides)
        if not cfg.env.render:
            raise ConfigError(f"config {name}: the probe reads pixels; set env.render=true")
        result = probe(cfg, args.steps, args.batch, args.pool, args.lr)
    except ConfigError as err:
        sys.exit(f"error: {err}")
    result.update(config=name, overrides=args.items)
    if args.out:
        args.out.write_text(json.dumps(result, indent=1) + "\n")
        print(f"[probe] wrote {args.out}")


if __name__ == "__main__":
    main()
