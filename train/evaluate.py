"""mjx-cdpr-eval: the paper's protocol on held-out scenes, deterministic actions.

    mjx-cdpr-eval --run runs/gpu_ppo [--checkpoint best|latest|STEP] [--split test|val]
                  [--policy learned|oracle|random|stay] [--actions deterministic|sampled]
                  [--no-baselines] [--directions 100] [--per-object 50]
                  [--videos 2] [--out DIR] [dotted.overrides ...]
    mjx-cdpr-eval --table runs/gpu_ppo runs/gpu_grpo [--out DIR]     # the paper's Table 1 from two runs
    mjx-cdpr-eval --run runs/gpu_grpo --video "move to apple" [--scenes 2]

A run's evaluation writes <out>/<split>.md and <split>.json (per instruction: first-passage success
with its 95% Wilson interval, success at 0.02 m, success at the end of the episode, closest approach,
final distance, pushing of other objects, and the object the tool ended nearest; beside them the
stay-put and random policies on the same scenes), the learning curve,
videos/<instruction>_<k>.mp4 (overview | wrist), and with --figure the paper's Figure 1 (figure1.png).
`--table` reads each run's eval/test.json (the test table its training run wrote) and writes
table1.md / table1.json. Checkpoints are chosen on validation scenes; the test split is for the final
tables only.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import jax
import jax.numpy as jnp

from train import report as report_lib
from train.validator import BASELINES, SCRIPTED, Validator, learned_policy, policy_report, scripted_policy


def one_world_policy(agent, params, use_pixels: bool = True):
    """The learned policy's deterministic chunk for one world's obs, as mjx_cdpr.video calls it.
    `use_pixels=False` (a run trained without rendering): the policy gets the blank images it trained on."""
    act = jax.jit(lambda p, obs: agent.act_deterministic(p, obs))

    def policy(obs, key):
        del key
        seen = {k: jnp.asarray(v)[None] for k, v in obs.items() if use_pixels or not k.startswith("pixels/")}
        return act(params, seen)[0]

    return policy


def write_videos(out_dir, env_cfg, instructions, agent, params, count: int, seed: int, split: str = "test"):
    """`count` held-out episodes per instruction, both views side by side (mjx_cdpr.video)."""
    from mjx_cdpr import video

    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    policy = one_world_policy(agent, params, use_pixels=env_cfg.render)
    all_cfg = env_cfg.replace(instructions="all")
    written = []
    for name in instructions:
        i = all_cfg_index(all_cfg, name)
        for k in range(count):
            slug = name.replace(" ", "_").replace("<", "").replace(">", "")
            path = out_dir / f"{slug}_{k}.mp4"
            key = jax.random.fold_in(jax.random.PRNGKey(seed + 1), i * 1000 + k)
            video.render_rollout(path, all_cfg, key, policy=policy, instruction=i, split=split)
            written.append(str(path))
    return written


def all_cfg_index(env_cfg, name: str) -> int:
    from mjx_cdpr import tasks

    return tasks.instruction_id(name, tasks.instruction_set(env_cfg.instructions))


def evaluate_run(
    cfg,
    trainable_flat,
    out_dir,
    *,
    policy_kind="learned",
    split="test",
    directions=100,
    per_object=50,
    videos=0,
    batch_size=800,
    seed=None,
    metrics_path=None,
    checkpoint=None,
    base_env_factory=None,
    figure=False,
    sample=False,
    baselines=True,
):
    """The validator for a run config and its flat trainable params (or a scripted policy); returns the
    report it writes to <out_dir>/<split>.json and .md."""
    from train.checkpoint import unflat_params
    from train.trainer import build_policy

    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    env_cfg = cfg.env_config().replace(instructions="all")
    episodes_total = 4 * directions + 8 * per_object
    batch_size = max(1, min(batch_size, episodes_total))
    agent = params = None
    if policy_kind == "learned":
        agent, trainable, frozen, pcfg = build_policy(cfg, env_cfg, value_head=cfg.stage == "ppo")
        params = (unflat_params(trainable, trainable_flat), frozen)
        policy = learned_policy(agent, sample=sample)
        observation, paper = report_lib.observation_of(env_cfg, pcfg)
    elif policy_kind in SCRIPTED:
        params = jnp.float32(SCRIPTED[policy_kind])
        policy = scripted_policy(env_cfg.chunk)
        seen = {"oracle": "privileged state", "random": "nothing", "stay": "nothing"}[policy_kind]
        observation, paper = f"{seen} (scripted {policy_kind} policy)", False
    else:
        raise ValueError(f"--policy {policy_kind!r} must be one of learned, {', '.join(SCRIPTED)}")
    validator = Validator(env_cfg, policy, batch_size, base_env_factory)
    seed = cfg.eval.seed if seed is None else seed
    actions = "sampled" if sample else "deterministic"
    meta = {
        "label": f"{cfg.stage.upper()} {cfg.policy.name} ({policy_kind}{', sampled actions' if sample else ''})",
        "run": str(pathlib.Path(cfg.out_dir)),
        "policy": policy_kind,
        "actions": actions if policy_kind == "learned" else "scripted",
        "stage": cfg.stage,
        "split": split,
        "seed": seed,
        "checkpoint": checkpoint,
        "observation": observation,
        "trained_with": report_lib.training_help(cfg) if policy_kind == "learned" else None,
        "paper_setting": paper,
    }
    report = policy_report(
        validator,
        params,
        split,
        meta,
        directions=directions,
        per_object=per_object,
        seed=seed,
        baselines=baselines and policy_kind not in BASELINES,
        base_env_factory=base_env_factory,
        progress=True,
        scripted=policy_kind in SCRIPTED,
    )
    if metrics_path is not None:
        png = out_dir / "learning_curve.png"
        report["learning_curve"] = str(png) if report_lib.plot_learning_curve(metrics_path, png) else None
    if figure and agent is not None:
        from train.figure import object_figure

        policy_fn = one_world_policy(agent, params, use_pixels=env_cfg.render)
        report["figure1"] = object_figure(out_dir / "figure1.png", env_cfg, policy_fn, seed)
    if videos > 0 and agent is not None:
        report["videos"] = write_videos(
            out_dir / "videos", env_cfg, validator.instructions, agent, params, videos, seed, split
        )
    report_lib.write_report(out_dir, split, report)
    return report


def write_table1(ppo_run, grpo_run, out_dir) -> dict:
    """The paper's Table 1 from the test reports of a PPO run and a PPO->GRPO run."""
    from policies.weights import read_json

    reports = []
    for run in (ppo_run, grpo_run):
        if run is None:
            reports.append(None)
            continue
        path = pathlib.Path(run) / "eval" / "test.json"
        if not path.exists():
            raise FileNotFoundError(
                f"--table {run}: no eval/test.json (its training run writes it; or run `mjx-cdpr-eval --run {run}`)"
            )
        reports.append(read_json(path))
    table = report_lib.table1(*reports)
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "table1.json").write_text(json.dumps(table, indent=2))
    (out_dir / "table1.md").write_text(report_lib.table1_markdown(table))
    return table


