"""Throughput benchmark: physics, rendering, policy, updates and the full RL iteration, each
beside the sequential C-MuJoCo stack the paper used, measured in one run.

    mjx-cdpr-bench                                   # sizes picked for the device (CPU: minutes)
    mjx-cdpr-bench --parts physics,render --worlds 1024,8192 --image-sizes 128,224

Writes `bench/results/<device>-<date>.json` and `.md`; the JSON is rewritten after every figure,
so a run that dies keeps what it measured. Compile time is reported apart from run time.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import platform
import re
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

PARTS = ("matmul", "baseline", "physics", "render", "policy", "update", "iteration")
IMPLS = ("warp", "jax")
POLICIES = ("tiny", "small", "openvla-7b")

# Issue 5 targets, for one H100.
TARGETS = {
    "physics/control_steps_per_s@8192": 1_000_000,
    "render/frames_per_s@128": 250_000,
    "render/frames_per_s@224": 100_000,
    "policy/mfu/openvla-7b": 0.65,
    "update/mfu/openvla-7b": 0.65,
    "iteration/control_steps_per_s/small@128": 200_000,
    "sim_render_vs_sequential": 150.0,
    # Issue 6: data-parallel scaling of the small-policy iteration (per-device rate at 8 vs 1 device).
    "iteration/scaling_efficiency/small@8": 0.90,
}


@dataclasses.dataclass
class Sizes:
    worlds: tuple[int, ...]
    render_worlds: tuple[int, ...]
    image_sizes: tuple[int, ...]
    policies: tuple[str, ...]
    batch_sizes: tuple[int, ...]
    matmul_n: int
    decisions: int
    baseline_worlds: int
    baseline_seconds: float
    iteration_worlds: tuple[int, ...]  # per device
    device_counts: tuple[int, ...] = (1,)


def default_sizes(on_gpu: bool) -> Sizes:
    if on_gpu:
        return Sizes(
            worlds=(256, 1024, 4096, 8192, 16384),
            render_worlds=(1024, 4096),
            image_sizes=(64, 128, 224),
            policies=POLICIES,
            batch_sizes=(16, 64, 256),
            matmul_n=8192,
            decisions=8,
            baseline_worlds=12,
            baseline_seconds=6.0,
            iteration_worlds=(1024,),
        )
    return Sizes(
        worlds=(16, 64),
        render_worlds=(8,),
        image_sizes=(32, 64),
        policies=("tiny",),
        batch_sizes=(4, 16),
        matmul_n=1024,
        decisions=2,
        baseline_worlds=4,
        baseline_seconds=3.0,
        iteration_worlds=(8,),
    )


def _ints(text: str) -> tuple[int, ...]:
    try:
        values = tuple(int(v) for v in text.split(",") if v)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"expected positive integers, got {text!r}")
    return values


def _choices(allowed: tuple[str, ...]) -> Callable[[str], tuple[str, ...]]:
    def parse(text: str) -> tuple[str, ...]:
        values = tuple(v for v in text.split(",") if v)
        unknown = [v for v in values if v not in allowed]
        if unknown or not values:
            raise argparse.ArgumentTypeError(f"unknown {unknown or text!r}; choose from {', '.join(allowed)}")
        return values

    return parse


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="mjx-cdpr-bench", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--parts", type=_choices(PARTS), default=PARTS, help=f"comma list of {PARTS}")
    p.add_argument("--impls", type=_choices(IMPLS), default=IMPLS)
    p.add_argument("--worlds", type=_ints, help="world counts for physics")
    p.add_argument("--iteration-worlds", type=_ints, help="world counts per device for the iteration")
    p.add_argument(
        "--devices",
        type=_ints,
        help="device counts for the iteration's data-parallel scaling (default: 1, 2, 4, ... "
        "up to all local devices); each runs iteration-worlds x devices worlds",
    )
    p.add_argument("--render-worlds", type=_ints, help="world counts for rendering")
    p.add_argument("--image-sizes", type=_ints, help="camera resolutions (px)")
    p.add_argument("--policies", type=_choices(POLICIES), help="policy configs")
    p.add_argument("--batch-sizes", type=_ints, help="policy/update batch sizes")
    p.add_argument("--decisions", type=_ints, help="decisions per timed call (scan length)")
    p.add_argument("--out", type=Path, default=Path("bench/results"), help="output folder")
    p.add_argument("--tag", default="", help="suffix for the output file names")
    p.add_argument(
        "--combine",
        type=Path,
        nargs="+",
        metavar="JSON",
        help="merge saved result files of one device (e.g. a run and its baseline) into one table",
    )
    p.add_argument(
        "--no-baseline-render",
        action="store_true",
        help="baseline: step C MuJoCo only, skip the mujoco.Renderer (OpenGL) frames",
    )
    return p.parse_args(argv)


def device_name() -> str:
    import jax

    dev = jax.devices()[0]
    if dev.platform == "cpu":
        return f"cpu-{os.cpu_count()}core"
    return re.sub(r"[^A-Za-z0-9]+", "-", dev.device_kind).strip("-").lower()


def block(tree):
    import jax

    return jax.block_until_ready(tree)


def time_call(fn: Callable, *args, repeats: int = 3) -> tuple[float, float, Any]:
    """(compile+first-call seconds, mean seconds per later call, last output)."""
    t0 = time.perf_counter()
    out = block(fn(*args))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(repeats):
        out = block(fn(*args))
    return first, (time.perf_counter() - t0) / repeats, out


class Results:
    """Figures in one run; flushed to JSON after every figure."""

    def __init__(self, out_dir: Path, device: str, tag: str):
        stamp = datetime.date.today().isoformat()
        stem = f"{device}-{stamp}" + (f"-{tag}" if tag else "")
        out_dir.mkdir(parents=True, exist_ok=True)
        self.json_path = out_dir / f"{stem}.json"
        self.md_path = out_dir / f"{stem}.md"
        import jax

        self.meta = {
            "device": device,
            "date": stamp,
            "jax": jax.__version__,
            "python": platform.python_version(),
            "host_cpus": os.cpu_count(),
            "devices": [str(d) for d in jax.devices()],
        }
        self.rows: list[dict] = []
        self.notes: list[str] = []

    def add(self, part: str, name: str, value: float, unit: str, **extra) -> dict:
        row = {"part": part, "name": name, "value": float(value), "unit": unit, **extra}
        self.rows.append(row)
        print(
            f"[bench] {part:9s} {name:48s} {value:14,.4g} {unit}  " + " ".join(f"{k}={v}" for k, v in extra.items()),
            flush=True,
        )
        self.flush()
        return row

    def note(self, text: str) -> None:
        print(f"[bench] note: {text}", flush=True)
        self.notes.append(text)
        self.flush()

    def get(self, part: str, name: str) -> dict | None:
        return next((r for r in self.rows if r["part"] == part and r["name"] == name), None)

    def finalize(self) -> None:
        """Ratios to the sequential baseline and target checks."""
        base = {
            "physics steps/s": self.get("baseline", "sequential physics steps/s"),
            "control steps/s": self.get("baseline", "sequential control steps/s"),
        }
        for r in self.rows:
            if r["part"] == "baseline":
                continue
            size = r.get("image_size")
            if size is None:
                ref = base.get(r["unit"])
            elif r["unit"] == "camera frames/s":
                ref = self.get("baseline", f"sequential camera frames/s@{size}")
            elif r["unit"] == "control steps/s":
                ref = self.get("baseline", f"sequential sim+render control steps/s@{size}")
            else:
                ref = None
            if ref:
                r["ratio_vs_sequential"] = r["value"] / ref["value"]
        add_scaling_efficiency(self.rows)
        self.targets = []
        for key, target in TARGETS.items():
            achieved = self._achieved(key)
            entry = {"target": key, "required": target, "achieved": achieved}
            if achieved is not None:
                entry["met"] = achieved >= target
                entry["fraction_of_target"] = achieved / target
            self.targets.append(entry)
        self.flush()
        self.write_markdown()

    def _achieved(self, key: str) -> float | None:
        def best(pred):
            vals = [r["value"] for r in self.rows if pred(r)]
            return max(vals) if vals else None

        if key == "physics/control_steps_per_s@8192":
            return best(lambda r: r["part"] == "physics" and r["unit"] == "control steps/s" and r.get("worlds") == 8192)
        if key.startswith("render/frames_per_s@"):
            size = int(key.split("@")[1])
            return best(lambda r: r["part"] == "render" and r.get("image_size") == size)
        if key.startswith(("policy/mfu/", "update/mfu/")):
            part, _, name = key.split("/")
            return max(
                (
                    r["mfu"]
                    for r in self.rows
                    if r["part"] == part and r.get("policy") == name and r.get("mfu") is not None
                ),
                default=None,
            )
        if key.startswith("iteration/scaling_efficiency/"):
            policy, devices = key.split("/")[-1].split("@")
            return max(
                (
                    r["scaling_efficiency"]
                    for r in self.rows
                    if r["part"] == "iteration"
                    and r.get("policy") == policy
                    and r.get("devices") == int(devices)
                    and "scaling_efficiency" in r
                ),
                default=None,
            )
        if key.startswith("iteration/"):
            size = int(key.split("@")[1])
            return best(
                lambda r: (
                    r["part"] == "iteration"
                    and r.get("image_size") == size
                    and r.get("policy") == "small"
                    and r.get("devices", 1) == 1
                )
            )
        if key == "sim_render_vs_sequential":
            vals = [
                r["ratio_vs_sequential"] for r in self.rows if r["part"] == "sim_render" and "ratio_vs_sequential" in r
            ]
            return max(vals) if vals else None
        return None

    def flush(self) -> None:
        payload = {
            "meta": self.meta,
            "results": self.rows,
            "notes": self.notes,
            "targets": getattr(self, "targets", []),
        }
        tmp = self.json_path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(payload, indent=1, default=float))
        os.replace(tmp, self.json_path)

    def write_markdown(self) -> None:
        lines = [
            f"# Benchmark: {self.meta['device']}, {self.meta['date']}",
            "",
            f"jax {self.meta['jax']}, Python {self.meta['python']}, {self.meta['host_cpus']} host CPUs.",
            "",
            "| part | figure | value | unit | vs sequential | details |",
            "|---|---|---:|---|---:|---|",
        ]
        for r in self.rows:
            ratio = f"{r['ratio_vs_sequential']:.1f}x" if "ratio_vs_sequential" in r else ""
            details = ", ".join(
                f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}"
                for k, v in r.items()
                if k not in ("part", "name", "value", "unit", "ratio_vs_sequential")
            )
            lines.append(f"| {r['part']} | {r['name']} | {r['value']:,.4g} | {r['unit']} | {ratio} | {details} |")
        if self.targets:
            lines += [
                "",
                "## Targets (issue 5, one H100)",
                "",
                "| target | required | achieved | met |",
                "|---|---:|---:|---|",
            ]
            for t in self.targets:
                ach = "not measured" if t["achieved"] is None else f"{t['achieved']:,.3g}"
                met = "" if t["achieved"] is None else ("yes" if t["met"] else f"no ({t['fraction_of_target']:.0%})")
                lines.append(f"| {t['target']} | {t['required']:,} | {ach} | {met} |")
        if self.notes:
            lines += ["", "## Notes", ""] + [f"- {n}" for n in self.notes]
        self.md_path.write_text("\n".join(lines) + "\n")


def add_scaling_efficiency(rows: list[dict]) -> None:
    """Iteration rows on d devices get scaling_efficiency = per-device rate / the 1-device rate of the
    same policy, resolution and worlds per device."""

    def case(r):
        return r.get("policy"), r.get("image_size"), r.get("worlds_per_device")

    single = {case(r): r["value"] for r in rows if r["part"] == "iteration" and r.get("devices") == 1}
    for r in rows:
        if r["part"] == "iteration" and r.get("devices") and case(r) in single:
            r["scaling_efficiency"] = r["value"] / r["devices"] / single[case(r)]


# --------------------------------------------------------------------------------------------
# Parts


def bench_matmul(res: Results, sizes: Sizes) -> float:
    """Achieved bf16 matmul FLOP/s on this device: the denominator of model FLOPs utilisation."""
    import jax
    import jax.numpy as jnp

    n = sizes.matmul_n
    a = jax.random.normal(jax.random.key(0), (n, n), jnp.bfloat16)
    b = jax.random.normal(jax.random.key(1), (n, n), jnp.bfloat16)
    matmul = jax.jit(lambda x, y: x @ y)
    _, seconds, _ = time_call(matmul, a, b, repeats=10)
    rate = 2 * n**3 / seconds
    res.add("matmul", f"bf16 {n}^3 matmul", rate / 1e12, "TFLOP/s", n=n)
    return rate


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
            substeps = env.unwrapped.n_substeps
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
            config = EnvConfig(impl="warp", render=True, image_size=size)
            env = make_env(config, num_worlds=n)
            state = block(jax.jit(env.reset)(jax.random.split(jax.random.PRNGKey(0), n)))
            inner = env.unwrapped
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


def _peak_memory_gb() -> float | None:
    import jax

    stats = jax.devices()[0].memory_stats() or {}
    peak = stats.get("peak_bytes_in_use")
    return None if peak is None else peak / 2**30


def random_model(pcfg, seed: int = 0):
    """The policy with uniform random weights drawn on device in one jitted call.

    Timing does not depend on the weights' values; this skips the per-initialiser threefry graphs that
    made the 7B random init take minutes."""
    import jax
    import jax.numpy as jnp
    from flax import nnx

    from policies import OpenVLAOFT

    graphdef, abstract = nnx.split(nnx.eval_shape(lambda: OpenVLAOFT(pcfg, rngs=nnx.Rngs(seed))))
    leaves, treedef = jax.tree.flatten(abstract)

    @jax.jit
    def draw():
        keys = jax.random.split(jax.random.key(seed, impl="rbg"), len(leaves))
        return [
            jax.random.uniform(k, x.shape, jnp.float32, -0.02, 0.02).astype(x.dtype)
            if jnp.issubdtype(x.dtype, jnp.floating)
            else jnp.zeros(x.shape, x.dtype)
            for k, x in zip(keys, leaves)
        ]

    return nnx.merge(graphdef, jax.tree.unflatten(treedef, draw()))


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
            images = jnp.zeros((batch, pcfg.num_images, pcfg.input_size, pcfg.input_size, 3), jnp.uint8)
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
                peak_memory_gb=_peak_memory_gb(),
            )
        del state


def _train_config(policy: str, num_worlds: int, image_size: int, stage: str = "ppo", extra=()):
    from train.config import load_config

    overrides = [
        f"env.num_worlds={num_worlds}",
        f"policy.name={policy}",
        f"stage={stage}",
        "env.impl=warp",
        "env.render=true",
        f"env.image_size={image_size}",
        *extra,
    ]
    return load_config("gpu", overrides)


def _synthetic_batch(pcfg, env_cfg, batch: int, candidates: int, stage: str):
    """A training minibatch of the shapes the rollout stores (uint8 images, ids, proprio, actions)."""
    import jax.numpy as jnp

    size = env_cfg.image_size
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

    from mjx_cdpr import tasks
    from policies.flops import forward_flops
    from policies.tokenizer import build_word_tokenizer
    from train import grpo as grpo_lib
    from train import ppo as ppo_lib
    from train.trainer import build_policy
    from train.update import make_optimizer, sgd_epochs

    for name in [p for p in sizes.policies if p != "tiny"] or list(sizes.policies):
        size = 224 if name == "openvla-7b" else 128
        extra = ("policy.overrides.dtype=bfloat16",) if name == "small" else ()
        for stage in ("ppo", "grpo"):
            cfg = _train_config(name, 8, size if sizes.matmul_n > 2048 else sizes.image_sizes[0], stage, extra)
            env_cfg = cfg.env_config()
            instructions = tasks.instruction_set(env_cfg.instructions)
            try:
                # Random weights: the built-in word tokenizer's ids are in every config's vocabulary.
                agent, trainable, frozen, pcfg = build_policy(
                    cfg,
                    env_cfg,
                    instructions,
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
                    peak_memory_gb=_peak_memory_gb(),
                )


def bench_iteration(res: Results, sizes: Sizes, matmul_rate: float | None) -> None:
    """The whole jitted RL iteration (reset, render + policy + env rollout, GAE, PPO epochs), data-parallel
    over each device count with a fixed number of worlds per device (weak scaling)."""
    from train.sharding import make_mesh
    from train.trainer import Trainer

    on_gpu = sizes.matmul_n > 2048
    size = 128 if on_gpu else sizes.image_sizes[0]
    policy = "small" if on_gpu else "tiny"
    for per_device in sizes.iteration_worlds:
        for devices in sizes.device_counts:
            n = per_device * devices
            cfg = _train_config(policy, n, size, "ppo", ("decisions_per_update=8",))
            trainer = Trainer(cfg, mesh=make_mesh(devices))
            t0 = time.perf_counter()
            trainer.step(0)
            compile_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            repeats = 2
            for u in range(1, repeats + 1):
                trainer.step(u)
            seconds = (time.perf_counter() - t0) / repeats
            control = trainer.env_steps_per_update * cfg.env_config().chunk / seconds
            rollout_s = _rollout_seconds(trainer)
            res.add(
                "iteration",
                f"{policy} PPO iteration @{size}px, {n} worlds on {devices} device(s)",
                control,
                "control steps/s",
                policy=policy,
                image_size=size,
                worlds=n,
                devices=devices,
                worlds_per_device=per_device,
                control_steps_per_s_per_device=control / devices,
                compile_s=compile_s,
                seconds_per_update=seconds,
                rollout_seconds=rollout_s,
                update_seconds=seconds - rollout_s,
                rollout_share=rollout_s / seconds,
                peak_memory_gb=_peak_memory_gb(),
            )
            del trainer


def _rollout_seconds(trainer) -> float:
    """Seconds of the iteration's rollout alone (reset, render + policy + env), for the stage split."""
    import jax

    @jax.jit
    def run(params, key):
        transitions, last_value = trainer.ppo_rollout(params, *jax.random.split(key, 3))
        return transitions.reward, last_value

    _, seconds, _ = time_call(run, (trainer.trainable, trainer.frozen), jax.random.PRNGKey(1), repeats=2)
    return seconds


