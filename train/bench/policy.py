"""The policy alone: forward samples/s and PPO / GRPO gradient updates, with model FLOPs utilisation."""

from __future__ import annotations

import time

from policies.init import random_init as random_model
from train.bench.common import Sizes, block, peak_memory_gb, time_call
from train.bench.results import Results


def bench_policy(res: Results, sizes: Sizes, matmul_rate: float | None) -> None:
    import jax
    import jax.numpy as jnp
    from flax import nnx

    from policies import get_config
    from policies.flops import forward_flops

    for name in sizes.policies:
        pcfg = get_config(name, dtype="bfloat16") if name != "tiny" else get_config(name)
        t0 = time.perf_counter()
        graphdef, state = nnx.split(random_model(pcfg))
        block(state)
        print(f"[bench] policy {name}: random init {time.perf_counter() - t0:.1f} s", flush=True)

        @jax.jit
        def forward(state, images, tokens, mask, proprio):
            m = nnx.merge(graphdef, state)
            return m(images, tokens, mask, proprio).mean

        seq = 16
        for batch in sizes.batch_sizes:
            images = jnp.zeros((batch, pcfg.num_images, pcfg.camera_size, pcfg.camera_size, 3), jnp.uint8)
            tokens = jnp.ones((batch, seq), jnp.int32)
            mask = jnp.ones((batch, seq), bool)
            proprio = jnp.zeros((batch, pcfg.proprio_dim), jnp.float32)
            try:
                compile_s, seconds, _ = time_call(forward, state, images, tokens, mask, proprio, repeats=5)
            except Exception as err:  # out of memory at this batch
                res.note(f"policy {name} batch {batch}: {type(err).__name__}: {str(err)[:200]}")
                break
            flops = forward_flops(pcfg, batch, seq)
            mfu = flops / seconds / matmul_rate if matmul_rate else None
            res.add(
                "policy",
                f"{name} forward samples/s @batch {batch}",
                batch / seconds,
                "samples/s",
                policy=name,
                batch=batch,
                compile_s=compile_s,
                mfu=mfu,
                peak_memory_gb=peak_memory_gb(),
            )
        del state


def _train_config(policy: str, num_worlds: int, camera_size: int, stage: str = "ppo", extra=()):
    from train.run.config import load_config

    overrides = [
        f"num_worlds={num_worlds}",
        f"policy.name={policy}",
        f"stage={stage}",
        "env.impl=warp",
        "env.render=true",
        f"env.camera_size={camera_size}",
        *extra,
    ]
    return load_config("gpu", overrides)


def _synthetic_batch(pcfg, env_cfg, batch: int, candidates: int, stage: str):
    """A training minibatch of the shapes the rollout stores (uint8 images, ids, proprio, actions)."""
    import jax.numpy as jnp

    size = env_cfg.camera_size
    obs = {f"pixels/{cam}": jnp.full((batch, size, size, 3), 127, jnp.uint8) for cam in ("overview", "wrist")}
    obs.update(proprio=jnp.zeros((batch, 5), jnp.float32), instruction=jnp.zeros((batch,), jnp.int32))
    zeros = jnp.zeros((batch,), jnp.float32)
    if stage == "ppo":
        return {
            "obs": obs,
            "action": jnp.zeros((batch, env_cfg.chunk, 5), jnp.float32),
            "log_prob": zeros,
            "value": zeros,
            "advantages": jnp.linspace(-1, 1, batch),
            "returns": zeros,
        }
    shape = (batch, candidates)
    return {
        "obs": obs,
        "action": jnp.zeros(shape + (env_cfg.chunk, 5), jnp.float32),
        "log_prob": jnp.zeros(shape),
        "advantages": jnp.ones(shape),
        "mask": jnp.ones(shape),
    }


def bench_update(res: Results, sizes: Sizes, matmul_rate: float | None) -> None:
    """PPO and GRPO gradient updates (one minibatch step, forward + backward + AdamW) in samples/s."""
    import jax

    from policies.flops import forward_flops
    from policies.tokenizer import build_word_tokenizer
    from train.algos import grpo as grpo_lib
    from train.algos import ppo as ppo_lib
    from train.algos.update import make_optimizer, sgd_epochs
    from train.run.trainer import build_policy

    for name in [p for p in sizes.policies if p != "tiny"] or list(sizes.policies):
        size = 224 if name == "openvla-7b" else 64  # the cameras each policy's recipe uses
        for stage in ("ppo", "grpo"):
            cfg = _train_config(name, 8, size if sizes.matmul_n > 2048 else sizes.image_sizes[0], stage)
            env_cfg = cfg.env
            try:
                # Random weights: the built-in word tokenizer's ids are in every config's vocabulary.
                agent, trainable, frozen, pcfg = build_policy(
                    cfg,
                    env_cfg,
                    value_head=stage == "ppo",
                    make_model=random_model,
                    tokenizer=build_word_tokenizer(),
                )
            except Exception as err:
                res.note(f"update {name}/{stage}: could not build the policy: {type(err).__name__}: {err}")
                break
            section = cfg.ppo if stage == "ppo" else cfg.grpo
            optimizer = make_optimizer(section.lr, section.max_grad_norm, cfg.ppo.value_lr if stage == "ppo" else None)
            opt_state = optimizer.init(trainable)

            # The weights are arguments, as in the trainer's step: a closure would bake them into the
            # program as constants (14 GB for the 7B base).
            @jax.jit
            def update(trainable, frozen, opt_state, batch, key):
                loss_fn = (
                    ppo_lib.make_ppo_loss(agent, frozen, section)
                    if stage == "ppo"
                    else grpo_lib.make_grpo_loss(agent, frozen, trainable, section)
                )
                return sgd_epochs(
                    loss_fn, optimizer, trainable, opt_state, batch, key, epochs=1, minibatches=1, accum=1
                )

            for batch in sizes.batch_sizes:
                data = _synthetic_batch(pcfg, env_cfg, batch, cfg.grpo.group_size, stage)
                try:
                    compile_s, seconds, _ = time_call(
                        update, trainable, frozen, opt_state, data, jax.random.key(0), repeats=3
                    )
                except Exception as err:  # out of memory at this batch
                    res.note(f"update {name}/{stage} batch {batch}: {type(err).__name__}: {str(err)[:200]}")
                    break
                # Convention: forward + backward = 3x the forward's model FLOPs.
                flops = 3 * forward_flops(pcfg, batch, agent.token_table.shape[1])
                mfu = flops / seconds / matmul_rate if matmul_rate else None
                res.add(
                    "update",
                    f"{name} {stage} update samples/s @batch {batch}",
                    batch / seconds,
                    "samples/s",
                    policy=name,
                    stage=stage,
                    batch=batch,
                    compile_s=compile_s,
                    mfu=mfu,
                    peak_memory_gb=peak_memory_gb(),
                )
