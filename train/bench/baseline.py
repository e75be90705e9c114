"""The paper's stack as the baseline: C MuJoCo worlds stepped one after another from Python, two cameras
through mujoco.Renderer, and mujoco.rollout over threads."""

from __future__ import annotations

import os
import time

import numpy as np

from train.bench.common import Sizes
from train.bench.results import Results


def bench_baseline(res: Results, sizes: Sizes, render: bool = True) -> None:
    """The paper's stack: C MuJoCo worlds stepped one after another from Python, two cameras
    rendered with mujoco.Renderer; and mujoco.rollout over threads (physics only)."""
    import jax
    import mujoco
    from mujoco import rollout

    from mjx_cdpr import CDPREnv, EnvConfig, robot, scenes

    config = EnvConfig(impl="warp", render=False)
    env = CDPREnv(config)
    m = env.mj_model
    substeps = env.n_substeps

    @jax.jit
    @jax.vmap
    def start(key):  # the same randomised, cable-taut starts the env uses (no MJX compile)
        scene = scenes.sample_scene(key, config, env.layout)
        return robot.reset_qpos(env.index, scene.ee_start, 0.0, scene.object_pos)

    qpos, ctrl = start(jax.random.split(jax.random.PRNGKey(0), sizes.baseline_worlds))
    worlds = []
    for i in range(sizes.baseline_worlds):
        d = mujoco.MjData(m)
        d.qpos[:], d.ctrl[:] = np.asarray(qpos[i]), np.asarray(ctrl[i])
        mujoco.mj_forward(m, d)
        worlds.append(d)
    steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < sizes.baseline_seconds:
        for d in worlds:  # one sub-action per world, world after world, as the paper's loop did
            for _ in range(substeps):
                mujoco.mj_step(m, d)
            steps += substeps
    seq_rate = steps / (time.perf_counter() - t0)
    res.add(
        "baseline", "sequential physics steps/s", seq_rate, "physics steps/s", worlds=sizes.baseline_worlds, threads=1
    )
    res.add(
        "baseline",
        "sequential control steps/s",
        seq_rate / substeps,
        "control steps/s",
        worlds=sizes.baseline_worlds,
        threads=1,
    )

    nthread = os.cpu_count() or 1
    n_rollout = max(nthread * 4, sizes.baseline_worlds)
    state0 = np.zeros((n_rollout, mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)))
    for i in range(n_rollout):
        mujoco.mj_getState(m, worlds[i % len(worlds)], state0[i], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    nstep = substeps * 20
    datas = [mujoco.MjData(m) for _ in range(nthread)]
    with rollout.Rollout(nthread=nthread) as pool:
        pool.rollout(m, datas, state0, nstep=nstep)
        t0 = time.perf_counter()
        pool.rollout(m, datas, state0, nstep=nstep)
        thr_rate = n_rollout * nstep / (time.perf_counter() - t0)
    res.add(
        "baseline", "mujoco.rollout physics steps/s", thr_rate, "physics steps/s", worlds=n_rollout, threads=nthread
    )

    for size in sizes.image_sizes if render else ():
        try:
            renderer = mujoco.Renderer(m, height=size, width=size)
        except Exception as err:  # no OpenGL context on this machine
            res.note(f"sequential rendering baseline skipped at {size}px: {type(err).__name__}: {err}")
            return
        frames = 0
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < sizes.baseline_seconds / 2:
            for d in worlds:
                for cam in ("overview", "wrist"):
                    renderer.update_scene(d, camera=cam)
                    renderer.render()
                    frames += 1
        rate = frames / (time.perf_counter() - t0)
        renderer.close()
        res.add("baseline", f"sequential camera frames/s@{size}", rate, "camera frames/s", image_size=size)
        # Physics + rendering as the paper's loop ran it: per decision, chunk sub-actions then 2 frames.
        per_decision = config.chunk * substeps / seq_rate + 2 / rate
        res.add(
            "baseline",
            f"sequential sim+render control steps/s@{size}",
            config.chunk / per_decision,
            "control steps/s",
            image_size=size,
        )
