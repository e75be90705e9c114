"""The whole RL iteration of a training config, as `mjx-cdpr-train` runs it, and its split by stage.

`bench_iteration` builds the trainer of each config named (default: the GPU recipe's gpu and gpu_grpo,
plus the recipe as shipped on 2026-12-13 from bench/configs/ for the before figures) and times its
jitted update (`Trainer.step`). Then it times the update's stages as separate jitted sub-programs on
the same env, policy and parameters (timed sub-programs, not a profiler trace):

    reset       one fresh reset of every world (scene sampling, forward kinematics, one render)
    policy      the rollout's policy forward for every world (one decision)
    physics     one decision of every world: 8 sub-actions x the PID and the physics substeps
    render      both cameras for every world
    auto_reset  fresh scenes for the worlds whose episode ended (all of them, as the cond's taken branch)
    gae         advantages and returns of the update's rollout (PPO)
    sgd         the update's epochs x minibatches of forward + backward + AdamW on a batch of its shape

and composes them as the update runs them: reset + T x (policy + physics + render + auto_reset) + gae
+ sgd for PPO (T decisions per update; GRPO steps G candidates per decision, so its physics runs on
G x the worlds). The sum beside the measured update says how much the split explains.
"""

from __future__ import annotations

import time
from pathlib import Path

from train.bench.common import Sizes, block, peak_memory_gb, time_call
from train.bench.results import Results

BEFORE_CONFIG = Path(__file__).resolve().parents[2] / "bench" / "configs" / "gpu-2026-12-13.yaml"
GPU_CONFIGS = ("gpu", "gpu_grpo", str(BEFORE_CONFIG))
# Small enough for a 2-core CPU: the same code path at toy sizes.
CPU_OVERRIDES = (
    "num_worlds=4",
    "env.camera_size=32",
    "decisions_per_update=2",
    "policy.name=tiny",
    "policy.overrides={}",
    "ppo.minibatches=2",
    "ppo.grad_accum=1",
    "grpo.minibatches=2",
    "grpo.grad_accum=1",
)


def _label(name: str) -> str:
    return Path(name).stem if name.endswith(".yaml") else name


def _sub_programs(trainer) -> dict:
    """Seconds per call of each stage of the trainer's update, on its own env, policy and parameters."""
    import jax
    import jax.numpy as jnp

    from train.algos import ppo as ppo_lib
    from train.algos.rollout import Transition, policy_obs

    env, agent, cfg = trainer.env, trainer.agent, trainer.cfg
    params = (trainer.trainable, trainer.frozen)
    n, t = env.num_worlds, trainer.decisions_per_update
    keys = jax.random.split(jax.random.PRNGKey(3), n)
    out = {}
    reset = jax.jit(env.reset)
    _, out["reset"], state = time_call(reset, keys)
    act = jax.jit(agent.act)
    _, out["policy"], (action, log_prob, value) = time_call(act, params, state.obs, keys)
    group = cfg.grpo.group_size if trainer.is_grpo and cfg.grpo.mode == "step" else 1
    if group > 1:
        candidates = jnp.repeat(action, group, axis=0)
        advance = jax.jit(lambda s, a: env.advance(env.branch(s, group), a))
        _, out["physics"], stepped = time_call(advance, state, candidates)
        pick = jax.jit(lambda s: env.pick(s, group, jnp.zeros(n, jnp.int32)))
        stepped = block(pick(stepped))
    else:
        advance = jax.jit(env.advance)
        _, out["physics"], stepped = time_call(advance, state, action)
    observe = jax.jit(env.observe)
    _, out["render"], _ = time_call(observe, stepped)
    ended = stepped.replace(done=jnp.ones_like(stepped.done))
    reset_done = jax.jit(env.reset_done)
    _, out["auto_reset"], _ = time_call(reset_done, ended, keys)

    # The update's batch: T decisions of every world, with the rollout's observation shapes.
    obs = jax.tree.map(lambda x: jnp.broadcast_to(x, (t,) + x.shape), policy_obs(state.obs))
    rewards = jax.random.normal(jax.random.PRNGKey(4), (t, n))
    zeros = jnp.zeros((t, n))
    actions = jnp.broadcast_to(action, (t,) + action.shape)
    if trainer.is_grpo:
        from train.algos import grpo as grpo_lib

        k = group if cfg.grpo.mode == "step" else 1
        batch = {
            "obs": jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), obs),
            "action": jnp.repeat(actions.reshape((-1,) + action.shape[1:])[:, None], k, axis=1),
            "log_prob": jnp.repeat(jnp.broadcast_to(log_prob, (t, n)).reshape(-1)[:, None], k, axis=1),
            "advantages": jnp.repeat(rewards.reshape(-1)[:, None], k, axis=1),
            "mask": jnp.ones((t * n, k)),
        }
        loss = grpo_lib.make_grpo_loss(agent, trainer.frozen, trainer.ref_trainable, cfg.grpo)
    else:
        transitions = Transition(
            obs=obs,
            action=actions,
            log_prob=jnp.broadcast_to(log_prob, (t, n)),
            value=jnp.broadcast_to(value, (t, n)),
            reward=rewards,
            done=zeros.at[-1].set(1.0),
            truncation=zeros,
            success=zeros,
            bootstrap_value=zeros,
            episode_return=zeros,
            nan_actions=zeros,
        )
        gae = jax.jit(lambda tr, v: ppo_lib.ppo_batch(tr, v, cfg.ppo))
        _, out["gae"], batch = time_call(gae, transitions, value)
        loss = ppo_lib.make_ppo_loss(agent, trainer.frozen, cfg.ppo)

    @jax.jit
    def sgd(trainable, opt_state, batch, key):
        return trainer._sgd(loss, trainable, opt_state, batch, key)[2]

    _, out["sgd"], _ = time_call(sgd, trainer.trainable, trainer.opt_state, batch, jax.random.PRNGKey(5), repeats=1)
    return out


