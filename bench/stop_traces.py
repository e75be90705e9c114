"""Why the tool leaves the object: per-sub-action distance traces of a run's test "move to <object>" episodes.

    python bench/stop_traces.py RUN [--per-object 50] [--checkpoint best] [--out DIR]

The run's selected checkpoint on the test protocol's move-to-<object> scenes (the validator's keys and the run's
eval.test_directions: the same scenes as its test table), deterministic actions, the full episode. After every
sub-action the XY distance to the target is recorded (info["subaction_distance"]), and the sub-action's
commanded step (|dx, dy| in action units; the step right after one that ended inside the radius is the policy's
command at the target). An episode that came within the
success radius and ended outside it "left"; where it left from says why:
    in the chunk that entered     overshoot: the chunk planned from outside carried the tool through the radius
    in a later decision           drift: a decision taken at the target moved it away
Writes <out>/stop_traces.json (the counts, per-sub-action medians) and stop_traces.png (traces aligned to the
first entry, decision boundaries marked). Prints the counts.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np


def traces(cfg, agent, params, per_object: int, batch: int = 64):
    """(instruction ids (E,), distances (E, decisions * chunk), step sizes (E, decisions * chunk)) of the test
    protocol's move-to-<object> episodes."""
    from mjx_cdpr import tasks
    from mjx_cdpr.batched import BatchedEnv
    from train.eval.validator import Validator, learned_policy

    env_cfg = cfg.env.replace(instructions="all")
    validator = Validator(env_cfg, learned_policy(agent), batch)
    ids, keys = validator._protocol("test", cfg.eval.test_directions, per_object, cfg.eval.seed)
    objects = np.flatnonzero(np.asarray(tasks.is_object_instruction(ids)))  # the table's own object scenes
    ids, keys = ids[objects], keys[objects]
    env = BatchedEnv(env_cfg, batch, "test")
    stream = jnp.int32(env_cfg.stream_of("test"))

    @jax.jit
    def run(params, keys, instructions):
        state = env.reset_with(keys, instructions, stream=stream)

        def step(state, _):
            action = agent.act_deterministic(params, state.obs)
            state = env.observe(env.advance(state, action))
            return state, (state.info["subaction_distance"], jnp.linalg.norm(action[..., :2], axis=-1))

        _, (distance, size) = jax.lax.scan(step, state, None, length=env.episode_length)
        flat = lambda x: jnp.swapaxes(x, 0, 1).reshape(x.shape[1], -1)  # (T, B, chunk) -> (B, T * chunk)
        return flat(distance), flat(size)

    distances, sizes = [], []
    for start in range(0, ids.size, batch):
        idx = np.arange(start, start + batch) % ids.size
        d, s = run(params, keys[idx], jnp.asarray(ids[idx]))
        n = min(batch, ids.size - start)
        distances.append(np.asarray(d)[:n])
        sizes.append(np.asarray(s)[:n])
    assert np.all(np.asarray(tasks.is_object_instruction(ids)))
    return ids, np.concatenate(distances), np.concatenate(sizes)


def classify(distance: np.ndarray, chunk: int, radius: float) -> dict:
    """Counts of the episodes by how they ended, and for those that left, from where."""
    inside = distance <= radius
    reached = inside.any(axis=1)
    ended_in = inside[:, -1]
    first_in = np.argmax(inside, axis=1)
    left = reached & ~ended_in
    overshoot = drift = 0
    exits_in_entry_chunk = exits_later = 0
    for e in np.flatnonzero(left):
        entry = first_in[e]
        out = entry + np.argmax(~inside[e, entry:])  # first sub-action outside after the entry
        if out // chunk == entry // chunk:
            exits_in_entry_chunk += 1
        else:
            exits_later += 1
        # Where the final departure began: the last sub-action inside, before the tool stayed out for good.
        last_in = np.flatnonzero(inside[e])[-1]
        if last_in // chunk == entry // chunk:
            overshoot += 1
        else:
            drift += 1
    return {
        "episodes": int(len(distance)),
        "never_reached": int(np.sum(~reached)),
        "reached_and_ended_inside": int(np.sum(reached & ended_in)),
        "reached_and_left": int(np.sum(left)),
        "left_for_good_in_the_entry_chunk (overshoot)": overshoot,
        "left_for_good_in_a_later_decision (drift)": drift,
        "first_exit_in_the_entry_chunk": exits_in_entry_chunk,
        "first_exit_in_a_later_decision": exits_later,
    }


