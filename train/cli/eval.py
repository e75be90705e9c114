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
A scripted --policy writes into <run>/eval/<policy>/ (the run's own eval/ keeps the learned policy's table);
--out must be a new or empty folder, or one mjx-cdpr-eval wrote. `--table` reads each run's eval/test.json (the
test table its training run wrote) and writes table1.md / table1.json. Checkpoints are chosen on validation
scenes; the test split is for the final tables only.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

from train.cli.common import OneLineParser, at_least, enable_compile_cache, path_option, run_cli
from train.eval.validator import SCRIPTED


def parse_args(argv):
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
    p.add_argument("--directions", type=at_least(0), default=100, help="episodes per directional instruction")
    p.add_argument("--per-object", type=at_least(0), default=50, help="episodes per move-to-<object> instruction")
    p.add_argument("--videos", type=at_least(0), default=2, help="videos per instruction (Warp renderer)")
    p.add_argument(
        "--video",
        action="append",
        default=None,
        metavar="INSTRUCTION",
        help="only write videos of this instruction (repeatable); see --scenes",
    )
    p.add_argument("--scenes", type=at_least(1), default=2, help="with --video: held-out scenes per instruction")
    p.add_argument("--figure", action="store_true", help="the paper's Figure 1: figure1.png, one panel per object")
    p.add_argument("--batch-size", type=at_least(1), default=800)
    p.add_argument("--table", nargs="+", metavar="RUN", help="PPO_RUN [PPO_GRPO_RUN]: the paper's Table 1")
    p.add_argument("--out", default=None, help="output folder (default: <run>/eval, or . for --table)")
    p.add_argument("--debug", action="store_true", help="show tracebacks instead of one-line errors")
    p.add_argument("overrides", nargs="*", help="dotted config overrides, e.g. env.camera_size=64")
    return p.parse_intermixed_args(argv)


# Marks a folder mjx-cdpr-eval writes into: a later evaluation may replace what is in it, nothing else may.
EVAL_MARKER = ".mjx-cdpr-eval"


def default_out(run_dir: pathlib.Path, policy: str) -> pathlib.Path:
    """<run>/eval for the learned policy (its test table, as training writes it); <run>/eval/<policy> for a
    scripted one, so that it never replaces the learned policy's table."""
    return run_dir / "eval" if policy == "learned" else run_dir / "eval" / policy


def _output_folder(out: pathlib.Path, ours=()) -> pathlib.Path:
    """`out` if this evaluation may write into it: a folder it can write, new, empty, marked EVAL_MARKER or one of
    `ours` (a run's eval/ folder, which its training wrote); a non-empty folder of the user's is left untouched."""
    from train.run.rundir import cannot_write

    why = cannot_write(out)
    if why:
        raise ValueError(f"--out {out} {why}")
    mine = (out / EVAL_MARKER).exists() or out.resolve() in {pathlib.Path(p).resolve() for p in ours}
    if out.is_dir() and any(out.iterdir()) and not mine:
        raise ValueError(
            f"--out {out} is a non-empty folder that mjx-cdpr-eval did not write (it is left untouched): "
            "give a new or empty folder"
        )
    return out


def _keep_other_policys_table(out: pathlib.Path, split: str, policy: str) -> None:
    """Refuses to replace <out>/<split>.json of another policy (e.g. the learned one's test table by a scripted
    policy's), naming both."""
    import json

    try:
        held = json.loads((out / f"{split}.json").read_text()).get("policy")
    except (OSError, ValueError, AttributeError):
        return
    if held is not None and held != policy:
        raise ValueError(
            f"--out {out} holds the {held} policy's {split} table ({out / f'{split}.json'}), which a {policy} "
            "policy's would replace (it is left untouched): give another --out"
        )


def _claim(out: pathlib.Path) -> pathlib.Path:
    out.mkdir(parents=True, exist_ok=True)
    (out / EVAL_MARKER).touch()
    return out


