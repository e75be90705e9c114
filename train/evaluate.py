"""The validator: the paper's protocol on held-out seeds, deterministic actions.

    mjx-cdpr-eval --run runs/cpu [--checkpoint best|latest] [--policy learned|oracle|random]
                  [--directions 100] [--per-object 50] [--videos 2] [--out DIR] [dotted.overrides ...]

Writes <out>/eval.md and eval.json (success per instruction, the four-direction mean,
move-to-object success, with the paper's numbers beside them), videos/<instruction>_<k>.mp4
(overview | wrist) and learning_curve.png from the run's metrics.jsonl.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np

from train.envs import BatchedEnv

DIRECTIONS = ("move left", "move right", "move forward", "move backward")
PAPER = {  # spec cdpr.md section 7 (percent)
    "ppo": {"move left": 17.0, "move right": 43.0, "move forward": 62.0, "move backward": 15.0},
    "ppo->grpo": {
        "move left": 52.0,
        "move right": 52.0,
        "move forward": 62.0,
        "move backward": 48.0,
        "move to <object>": 9.75,
    },
}
SUB_ACTION_STEP = 0.015  # m per full-scale sub-action (spec cdpr.md section 3)


def oracle_actions(state, chunk: int):
    """Scripted policy from privileged state: head straight for the target in XY, gripper untouched."""
    priv = state.info["privileged"]
    delta = priv["target_pos"][:, :2] - priv["ee_pos"][:, :2]
    xy = jnp.clip(delta / (SUB_ACTION_STEP * chunk), -0.9, 0.9)
    action = jnp.concatenate([xy, jnp.zeros((xy.shape[0], 3))], axis=-1)
    return jnp.broadcast_to(action[:, None, :], (xy.shape[0], chunk, 5))


def scripted_policy(chunk: int):
    """params = 1.0: the oracle; 0.0: uniform random actions. One compiled runner serves both."""

    def act(params, state, key):
        noise = jax.random.uniform(key, (state.reward.shape[0], chunk, 5), minval=-1.0, maxval=1.0)
        return jnp.where(params > 0.5, oracle_actions(state, chunk), noise)

    return act


SCRIPTED = {"oracle": 1.0, "random": 0.0}


def learned_policy(agent, use_pixels: bool = True):
    def act(params, state, key):
        del key
        obs = state.obs if use_pixels else {k: v for k, v in state.obs.items() if not k.startswith("pixels/")}
        return agent.act_deterministic(params, obs)

    return act


_RUNNERS: dict = {}


def cached_runner(key, build):
    """One compiled episode runner per (env config, batch, policy kind) in this process."""
    if key not in _RUNNERS:
        _RUNNERS[key] = build()
    return _RUNNERS[key]


def make_episode_runner(env: BatchedEnv, policy):
    """jit(run(params, keys (N, 2), instructions (N,), policy_key)) -> per-world success/return/distance."""

    def run(params, keys, instructions, policy_key):
        state = env.reset_with(keys, instructions)
        zeros = jnp.zeros(keys.shape[0], jnp.float32)

        def step(carry, t):
            state, alive, success, ret = carry
            action = policy(params, state, jax.random.fold_in(policy_key, t))
            state = env.step(state, action)
            success = jnp.maximum(success, alive * state.info["success"])
            ret = ret + alive * state.reward
            return (state, alive * (1.0 - state.done), success, ret), None

        (state, _, success, ret), _ = jax.lax.scan(
            step, (state, zeros + 1.0, zeros, zeros), jnp.arange(env.episode_length)
        )
        return {"success": success, "return": ret, "distance": state.metrics["distance"]}

    return jax.jit(run)


def protocol_instructions(instructions, directions: int, per_object: int) -> np.ndarray:
    """Instruction id per rollout: `directions` per direction, `per_object` per move-to-object."""
    ids = []
    for i, name in enumerate(instructions):
        ids += [i] * (directions if name in DIRECTIONS else per_object)
    return np.asarray(ids, np.int32)


def run_protocol(runner, params, instructions, *, directions: int, per_object: int, batch_size: int, seed: int):
    """Success per instruction over held-out keys; returns {name: {"successes", "episodes", "rate"}}."""
    ids = protocol_instructions(instructions, directions, per_object)
    if ids.size == 0:
        raise ValueError("evaluation has no episodes: directions and per_object are both 0")
    keys = jax.random.split(jax.random.PRNGKey(seed), ids.size)
    successes = np.zeros(ids.size)
    for start in range(0, ids.size, batch_size):
        idx = np.arange(start, start + batch_size) % ids.size  # last batch padded by wrapping around
        out = runner(params, keys[idx], jnp.asarray(ids[idx]), jax.random.fold_in(jax.random.PRNGKey(seed), start))
        n = min(batch_size, ids.size - start)
        successes[start : start + n] = np.asarray(out["success"])[:n]
    table = {}
    for i, name in enumerate(instructions):
        mask = ids == i
        if mask.any():
            table[name] = {
                "successes": int(successes[mask].sum()),
                "episodes": int(mask.sum()),
                "rate": float(100.0 * successes[mask].mean()),
            }
    return table


def summarize(table: dict) -> dict:
    directions = [table[d]["rate"] for d in DIRECTIONS if d in table]
    objects = [v for k, v in table.items() if k not in DIRECTIONS]
    summary = {"direction_mean": float(np.mean(directions)) if directions else None}
    if objects:
        s, n = sum(v["successes"] for v in objects), sum(v["episodes"] for v in objects)
        summary["move_to_object"] = {"successes": s, "episodes": n, "rate": 100.0 * s / n}
    return summary


def markdown_table(table: dict, summary: dict, label: str) -> str:
    lines = [
        f"| Instruction | {label} (%) | successes | paper PPO (%) | paper PPO->GRPO (%) |",
        "|---|---|---|---|---|",
    ]

    def paper(stage, name):
        value = PAPER[stage].get(name)
        return "" if value is None else f"{value:.2f}"

    for name, row in table.items():
        lines.append(
            f"| {name.capitalize()} | {row['rate']:.2f} | {row['successes']}/{row['episodes']} | "
            f"{paper('ppo', name)} | {paper('ppo->grpo', name)} |"
        )
    if summary.get("direction_mean") is not None:
        lines.append(f"| **Four-direction mean** | {summary['direction_mean']:.2f} | | 34.25 | 53.50 |")
    if "move_to_object" in summary:
        m = summary["move_to_object"]
        lines.append(f"| **Move to <object>** | {m['rate']:.2f} | {m['successes']}/{m['episodes']} | | 9.75 |")
    return "\n".join(lines) + "\n"


def plot_learning_curve(metrics_path, png_path) -> bool:
    from train.metrics_log import read_metrics

    path = pathlib.Path(metrics_path)
    if not path.exists():
        return False
    records = read_metrics(path)
    if not records:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for stage in sorted({r.get("stage", "ppo") for r in records}):
        rows = [r for r in records if r.get("stage", "ppo") == stage]
        steps = [r["env_steps"] for r in rows]
        axes[0].plot(steps, [r["success"] for r in rows], label=f"{stage} train success")
        axes[1].plot(steps, [r["episode_return"] for r in rows], label=f"{stage} episode return")
        evals = [r for r in rows if r.get("eval_success") is not None]
        if evals:
            axes[0].plot(
                [r["env_steps"] for r in evals],
                [r["eval_success"] for r in evals],
                "o--",
                label=f"{stage} eval success",
            )
    for ax, title in zip(axes, ("success rate", "episode return")):
        ax.set_xlabel("env decisions")
        ax.set_title(title)
        ax.legend()
    fig.tight_layout()
    fig.savefig(png_path, dpi=100)
    plt.close(fig)
    return True


def write_videos(out_dir, env_cfg, instructions, agent, params, count: int, seed: int, use_pixels: bool):
    """`count` episodes per instruction, rendered with both views (mjx_cdpr.video)."""
    from mjx_cdpr import video

    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    act = jax.jit(lambda p, obs: agent.act_deterministic(p, obs))
    image_keys = [k for k in ("pixels/overview", "pixels/wrist")]

    def policy(obs, key):
        del key
        batch = {k: jnp.asarray(v)[None] for k, v in obs.items() if use_pixels or k not in image_keys}
        return act(params, batch)[0]

    written = []
    cfg = env_cfg.replace(instructions="all" if len(instructions) > len(DIRECTIONS) else env_cfg.instructions)
    for i, name in enumerate(instructions):
        for k in range(count):
            path = out_dir / f"{name.replace(' ', '_').replace('<', '').replace('>', '')}_{k}.mp4"
            video.render_rollout(
                path, cfg, jax.random.fold_in(jax.random.PRNGKey(seed + 1), i * 1000 + k), policy=policy, instruction=i
            )
            written.append(str(path))
    return written


def evaluate_run(
    cfg,
    trainable_flat,
    out_dir,
    *,
    policy_kind="learned",
    directions=100,
    per_object=50,
    videos=0,
    batch_size=64,
    seed=None,
    metrics_path=None,
    label=None,
    base_env_factory=None,
):
    """Full validator for a run config and its flat trainable params; returns the JSON report."""
    from train.checkpoint import unflat_params
    from train.trainer import build_policy

    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    env_cfg = cfg.env_config()
    if per_object > 0:
        env_cfg = env_cfg.replace(instructions="all")
    batch_size = min(batch_size, len(env_cfg_instructions(env_cfg)) * max(directions, per_object))
    env = BatchedEnv(env_cfg, batch_size, base_env_factory=base_env_factory, split="eval")
    agent, params, runner = None, None, None
    if policy_kind == "learned":
        agent, trainable, frozen, _ = build_policy(cfg, env_cfg, env.instructions, value_head=cfg.stage == "ppo")
        params = (unflat_params(trainable, trainable_flat), frozen)
        policy = learned_policy(agent, use_pixels=env_cfg.render)
    elif policy_kind in SCRIPTED:
        params = jnp.float32(SCRIPTED[policy_kind])
        runner = cached_runner(
            ("scripted", env_cfg, batch_size, base_env_factory),
            lambda: make_episode_runner(env, scripted_policy(env_cfg.chunk)),
        )
    else:
        raise ValueError(f"--policy {policy_kind!r} must be one of learned, oracle, random")
    runner = runner or make_episode_runner(env, policy)
    seed = cfg.eval.seed if seed is None else seed
    table = run_protocol(
        runner, params, env.instructions, directions=directions, per_object=per_object, batch_size=batch_size, seed=seed
    )
    summary = summarize(table)
    label = label or f"{cfg.stage.upper()} ({policy_kind})"
    report = {
        "policy": policy_kind,
        "stage": cfg.stage,
        "seed": seed,
        "per_instruction": table,
        **summary,
        "paper": PAPER,
    }
    (out_dir / "eval.json").write_text(json.dumps(report, indent=2))
    (out_dir / "eval.md").write_text(markdown_table(table, summary, label))
    if metrics_path is not None:
        report["learning_curve"] = (
            str(out_dir / "learning_curve.png")
            if plot_learning_curve(metrics_path, out_dir / "learning_curve.png")
            else None
        )
    if videos > 0 and agent is not None:
        report["videos"] = write_videos(
            out_dir / "videos", env_cfg, env.instructions, agent, params, videos, seed, use_pixels=env_cfg.render
        )
    (out_dir / "eval.json").write_text(json.dumps(report, indent=2))
    return report


def env_cfg_instructions(env_cfg):
    from mjx_cdpr.tasks import instruction_set

    return instruction_set(env_cfg.instructions)


def parse_args(argv):
    p = argparse.ArgumentParser(
        prog="mjx-cdpr-eval", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--run", default=None, help="run directory written by mjx-cdpr-train (default: newest in runs/)")
    p.add_argument("--checkpoint", default="best", choices=("best", "latest"))
    p.add_argument("--policy", default="learned", choices=("learned", "oracle", "random"))
    p.add_argument("--directions", type=int, default=100, help="rollouts per directional instruction")
    p.add_argument("--per-object", type=int, default=50, help="rollouts per move-to-<object> instruction")
    p.add_argument("--videos", type=int, default=2, help="videos per instruction (needs the Warp renderer)")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--out", default=None, help="output folder (default: <run>/eval)")
    p.add_argument("overrides", nargs="*", help="dotted config overrides, e.g. env.image_size=64")
    return p.parse_args(argv)


def main(argv=None):
    from train.checkpoint import load_params
    from train.cli import enable_compile_cache
    from train.config import TrainConfig, apply_overrides

    args = parse_args(sys.argv[1:] if argv is None else argv)
    enable_compile_cache()
    if args.directions < 0 or args.per_object < 0 or args.batch_size < 1:
        raise SystemExit("--directions and --per-object must be >= 0 and --batch-size >= 1")
    run = pathlib.Path(args.run) if args.run else _newest_run()
    config_file = run / "config.json"
    if not config_file.exists():
        raise SystemExit(f"--run {run}: no config.json (not a mjx-cdpr-train run directory)")
    cfg = TrainConfig.from_dict(apply_overrides(json.loads(config_file.read_text()), args.overrides))
    flat = None
    if args.policy == "learned":
        try:
            flat, _ = load_params(run / "checkpoints", prefer=args.checkpoint)
        except FileNotFoundError:
            if args.checkpoint == "latest":
                raise
            flat, _ = load_params(run / "checkpoints", prefer="latest")
    out = pathlib.Path(args.out) if args.out else run / "eval"
    evaluate_run(
        cfg,
        flat,
        out,
        policy_kind=args.policy,
        directions=args.directions,
        per_object=args.per_object,
        videos=args.videos,
        batch_size=args.batch_size,
        metrics_path=run / "metrics.jsonl",
    )
    print((out / "eval.md").read_text())
    print(f"eval outputs: {out}")
    return 0  # the console script's exit status


def _newest_run():
    runs = sorted(pathlib.Path("runs").glob("*/config.json"), key=lambda p: p.stat().st_mtime)
    if not runs:
        raise SystemExit("no runs found under runs/: pass --run <run dir>")
    return runs[-1].parent


if __name__ == "__main__":
    main()