def compose(split: dict, decisions: int) -> dict:
    """Seconds per update of each stage, as the update runs them."""
    per_decision = ("policy", "physics", "render", "auto_reset")
    stages = {name: split[name] * (decisions if name in per_decision else 1) for name in split}
    stages["sum"] = sum(stages.values())
    return stages


def bench_iteration(res: Results, sizes: Sizes, matmul_rate: float | None, configs, overrides=()) -> None:
    from policies.flops import forward_flops
    from train.run.config import load_config
    from train.run.sharding import make_mesh
    from train.run.trainer import Trainer

    for name in configs:
        for devices in sizes.device_counts:
            cfg = load_config(name, overrides)
            if devices > 1:  # weak scaling: the config's worlds on every device
                cfg = load_config(name, (*overrides, f"num_worlds={cfg.num_worlds * devices}"))
            t0 = time.perf_counter()
            trainer = Trainer(cfg, mesh=make_mesh(devices))
            build_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            trainer.step(0)
            compile_s = time.perf_counter() - t0
            times = []
            for u in range(1, 4):  # up to 3 timed updates; one when an update takes long (device time is short)
                t0 = time.perf_counter()
                trainer.step(u)
                times.append(time.perf_counter() - t0)
                if times[-1] > 5.0:
                    break
            seconds = sum(times) / len(times)
            env_cfg = cfg.env
            control = trainer.env_steps_per_update * env_cfg.chunk / seconds
            pcfg = trainer.policy_cfg
            samples = trainer.cfg.num_worlds * trainer.decisions_per_update
            section = trainer.section
            # Model FLOPs of one update: the rollout's forward per decision + epochs x (forward + backward).
            flops = forward_flops(pcfg, samples, trainer.agent.token_table.shape[1]) * (1 + 3 * section.epochs)
            row = dict(
                config=_label(name),
                stage=cfg.stage,
                policy=cfg.policy.name,
                image_size=env_cfg.camera_size,
                worlds=cfg.num_worlds,
                decisions_per_update=trainer.decisions_per_update,
                devices=devices,
                worlds_per_device=cfg.num_worlds // devices,
                control_steps_per_s_per_device=control / devices,
                build_s=build_s,
                compile_s=compile_s,
                seconds_per_update=seconds,
                timed_updates=len(times),
                model_tflop_per_update=flops / 1e12,
                mfu=flops / seconds / matmul_rate if matmul_rate else None,
                peak_memory_gb=peak_memory_gb(),
            )
            if devices == 1:
                split = compose(_sub_programs(trainer), trainer.decisions_per_update)
                policy_s = split["policy"] + split["sgd"]
                row.update({f"split_{k}_s": v for k, v in split.items()})
                row.update(policy_share=policy_s / seconds, split_explains=split["sum"] / seconds)
                if name.endswith(".yaml") and Path(name).resolve() == BEFORE_CONFIG:
                    # As shipped, every decision also rendered the reset's views and ran the policy on the
                    # final views for the truncation bootstrap: one more render and forward per decision.
                    row["split_sum_as_shipped_s"] = split["sum"] + split["policy"] + split["render"]
            res.add(
                "iteration",
                f"{_label(name)} {cfg.stage.upper()} iteration @{env_cfg.camera_size}px, {cfg.num_worlds} worlds on "
                f"{devices} device(s)",
                control,
                "control steps/s",
                **row,
            )
            del trainer


def device_counts() -> tuple[int, ...]:
    """1, 2, 4, ... and all local devices: the default scaling sweep."""
    import jax

    total = jax.device_count()
    return tuple(sorted({2**k for k in range(total.bit_length()) if 2**k <= total} | {total}))