def combine(paths: list[Path], out_dir: Path, tag: str) -> Results:
    """One table (with ratios and targets) from result files written by earlier runs on one device."""
    payloads = [json.loads(p.read_text()) for p in paths]
    devices = {pl["meta"]["device"] for pl in payloads}
    if len(devices) != 1:
        raise SystemExit(f"--combine: files come from different devices {sorted(devices)}")
    res = Results(out_dir, devices.pop(), tag)
    res.meta = dict(payloads[0]["meta"], combined_from=[p.name for p in paths])
    for pl in payloads:
        res.rows += pl["results"]
        res.notes += pl["notes"]
    res.finalize()
    return res


def device_counts() -> tuple[int, ...]:
    """1, 2, 4, ... and all local devices: the default scaling sweep."""
    import jax

    total = jax.device_count()
    return tuple(sorted({2**k for k in range(total.bit_length()) if 2**k <= total} | {total}))


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.combine:
        res = combine(args.combine, args.out, args.tag)
        print(f"[bench] wrote {res.json_path} and {res.md_path}")
        return 0
    import jax

    from mjx_cdpr.rendering import quiet_warp

    quiet_warp()
    on_gpu = jax.devices()[0].platform == "gpu"
    sizes = default_sizes(on_gpu)
    overrides = {
        "worlds": args.worlds,
        "render_worlds": args.render_worlds,
        "image_sizes": args.image_sizes,
        "policies": args.policies,
        "batch_sizes": args.batch_sizes,
        "decisions": args.decisions[0] if args.decisions else None,
    }
    overrides.update(iteration_worlds=args.iteration_worlds, device_counts=args.devices or device_counts())
    if max(overrides["device_counts"]) > jax.device_count():
        raise SystemExit(f"--devices {args.devices}: this process sees {jax.device_count()} device(s)")
    sizes = dataclasses.replace(sizes, **{k: v for k, v in overrides.items() if v is not None})
    res = Results(args.out, device_name(), args.tag)
    print(f"[bench] {res.meta['device']}: parts {','.join(args.parts)}; writing {res.json_path}", flush=True)
    matmul_rate = None
    failed: list[str] = []
    for part in args.parts:
        t0 = time.perf_counter()
        try:
            if part == "matmul":
                matmul_rate = bench_matmul(res, sizes)
            elif part == "baseline":
                bench_baseline(res, sizes, render=not args.no_baseline_render)
            elif part == "physics":
                bench_physics(res, sizes, args.impls)
            elif part == "render":
                bench_render(res, sizes)
            elif part == "policy":
                bench_policy(res, sizes, matmul_rate)
            elif part == "update":
                bench_update(res, sizes, matmul_rate)
            elif part == "iteration":
                bench_iteration(res, sizes, matmul_rate)
        except Exception as err:  # keep the other parts' figures; say what broke
            res.note(f"part {part} failed: {type(err).__name__}: {str(err)[:400]}")
            failed.append(part)
        print(f"[bench] part {part} took {time.perf_counter() - t0:.1f} s", flush=True)
    res.finalize()
    print(f"[bench] wrote {res.json_path} and {res.md_path}")
    if failed:
        print(f"[bench] parts that failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
