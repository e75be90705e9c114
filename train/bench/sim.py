"""Simulation alone: physics + PID (control and physics steps/s) and batch rendering of both cameras."""

from __future__ import annotations

import time

from train.bench.common import Sizes, block, time_call
from train.bench.results import Results


def _env_rollout_fn(env, decisions: int):
    """jit(scan over `decisions` env steps with random actions) on an already batched env."""
    import jax

    def run(state, key):
        def body(carry, k):
            s = carry
            action = jax.random.uniform(k, (s.reward.shape[0], env.action_size), minval=-1, maxval=1)
            s = env.step(s, action)
            return s, s.reward.mean()

        keys = jax.random.split(key, decisions)
        state, rewards = jax.lax.scan(body, state, keys)
        return state, rewards

    return jax.jit(run)


def bench_physics(res: Results, sizes: Sizes, impls: tuple[str, ...]) -> None:
    import jax

    from mjx_cdpr import EnvConfig, make_env

    for impl in impls:
        for n in sizes.worlds:
            config = EnvConfig(impl=impl, render=False)
            env = make_env(config, num_worlds=n)
            t0 = time.perf_counter()
            state = block(jax.jit(env.reset)(jax.random.split(jax.random.PRNGKey(0), n)))
            reset_s = time.perf_counter() - t0
            run = _env_rollout_fn(env, sizes.decisions)
            compile_s, seconds, _ = time_call(run, state, jax.random.key(1), repeats=2)
            substeps = env.base.n_substeps
            control = n * sizes.decisions * config.chunk / seconds
            res.add(
                "physics",
                f"{impl} control steps/s @{n}",
                control,
                "control steps/s",
                impl=impl,
                worlds=n,
                compile_s=compile_s,
                reset_s=reset_s,
            )
            res.add(
                "physics",
                f"{impl} physics steps/s @{n}",
                control * substeps,
                "physics steps/s",
                impl=impl,
                worlds=n,
                substeps=substeps,
            )


def bench_render(res: Results, sizes: Sizes) -> None:
    import jax

    from mjx_cdpr import EnvConfig, make_env, scenes

    for size in sizes.image_sizes:
        for n in sizes.render_worlds:
            config = EnvConfig(impl="warp", render=True, camera_size=size)
            env = make_env(config, num_worlds=n)
            state = block(jax.jit(env.reset)(jax.random.split(jax.random.PRNGKey(0), n)))
            inner = env.base
            ps = state.pipeline_state

            @jax.jit
            @jax.vmap
            def render(visuals, data):  # per-world domain randomisation, as in the env
                return inner.renderer.render(scenes.apply_visuals(inner.mx, visuals), data)

            compile_s, seconds, _ = time_call(render, ps.scene.visuals, ps.data, repeats=5)
            res.add(
                "render",
                f"2 cameras @{size}px, {n} worlds",
                2 * n / seconds,
                "camera frames/s",
                image_size=size,
                worlds=n,
                compile_s=compile_s,
            )
            # Simulation + rendering per decision, as the RL loop runs it.
            run = _env_rollout_fn(env, sizes.decisions)
            compile_s, seconds, _ = time_call(run, state, jax.random.key(1), repeats=2)
            control = n * sizes.decisions * config.chunk / seconds
            row = res.add(
                "sim_render",
                f"sim+render control steps/s @{size}px, {n} worlds",
                control,
                "control steps/s",
                image_size=size,
                worlds=n,
                compile_s=compile_s,
            )
            base = res.get("baseline", f"sequential sim+render control steps/s@{size}")
            if base:
                row["ratio_vs_sequential"] = control / base["value"]
