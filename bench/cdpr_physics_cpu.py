"""Quick CPU throughput check of the CDPR model: physics steps/s and PID-controlled steps/s.

    JAX_PLATFORMS=cpu python bench/cdpr_physics_cpu.py [--impl jax warp] [--worlds 64] [--reps 5]

"physics": a jitted, vmapped scan of 5 ``mjx.step`` calls (one 0.05 s control tick) on ``--worlds``
worlds, all eight objects parked. "pid": the same tick through ``controller.hold`` (the cable-space
PID runs before every physics step). Counts are world-steps per second (worlds x physics steps / wall
time), after a warm-up call; compile time is reported separately. One JSON line per (impl, part).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
import warnings

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import warp  # noqa: E402

warp.config.log_level = warp.LOG_WARNING

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from mujoco import mjx  # noqa: E402

from mjx_cdpr import controller, robot  # noqa: E402


def bench(impl: str, n_worlds: int, reps: int) -> list[dict]:
    m, idx = robot.build_model()
    mx = mjx.put_model(m, impl=impl)
    kw = {"naconmax": 48 * n_worlds, "njmax": 256} if impl == "warp" else {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        d0 = mjx.make_data(m, impl=impl, **kw)
    params = controller.DEFAULT_PARAMS
    n_sub = idx.n_substeps(0.05)
    rng = np.random.default_rng(0)
    ee = jnp.asarray(rng.uniform([-0.4, -0.4, 0.35], [0.4, 0.4, 0.55], (n_worlds, 3)), jnp.float32)

    def reset(p):
        qpos, ctrl = robot.reset_qpos(idx, p, 0.0, idx.park_positions)
        # reset_qpos leaves every tendon exactly at its limit; the first mjx.step recomputes the rest
        d = d0.replace(qpos=qpos, ctrl=ctrl, ten_length=jnp.asarray(idx.cable_max_length, jnp.float32))
        return d, controller.init_controller_state(params, idx, p, d)

    data, state = jax.jit(jax.vmap(reset))(ee)
    target = ee + 0.01
    physics = jax.jit(jax.vmap(lambda d: jax.lax.scan(lambda d, _: (mjx.step(mx, d), None), d, None, length=n_sub)[0]))
    pid = jax.jit(jax.vmap(lambda d, s, tp: controller.hold(mx, d, s, tp, 0.0, 0.0, n_sub, params, idx)))
    results = []
    for part, fn, args in (("physics", physics, (data,)), ("pid", pid, (data, state, target))):
        t0 = time.perf_counter()
        out = fn(*args)
        jax.block_until_ready(out)
        compile_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        for _ in range(reps):
            out = fn(*args)
        jax.block_until_ready(out)
        run_s = time.perf_counter() - t0
        finite = bool(np.all(np.isfinite(np.asarray((out if part == "physics" else out[0]).qpos))))
        results.append(
            {
                "impl": impl,
                "part": part,
                "worlds": n_worlds,
                "steps_per_s": n_worlds * n_sub * reps / run_s,
                "compile_s": compile_s,
                "finite": finite,
                "device": "cpu",
                "cpu_count": os.cpu_count(),
                "machine": platform.machine(),
            }
        )
        print(json.dumps(results[-1]), flush=True)
    return results


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--impl", nargs="+", default=["jax", "warp"], choices=["jax", "warp"])
    ap.add_argument("--worlds", type=int, default=64)
    ap.add_argument("--reps", type=int, default=5)
    args = ap.parse_args()
    for impl in args.impl:
        bench(impl, args.worlds, args.reps)


if __name__ == "__main__":
    main()