def figure(png, distance, sizes, chunk: int, radius: float, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    inside = distance <= radius
    reached = inside.any(axis=1)
    left = reached & ~inside[:, -1]
    steps = np.arange(distance.shape[1]) + 1
    fig, axes = plt.subplots(1, 3, figsize=(17, 4.6))
    ax = axes[0]
    for e in np.flatnonzero(left)[:40]:
        ax.plot(steps, distance[e], color="tab:red", alpha=0.35, lw=1)
    for e in np.flatnonzero(reached & inside[:, -1])[:20]:
        ax.plot(steps, distance[e], color="tab:green", alpha=0.35, lw=1)
    ax.set(xlabel="sub-action", ylabel="XY distance to the target (m)", title="traces: left (red), stayed (green)")
    ax = axes[1]
    for group, colour, name in ((left, "tab:red", "left"), (reached & inside[:, -1], "tab:green", "stayed")):
        if group.any():
            ax.plot(steps, np.median(distance[group], axis=0), color=colour, lw=2, label=f"{name}: median")
            ax.fill_between(steps, *np.percentile(distance[group], [25, 75], axis=0), color=colour, alpha=0.2)
    ax.set(xlabel="sub-action", ylabel="m", title="median and quartiles")
    ax.legend()
    ax = axes[2]
    for group, colour, name in ((left, "tab:red", "left"), (reached & inside[:, -1], "tab:green", "stayed")):
        if group.any():
            ax.plot(steps, np.median(sizes[group], axis=0), color=colour, lw=2, label=name)
    ax.set(xlabel="sub-action", ylabel="|commanded XY step| (action units)", title="the policy's commanded step")
    ax.legend()
    for ax in axes:
        for k in range(chunk, distance.shape[1], chunk):
            ax.axvline(k + 0.5, color="grey", lw=0.6, ls=":")
    for ax in axes[:2]:
        ax.axhline(radius, color="black", lw=0.8, ls="--")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(png, dpi=80)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python bench/stop_traces.py", description=__doc__)
    p.add_argument("run", type=pathlib.Path)
    p.add_argument("--per-object", type=int, default=50)
    p.add_argument("--checkpoint", default="best")
    p.add_argument("--out", type=pathlib.Path, default=None)
    args = p.parse_args(argv)
    from train.run.checkpoint import checkpoint_label
    from train.run.trainer import restore_run

    cfg, agent, params, meta = restore_run(args.run, args.checkpoint)
    ids, distance, sizes = traces(cfg, agent, params, args.per_object)
    radius, chunk = cfg.env.object_success_radius, cfg.env.chunk
    counts = classify(distance, chunk, radius)
    counts.update(run=str(args.run), checkpoint=checkpoint_label(meta), hold=cfg.env.hold, seed=cfg.eval.seed)
    out = args.out or args.run / "eval"
    out.mkdir(parents=True, exist_ok=True)
    inside = distance <= radius
    left = inside.any(axis=1) & ~inside[:, -1]
    # The command while the tool is at the target: a policy that stops commands small steps there.
    at_target = np.roll(inside, 1, axis=1)
    at_target[:, 0] = False  # the sub-action after one that ended inside the radius
    summary = dict(
        counts,
        mean_step_at_the_target=float(sizes[at_target].mean()) if at_target.any() else None,
        mean_step_elsewhere=float(sizes[~at_target].mean()),
        median_distance_left=np.median(distance[left], axis=0).round(4).tolist() if left.any() else None,
        median_step_left=np.median(sizes[left], axis=0).round(4).tolist() if left.any() else None,
    )
    (out / "stop_traces.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps({k: v for k, v in summary.items() if not k.startswith("median_")}, indent=1))
    title = f"{args.run} ({counts['checkpoint']}), {counts['episodes']} test move-to-<object> episodes"
    figure(out / "stop_traces.png", distance, sizes, chunk, radius, title)
    print(f"wrote {out / 'stop_traces.json'}, {out / 'stop_traces.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