def parse_args(argv):
    from train.cli import OneLineParser

    p = OneLineParser(prog="mjx-cdpr-eval", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", default=None, help="run directory written by mjx-cdpr-train (default: newest in runs/)")
    p.add_argument("--checkpoint", default="best", help="best (selected on validation scenes), latest, or a step")
    p.add_argument("--split", default="test", choices=("test", "val"))
    p.add_argument(
        "--policy",
        default="learned",
        choices=("learned", *SCRIPTED),
        help="learned (the run's checkpoint), or a scripted policy: oracle (privileged), random, stay (zero action)",
    )
    p.add_argument(
        "--actions",
        default="deterministic",
        choices=("deterministic", "sampled"),
        help="the learned policy's actions: its mean (the paper's protocol) or samples from its distribution",
    )
    p.add_argument("--no-baselines", action="store_true", help="skip the stay-put and random policies' columns")
    p.add_argument("--directions", type=int, default=100, help="episodes per directional instruction")
    p.add_argument("--per-object", type=int, default=50, help="episodes per move-to-<object> instruction")
    p.add_argument("--videos", type=int, default=2, help="videos per instruction (Warp renderer)")
    p.add_argument(
        "--video",
        action="append",
        default=None,
        metavar="INSTRUCTION",
        help="only write videos of this instruction (repeatable); see --scenes",
    )
    p.add_argument("--scenes", type=int, default=2, help="with --video: held-out scenes per instruction")
    p.add_argument("--figure", action="store_true", help="the paper's Figure 1: figure1.png, one panel per object")
    p.add_argument("--batch-size", type=int, default=800)
    p.add_argument("--table", nargs="+", metavar="RUN", help="PPO_RUN [PPO_GRPO_RUN]: the paper's Table 1")
    p.add_argument("--out", default=None, help="output folder (default: <run>/eval, or . for --table)")
    p.add_argument("--debug", action="store_true", help="show tracebacks instead of one-line errors")
    p.add_argument("overrides", nargs="*", help="dotted config overrides, e.g. env.image_size=64")
    return p.parse_intermixed_args(argv)


def _output_folder(out: pathlib.Path) -> pathlib.Path:
    from train.errors import cannot_write

    why = cannot_write(out)
    if why:
        raise ValueError(f"--out {out} {why}")
    return out


def run(args) -> int:
    from policies.weights import read_json
    from train.checkpoint import load_params
    from train.cli import enable_compile_cache
    from train.config import TrainConfig, apply_overrides
    from train.errors import path_option
    from train.metrics_log import read_metrics

    out = path_option("--out", args.out)
    if args.table:
        if len(args.table) > 2:
            raise ValueError(f"--table takes PPO_RUN [PPO_GRPO_RUN], got {len(args.table)} runs")
        out = _output_folder(out or pathlib.Path("."))
        write_table1(args.table[0], args.table[1] if len(args.table) > 1 else None, out)
        print((out / "table1.md").read_text())
        print(f"eval outputs: {out / 'table1.md'}, {out / 'table1.json'}")
        return 0
    enable_compile_cache()
    if args.directions < 0 or args.per_object < 0 or args.batch_size < 1 or args.scenes < 1:
        raise ValueError("--directions and --per-object must be >= 0, --batch-size and --scenes >= 1")
    run_dir = pathlib.Path(args.run) if args.run else _newest_run()
    config_file = run_dir / "config.json"
    if not config_file.exists():
        raise FileNotFoundError(f"--run {run_dir}: no config.json (not a mjx-cdpr-train run directory)")
    cfg = TrainConfig.from_dict(apply_overrides(read_json(config_file), args.overrides))
    out = _output_folder(out or run_dir / "eval")
    if (run_dir / "metrics.jsonl").exists():
        read_metrics(run_dir)  # a line that is not a record fails here, not after the evaluation
    flat, label = None, None
    if args.policy == "learned":
        checkpoint = str(args.checkpoint)
        if not (checkpoint in ("best", "latest") or checkpoint.isdigit()):
            raise ValueError(f"--checkpoint {checkpoint!r} is invalid: must be best, latest or a step number")
        if not (run_dir / "checkpoints").is_dir():
            raise FileNotFoundError(
                f"--run {run_dir}: no checkpoints/ (the run saved nothing yet): train it first, "
                "or pass --policy oracle|random|stay to evaluate a scripted policy"
            )
        try:
            flat, meta = load_params(run_dir / "checkpoints", prefer=checkpoint)
        except FileNotFoundError as err:
            raise FileNotFoundError(
                f"--run {run_dir} --checkpoint {checkpoint}: {err}; valid: best, latest or a saved step "
                f"({', '.join(_saved_steps(run_dir)) or 'none saved'})"
            ) from None
        # what was loaded, not what was asked for: best falls back to latest when nothing was validated
        loaded = meta.get("selected", checkpoint) if checkpoint in ("best", "latest") else checkpoint
        label = f"{loaded} (update {meta.get('update')})"
    if args.video:
        if args.policy != "learned":
            raise ValueError("--video shows the learned policy (drop --policy)")
        from train.trainer import build_policy

        env_cfg = cfg.env_config().replace(instructions="all")
        for name in args.video:
            all_cfg_index(env_cfg, name)  # unknown instructions fail before the policy is built
        agent, trainable, frozen, _ = build_policy(cfg, env_cfg, value_head=cfg.stage == "ppo")
        from train.checkpoint import unflat_params

        params = (unflat_params(trainable, flat), frozen)
        written = write_videos(out / "videos", env_cfg, args.video, agent, params, args.scenes, cfg.eval.seed)
        print("\n".join(f"video: {p}" for p in written))
        return 0
    report = evaluate_run(
        cfg,
        flat,
        out,
        policy_kind=args.policy,
        split=args.split,
        directions=args.directions,
        per_object=args.per_object,
        videos=args.videos,
        batch_size=args.batch_size,
        metrics_path=run_dir / "metrics.jsonl",
        checkpoint=label,
        figure=args.figure,
        sample=args.actions == "sampled",
        baselines=not args.no_baselines,
    )
    print((out / f"{args.split}.md").read_text())
    mean = report.get("direction_mean")
    objects = report.get("move_to_object", {}).get("rate")
    print(
        f"[mjx-cdpr-eval] {args.split} scenes: direction mean {mean:.1f}%"
        + (f", move to <object> {objects:.1f}%" if objects is not None else "")
        + f"; outputs: {out}"
    )
    return 0


def main(argv=None):
    from train.errors import run_cli

    args = parse_args(sys.argv[1:] if argv is None else argv)
    return run_cli(run, args, (OSError, ValueError, KeyError))


def _saved_steps(run_dir) -> list[str]:
    """The step folders under a run's checkpoints/latest and best (finished saves only)."""
    steps = {p.name for kind in ("latest", "best") for p in (pathlib.Path(run_dir) / "checkpoints" / kind).glob("*")}
    return sorted((s for s in steps if s.isdigit()), key=int)


def _newest_run():
    runs = sorted(pathlib.Path("runs").glob("*/config.json"), key=lambda p: p.stat().st_mtime)
    if not runs:
        raise FileNotFoundError("no runs found under runs/: pass --run <run dir>")
    return runs[-1].parent


if __name__ == "__main__":
    sys.exit(main())