def _check_weight_settings(saved, cfg) -> None:
    """An override of a setting the learned policy's weights depend on (train.run.loop.RUN_SETTINGS: their shapes
    or what they mean) is refused naming it; the instruction set is not one (evaluation covers all twelve)."""
    from train.run.loop import RUN_SETTINGS, _run_settings

    before, after = _run_settings(saved), _run_settings(cfg)
    changed = [(k, key) for k, key in RUN_SETTINGS.items() if k != "instructions" and before[k] != after[k]]
    if changed:
        given = ", ".join(f"{key}={after[k]!r}" for k, key in changed)
        trained = ", ".join(f"{key}={before[k]!r}" for k, key in changed)
        raise ValueError(
            f"override {given} is invalid for the learned policy: its weights were trained with {trained} "
            "(drop the override, or evaluate a scripted --policy)"
        )


def run(args) -> int:
    from mjx_cdpr import tasks
    from train.eval.evaluate import evaluate_run, write_table1, write_videos
    from train.run.checkpoint import checkpoint_label, load_selected
    from train.run.metrics import read_metrics
    from train.run.rundir import cannot_write, newest_run, run_config
    from train.run.trainer import restore_policy

    out = path_option("--out", args.out)
    if args.table:
        if len(args.table) > 2:
            raise ValueError(f"--table takes PPO_RUN [PPO_GRPO_RUN], got {len(args.table)} runs")
        runs = [path_option("--table", run) for run in args.table]
        out = out or pathlib.Path(".")
        why = cannot_write(out)
        if why:
            raise ValueError(f"--out {out} {why}")
        write_table1(runs[0], runs[1] if len(runs) > 1 else None, out)
        print((out / "table1.md").read_text())
        print(f"eval outputs: {out / 'table1.md'}, {out / 'table1.json'}")
        return 0
    enable_compile_cache()
    if not args.video and args.directions == 0 and args.per_object == 0:
        raise ValueError("--directions 0 --per-object 0: no episodes to evaluate (give either > 0)")
    run_dir = path_option("--run", args.run) or newest_run()
    cfg = run_config(run_dir, args.overrides)
    if args.policy == "learned":
        _check_weight_settings(run_config(run_dir), cfg)
    out = _output_folder(out or default_out(run_dir, args.policy), ours=[run_dir / "eval"])
    if not args.video:
        _keep_other_policys_table(out, args.split, args.policy)
    # a line that is not a record fails here, not after the evaluation
    records = read_metrics(run_dir) if (run_dir / "metrics.jsonl").exists() else []
    learned, label = None, None
    if args.policy == "learned":
        flat, meta = load_selected(run_dir, str(args.checkpoint))
        label = checkpoint_label(meta)  # what was loaded: best falls back to latest when nothing was validated
        for name in args.video or ():  # unknown instructions fail before the policy is built
            tasks.instruction_id(name)
        learned = restore_policy(cfg, flat)
    if args.video:
        if args.policy != "learned":
            raise ValueError("--video shows the learned policy (drop --policy)")
        agent, params, _ = learned
        env_cfg = cfg.env.replace(instructions="all")
        written = write_videos(_claim(out) / "videos", env_cfg, args.video, agent, params, args.scenes, cfg.eval.seed)
        print("\n".join(f"video: {p}" for p in written))
        return 0
    report = evaluate_run(
        cfg,
        learned,
        _claim(out),
        policy_kind=args.policy,
        split=args.split,
        directions=args.directions,
        per_object=args.per_object,
        videos=args.videos,
        batch_size=args.batch_size,
        records=records,
        checkpoint=label,
        figure=args.figure,
        sample=args.actions == "sampled",
        baselines=not args.no_baselines,
    )
    print((out / f"{args.split}.md").read_text())
    mean = report.get("direction_mean")
    objects = report.get("move_to_object")
    print(
        f"[mjx-cdpr-eval] {args.split} scenes: direction mean {mean:.1f}%"
        + (f", move to <object> {objects['rate']:.1f}%, at the end {objects['final']['rate']:.1f}%" if objects else "")
        + f"; outputs: {out}"
    )
    return 0


def main(argv=None):
    args = parse_args(sys.argv[1:] if argv is None else argv)
    return run_cli(run, args, (OSError, ValueError, KeyError))


if __name__ == "__main__":
    sys.exit(main())
