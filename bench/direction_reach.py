"""How far a run's policy goes on one direction, decision by decision, and what its auxiliary head tells it.

    python bench/direction_reach.py RUN [--instruction "move right"] [--checkpoint best] [--out DIR]

The run's selected checkpoint on the test protocol's episodes of that direction (the validator's keys and the run's
eval.test_directions: the same scenes as its test table), deterministic actions. Before each decision the tool's
displacement along the axis, the auxiliary head's predicted offset along it (what the action head reads with
policy.overrides.aux_to_action) and the offset of the goal point are recorded. A memoryless policy cannot see where
its episode started: a head regressing the goal point's offset learns its mean over starts and predicts "nearly
there" wherever far goals are rare (ppo.aux_direction_axis_m labels the axis instead). Writes
<out>/direction_reach_<instruction>.json (per episode: start, displacement, predicted and true offsets per decision;
the failures first) and prints the failures and the medians by start position.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np


def reach(cfg, agent, params, instruction: str, batch: int = 64) -> dict:
    """{axis (2,), start (E, 3), displacement (E, T + 1), predicted (E, T), goal_offset (E, T), success (E,)} along the
    axis of `instruction` (one of tasks.DIRECTIONS) on its test episodes (T decisions; displacement before each
    decision and after the last; success: first passage at any sub-action, the test table's)."""
    from mjx_cdpr import tasks
    from mjx_cdpr.batched import BatchedEnv
    from train.algos.ppo import AUX_SCALE
    from train.eval.validator import Validator, learned_policy

    env_cfg = cfg.env.replace(instructions="all")
    validator = Validator(env_cfg, learned_policy(agent), batch)
    ids, keys = validator._protocol("test", cfg.eval.test_directions, 0, cfg.eval.seed)
    mine = np.flatnonzero(np.asarray(ids) == validator.instructions.index(instruction))
    ids, keys = ids[mine], keys[mine]
    env = BatchedEnv(env_cfg, batch, "test")
    stream = jnp.int32(env_cfg.stream_of("test"))
    axis = jnp.asarray(tasks.direction_axis(jnp.asarray(ids[0])))

    @jax.jit
    def run(params, keys, instructions):
        state = env.reset_with(keys, instructions, stream=stream)
        start = state.info["privileged"]["start_pos"]

        def along(offset):
            return offset[:, :2] @ axis

        def step(state, _):
            out = agent.forward(params, state.obs)
            tool = state.info["privileged"]["tool_pos"]
            predicted = along(out.aux[:, :2] * AUX_SCALE) if out.aux is not None else jnp.full(tool.shape[0], jnp.nan)
            goal = along(state.obs["critic"][:, :2])
            state = env.observe(env.advance(state, agent.deterministic_fn(out.mean)))
            return state, (along(tool - start), predicted, goal, state.info["success"])

        state, (moved, predicted, goal, success) = jax.lax.scan(step, state, None, length=env.episode_length)
        final = along(state.info["privileged"]["tool_pos"] - start)
        return start, jnp.concatenate([moved, final[None]]).T, predicted.T, goal.T, success.max(axis=0)

    parts = []
    for begin in range(0, ids.size, batch):
        idx = np.arange(begin, begin + batch) % ids.size
        parts.append(
            [np.asarray(x)[: min(batch, ids.size - begin)] for x in run(params, keys[idx], jnp.asarray(ids[idx]))]
        )
    start, displacement, predicted, goal, success = (np.concatenate(p) for p in zip(*parts))
    return {
        "axis": np.asarray(axis),
        "scene": mine,
        "start": start,
        "displacement": displacement,
        "predicted": predicted,
        "goal_offset": goal,
        "success": success > 0,
    }


def _m(x) -> list:
    return np.round(np.asarray(x, np.float64), 3).tolist()


def summary(result: dict, axis_xy: np.ndarray) -> dict:
    """The failures (per decision) and, by the start's position along the axis, the medians per decision."""
    start_along = result["start"][:, :2] @ axis_xy
    bins = np.quantile(start_along, [0, 0.25, 0.5, 0.75, 1.0])
    quarter = np.clip(np.searchsorted(bins, start_along, side="right") - 1, 0, 3)
    rows = []
    for q in range(4):
        m = quarter == q
        rows.append(
            {
                "start_along_m": [round(float(bins[q]), 3), round(float(bins[q + 1]), 3)],
                "episodes": int(m.sum()),
                "success": int(result["success"][m].sum()),
                "displacement_m": _m(np.median(result["displacement"][m], axis=0)),
                "predicted_m": _m(np.median(result["predicted"][m], axis=0)),
                "goal_offset_m": _m(np.median(result["goal_offset"][m], axis=0)),
            }
        )
    order = np.argsort(result["displacement"].max(axis=1))
    failures = [
        {
            "scene": int(result["scene"][e]),
            "start_along_m": round(float(start_along[e]), 3),
            "displacement_m": _m(result["displacement"][e]),
            "predicted_m": _m(result["predicted"][e]),
            "goal_offset_m": _m(result["goal_offset"][e]),
        }
        for e in order
        if not result["success"][e]
    ]
    return {
        "episodes": int(result["success"].size),
        "success": int(result["success"].sum()),
        "by_start": rows,
        "failures": failures,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python bench/direction_reach.py", description=__doc__)
    p.add_argument("run", type=pathlib.Path)
    p.add_argument("--instruction", default="move right")
    p.add_argument("--checkpoint", default="best")
    p.add_argument("--out", type=pathlib.Path, default=None)
    args = p.parse_args(argv)
    from mjx_cdpr import tasks
    from train.run.checkpoint import checkpoint_label
    from train.run.trainer import restore_run

    if args.instruction not in tasks.DIRECTIONS:  # before the run is loaded
        p.error(f"--instruction {args.instruction!r} must be one of {list(tasks.DIRECTIONS)}")
    cfg, agent, params, meta = restore_run(args.run, args.checkpoint)
    result = reach(cfg, agent, params, args.instruction)
    report = dict(
        summary(result, result["axis"]),
        run=str(args.run),
        checkpoint=checkpoint_label(meta),
        instruction=args.instruction,
    )
    out = args.out or args.run / "eval"
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"direction_reach_{args.instruction.replace(' ', '_')}.json"
    path.write_text(json.dumps(report, indent=1) + "\n")
    print(f"{args.instruction}: {report['success']}/{report['episodes']} reach {cfg.env.direction_success_distance} m")
    for row in report["by_start"]:
        print(
            f"  start {row['start_along_m']} m: {row['success']}/{row['episodes']}; per decision, median "
            f"displacement {row['displacement_m']}, predicted offset {row['predicted_m']}, goal {row['goal_offset_m']}"
        )
    for f in report["failures"]:
        print(
            f"  failed, scene {f['scene']}: start {f['start_along_m']} m, displacement {f['displacement_m']}, "
            f"predicted {f['predicted_m']}"
        )
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
