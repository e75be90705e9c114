"""The validator: held-out episodes on the validation or test scene stream, compiled once per policy.

API:
    Validator(env_cfg, policy, batch_size, base_env_factory=None)
        policy(params, state, key) -> actions (N, chunk, ACTION_DIM); see learned_policy / scripted_policy
        (params of a scripted policy: SCRIPTED[name], "oracle", "random" or "stay").
        .run(params, split, directions=100, per_object=50, seed=12345, progress=False) -> Episodes
    Episodes    per-episode numpy arrays (instruction ids, success, ...), one row per episode.
    summarize_episodes(episodes, instructions) -> {instruction: metrics}, the per-instruction table.
    summarize(table)     four-direction mean (and its pooled interval), pooled move-to-<object> rates.
    baseline_reports(env_cfg, split, ...) -> {"stay": ..., "random": ...}: the do-nothing and the random
                         policy on the same scenes (same seed and split), summarised as the learned table is.
    baseline_scenes(env_cfg, split, ...) -> dict: what decides those outcomes (another report on the same scenes
                         takes its baselines over when it matches).
    swap_control_report(validator, params, split, ...) -> dict: the instruction control, the same policy on
                         the same move-to-<object> scenes told another object present in the scene (below).
    Validator.run_swapped(params, split, ...) -> Episodes of that control; summarize_swap(episodes, radius).
    protocol_instructions(instructions, directions, per_object)   instruction id per episode.

Every episode runs the full episode length (env.episode_decisions decisions), so that besides the
paper's first-passage success (the episode would end there in training) the table can say whether the
end-effector was still at the target at the end ("reaches, then drifts away"). Per episode:
    success, success_tight      first passage within the spec's radius (0.05 m) / tight radius (0.02 m)
    final_success, final_tight  the same criteria on the final state
    start_distance              distance to the target at reset (m)
    closest, final_distance     closest approach over all sub-actions, distance at the end (m)
    episode_return              reward summed until the first success or the limit
    pushed                      largest XY displacement of a scene object other than the target (m)
    nearest_object              category id of the present object nearest the tool at the end (-1: none)
Test scenes come only from the test stream; checkpoint selection uses the validation stream.

The swapped-instruction control (issue 28): first-passage success beside stay-put and random does not show that
a policy follows the instruction (a tool that visits the objects nearest-first passes the instructed one often).
So the policy runs on its own move-to-<object> scenes (the same keys, split and seed: each scene is drawn for its
true instruction, as in the protocol) told another object present in that scene instead: the decoy, chosen from
the episode key (decoy_instruction) among the scene's other objects. The relabel (BatchedEnv.relabel) comes
before the first observation the policy sees, so its obs["instruction"] is the decoy's and the reward and success
refer to the told object. A second copy of each episode, told its true instruction, takes the same actions
(physics does not read the instruction; `lockstep_gap` checks that the copies stay together), so reaching the
scene's true target is measured exactly as success is: per sub-action, within the spec's radius. Per episode
(SWAP_FIELDS): valid (the scene has another object; one-object scenes are excluded and counted), told_instruction,
told_success / told_final (first passage / at the end, the told object), true_success / true_final (the scene's
true target), nearest_object, lockstep_gap. A policy that follows the instruction reaches the told object; one
that sweeps reaches both; one that ignores the instruction reaches the true target as often as it did told it.
"""

from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np

from mjx_cdpr import tasks
from mjx_cdpr.actions import POSITION_STEP
from mjx_cdpr.batched import BatchedEnv
from mjx_cdpr.config import ACTION_DIM, OBJECT_NAMES
from mjx_cdpr.instructions import NUM_DIRECTIONS

EPISODE_FIELDS = (
    "success",
    "success_tight",
    "final_success",
    "final_tight",
    "start_distance",
    "closest",
    "final_distance",
    "episode_return",
    "pushed",
    "nearest_object",
)


SWAP_FIELDS = (
    "valid",
    "told_instruction",
    "told_success",
    "told_final",
    "true_success",
    "true_final",
    "nearest_object",
    "lockstep_gap",
)
SWAP_KEY_SALT = 0x5A4D  # folded into an episode's key to choose its decoy (independent of the scene's draws)


@dataclasses.dataclass
class Episodes:
    instruction: np.ndarray  # (E,) int32 ids into the validator's instruction set
    fields: dict  # name -> (E,) array, EPISODE_FIELDS

    def __len__(self):
        return len(self.instruction)


def oracle_actions(state, chunk: int):
    """Scripted policy from privileged state: head straight for the target in XY, gripper untouched."""
    priv = state.info["privileged"]
    delta = priv["target_pos"][:, :2] - priv["tool_pos"][:, :2]
    xy = jnp.clip(delta / (POSITION_STEP * chunk), -0.9, 0.9)
    action = jnp.concatenate([xy, jnp.zeros((xy.shape[0], ACTION_DIM - 2))], axis=-1)
    return jnp.broadcast_to(action[:, None, :], (xy.shape[0], chunk, ACTION_DIM))


SCRIPTED = {"oracle": 1.0, "random": 0.0, "stay": -1.0}
BASELINES = ("stay", "random")  # what every table reads a learned rate against


def scripted_policy(chunk: int):
    """params = SCRIPTED[name]: 1.0 the oracle, 0.0 uniform random actions, -1.0 stay put (zero actions: the
    tool holds its start). One compiled runner serves all three."""

    def act(params, state, key):
        noise = jax.random.uniform(key, (state.reward.shape[0], chunk, ACTION_DIM), minval=-1.0, maxval=1.0)
        moving = jnp.where(params > 0.5, oracle_actions(state, chunk), noise)
        return jnp.where(params < -0.5, jnp.zeros_like(noise), moving)

    return act


def learned_policy(agent, sample: bool = False):
    """The trained policy's actions: deterministic (the squashed mean), or sampled from its distribution."""

    def act(params, state, key):
        if not sample:
            return agent.act_deterministic(params, state.obs)
        keys = jax.random.split(key, state.reward.shape[0])
        return agent.act(params, state.obs, keys)[0]

    return act


def protocol_instructions(instructions, directions: int, per_object: int) -> np.ndarray:
    """Instruction id per episode: `directions` per direction, `per_object` per move-to-<object>."""
    ids = []
    for i, name in enumerate(instructions):
        ids += [i] * (directions if name in tasks.DIRECTIONS else per_object)
    return np.asarray(ids, np.int32)


def _end_metrics(env_cfg, state):
    """Final-state success, nearest object and the largest push of a non-target object."""
    priv = state.info["privileged"]
    instruction = priv["instruction"]
    ok, tight = jax.vmap(lambda i, tool, start, target: tasks.success(i, tool, start, target, env_cfg))(
        instruction, priv["tool_pos"], priv["start_pos"], priv["target_pos"]
    )
    present = priv["object_ids"] >= 0
    gap = jnp.linalg.norm(priv["object_pos"][..., :2] - priv["tool_pos"][:, None, :2], axis=-1)
    gap = jnp.where(present, gap, jnp.inf)
    slot = jnp.argmin(gap, axis=-1)
    nearest = jnp.where(jnp.any(present, axis=-1), jnp.take_along_axis(priv["object_ids"], slot[:, None], 1)[:, 0], -1)
    moved = jnp.linalg.norm(priv["object_pos"][..., :2] - priv["object_start_pos"][..., :2], axis=-1)
    is_target = priv["object_ids"] == tasks.instruction_object(instruction)[:, None]
    pushed = jnp.max(jnp.where(present & ~is_target, moved, 0.0), axis=-1)
    return ok, tight, nearest, pushed


def make_episode_runner(env: BatchedEnv, policy):
    """jit(run(params, keys (N, 2), instructions (N,), stream, policy_key)) -> dict of (N,) episode fields."""
    env_cfg = env.config

    def run(params, keys, instructions, stream, policy_key):
        state = env.reset_with(keys, instructions, stream=stream)
        start_distance = state.metrics["distance"]
        zeros = jnp.zeros(keys.shape[0], jnp.float32)
        start = (state, zeros + 1.0, zeros, zeros, zeros, state.metrics["distance"])

        def step(carry, t):
            state, alive, success, tight, ret, closest = carry
            action = policy(params, state, jax.random.fold_in(policy_key, t))
            state = env.observe(env.advance(state, action))  # no auto-reset: one episode per world
            success = jnp.maximum(success, alive * state.info["success"])
            tight = jnp.maximum(tight, state.metrics["success_tight"])
            ret = ret + alive * state.reward
            closest = jnp.minimum(closest, state.metrics["closest_distance"])
            return (state, alive * (1.0 - state.info["success"]), success, tight, ret, closest), None

        carry, _ = jax.lax.scan(step, start, jnp.arange(env.episode_length))
        state, _, success, tight, ret, closest = carry
        final_ok, final_tight, nearest, pushed = _end_metrics(env_cfg, state)
        return {
            "success": success,
            "success_tight": tight,
            "final_success": final_ok,
            "final_tight": final_tight,
            "start_distance": start_distance,
            "closest": closest,
            "final_distance": state.metrics["distance"],
            "episode_return": ret,
            "pushed": pushed,
            "nearest_object": nearest,
        }

    return jax.jit(run)


def decoy_instruction(key, instruction, object_ids):
    """(decoy instruction id, valid) of one episode: "move to" another object present in the scene (object_ids,
    -1 for empty slots), chosen uniformly from the episode's key; valid=False (and the instruction unchanged) for a
    direction or a scene with no other object."""
    others = (object_ids >= 0) & (object_ids != tasks.instruction_object(instruction))
    valid = tasks.is_object_instruction(instruction) & jnp.any(others)
    slot = jax.random.categorical(jax.random.fold_in(key, SWAP_KEY_SALT), jnp.where(others, 0.0, -jnp.inf))
    decoy = jnp.where(valid, object_ids[slot] + NUM_DIRECTIONS, instruction)
    return decoy.astype(jnp.int32), valid


def make_swap_runner(env: BatchedEnv, policy):
    """jit(run(params, keys (N, 2), instructions (N,), stream, policy_key)) -> dict of (N,) SWAP_FIELDS: the
    swapped-instruction control. The scenes are reset for `instructions` (the protocol's), then told the decoy
    before the policy's first observation; a copy told the true instruction takes the same actions unobserved.
    The policy's state carries info["scene_instruction"] (privileged, for scripted test policies; a learned
    policy reads state.obs only)."""
    env_cfg = env.config

    def run(params, keys, instructions, stream, policy_key):
        true = env.reset_with(keys, instructions, stream=stream)
        decoy, valid = jax.vmap(decoy_instruction)(keys, instructions, true.info["privileged"]["object_ids"])
        told = env.relabel(true, decoy)
        told = told.replace(info=dict(told.info, scene_instruction=true.info["privileged"]["instruction"]))
        zeros = jnp.zeros(keys.shape[0], jnp.float32)

        def step(carry, t):
            told, true, told_success, true_success, gap = carry
            action = policy(params, told, jax.random.fold_in(policy_key, t))
            told = env.observe(env.advance(told, action))
            true = env.advance(true, action)  # never observed: the policy only sees `told`
            tools = told.info["privileged"]["tool_pos"], true.info["privileged"]["tool_pos"]
            tool_gap = jnp.linalg.norm(tools[0] - tools[1], axis=-1)
            told_success = jnp.maximum(told_success, told.info["success"])
            true_success = jnp.maximum(true_success, true.info["success"])
            return (told, true, told_success, true_success, jnp.maximum(gap, tool_gap)), None

        start = (told, true, zeros, zeros, zeros)
        (told, true, told_success, true_success, gap), _ = jax.lax.scan(step, start, jnp.arange(env.episode_length))
        told_final, _, nearest, _ = _end_metrics(env_cfg, told)
        true_final = _end_metrics(env_cfg, true)[0]
        return {
            "valid": valid.astype(jnp.float32),
            "told_instruction": decoy,
            "told_success": told_success,
            "told_final": told_final,
            "true_success": true_success,
            "true_final": true_final,
            "nearest_object": nearest,
            "lockstep_gap": gap,
        }

    return jax.jit(run)


class Validator:
    """One compiled episode runner for a policy; serves the validation and the test stream alike."""

    def __init__(self, env_cfg, policy, batch_size: int, base_env_factory=None):
        self.env = BatchedEnv(env_cfg, batch_size, split="val", base_env_factory=base_env_factory)
        self.batch_size = batch_size
        self.instructions = self.env.instructions
        self._policy = policy
        self._run = make_episode_runner(self.env, policy)
        self._swap_run = None  # the swapped-instruction control's runner, compiled when first asked for

    def run(
        self,
        params,
        split: str,
        *,
        directions: int = 100,
        per_object: int = 50,
        seed: int = 12345,
        progress: bool = False,
    ) -> Episodes:
        """The protocol's episodes on `split` ("val" or "test"): same seed and split, same scenes."""
        ids, keys = self._protocol(split, directions, per_object, seed)
        if ids.size == 0:
            raise ValueError("evaluation has no episodes: directions and per_object are both 0")
        out = self._batches(self._run, params, split, keys, ids, seed, EPISODE_FIELDS, f"eval {split}", progress)
        return Episodes(instruction=ids, fields=out)

    def run_swapped(
        self,
        params,
        split: str,
        *,
        directions: int = 100,
        per_object: int = 50,
        seed: int = 12345,
        progress: bool = False,
    ) -> Episodes:
        """The swapped-instruction control on the protocol's move-to-<object> episodes of `split`: the same keys
        as run() with the same arguments (so the same scenes), each told another object present in its scene
        (make_swap_runner). Episodes.instruction: the scene's true instruction; fields: SWAP_FIELDS. Sampled
        actions draw other noise than run()'s (the policy keys follow the batches)."""
        ids, keys = self._protocol(split, directions, per_object, seed)
        objects = np.flatnonzero(np.asarray(tasks.is_object_instruction(ids)))
        if objects.size == 0:
            raise ValueError("the swapped-instruction control needs move-to-<object> episodes: per_object is 0")
        if self._swap_run is None:
            self._swap_run = make_swap_runner(self.env, self._policy)
        ids, keys = ids[objects], keys[objects]
        out = self._batches(
            self._swap_run, params, split, keys, ids, seed, SWAP_FIELDS, f"eval {split}, told another object", progress
        )
        return Episodes(instruction=ids, fields=out)

    def _protocol(self, split, directions, per_object, seed):
        """The protocol's instruction ids and episode keys on `split` (the same for run() and run_swapped())."""
        if split not in ("val", "test"):
            raise ValueError(f"split={split!r}: the validator runs held-out scenes, 'val' or 'test'")
        ids = protocol_instructions(self.instructions, directions, per_object)
        return ids, jax.random.split(jax.random.PRNGKey(seed), max(ids.size, 1))[: ids.size]

    def _batches(self, runner, params, split, keys, ids, seed, fields, desc, progress) -> dict:
        """`runner` over the episodes (keys, ids) in batches of batch_size -> {field: (E,) numpy}."""
        # One device runs the validator: parameters replicated over a training mesh are copied to it (a
        # program over the mesh's devices would run every episode on each of them).
        params = jax.device_put(params, jax.local_devices()[0])
        stream = jnp.int32(self.env.config.stream_of(split))
        out = {name: np.zeros(ids.size) for name in fields}
        bar = None
        if progress:
            from tqdm import tqdm

            # left in place when done: its closing newline puts what is printed next (the table) on a line of its
            # own, in a log file too (a cleared bar leaves the cursor at the start of its line, and no newline)
            bar = tqdm(total=ids.size, desc=desc, unit="episode", leave=True)
        for start in range(0, ids.size, self.batch_size):
            idx = np.arange(start, start + self.batch_size) % ids.size  # last batch padded by wrapping around
            policy_key = jax.random.fold_in(jax.random.PRNGKey(seed), start)
            result = runner(params, keys[idx], jnp.asarray(ids[idx]), stream, policy_key)
            n = min(self.batch_size, ids.size - start)
            for name in fields:
                out[name][start : start + n] = np.asarray(result[name])[:n]
            if bar is not None:
                bar.update(n)
        if bar is not None:
            bar.close()
        return out


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """95% Wilson score interval of a binomial rate, in [0, 1]."""
    if n <= 0:
        raise ValueError(f"n={n}: an interval needs at least one episode")
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return float(max(0.0, centre - half)), float(min(1.0, centre + half))


def _rate(flags: np.ndarray) -> dict:
    k, n = int(np.sum(flags > 0)), int(flags.size)
    lo, hi = wilson_interval(k, n)
    return {"successes": k, "episodes": n, "rate": 100.0 * k / n, "ci95": [100.0 * lo, 100.0 * hi]}


def summarize_episodes(episodes: Episodes, instructions) -> dict:
    """Per-instruction table: first-passage rate (with its Wilson interval), tight and final-state rates,
    median closest approach / final distance, pushing, and for move-to-<object> the nearest-object counts."""
    table = {}
    f = episodes.fields
    for i, name in enumerate(instructions):
        mask = episodes.instruction == i
        if not mask.any():
            continue
        row = _rate(f["success"][mask])
        row.update(
            tight=_rate(f["success_tight"][mask]),
            final=_rate(f["final_success"][mask]),
            final_tight=_rate(f["final_tight"][mask]),
            closest_median_m=float(np.median(f["closest"][mask])),
            final_distance_median_m=float(np.median(f["final_distance"][mask])),
            pushed_mean_m=float(np.mean(f["pushed"][mask])),
            pushed_over_2cm=int(np.sum(f["pushed"][mask] > 0.02)),
            mean_return=float(np.mean(f["episode_return"][mask])),
        )
        row["start_distance_median_m"] = float(np.median(f["start_distance"][mask]))
        row["net_progress_mean_m"] = float(np.mean(f["start_distance"][mask] - f["final_distance"][mask]))
        if name not in tasks.DIRECTIONS:
            nearest = f["nearest_object"][mask].astype(int)
            row["nearest_object"] = {obj: int(np.sum(nearest == k)) for k, obj in enumerate(OBJECT_NAMES)}
            row["nearest_is_target"] = _rate(nearest == OBJECT_NAMES.index(name.removeprefix(tasks.MOVE_TO)))
        table[name] = row
    return table


def summarize(table: dict) -> dict:
    """Four-direction mean (of the per-direction rates) and the pooled move-to-<object> rate."""
    directions = [table[d]["rate"] for d in tasks.DIRECTIONS if d in table]
    objects = [v for k, v in table.items() if k not in tasks.DIRECTIONS]
    summary = {"direction_mean": float(np.mean(directions)) if directions else None}
    if len(directions) == len(tasks.DIRECTIONS):
        k = sum(table[d]["successes"] for d in tasks.DIRECTIONS)
        n = sum(table[d]["episodes"] for d in tasks.DIRECTIONS)
        summary["direction_pooled_ci95"] = [100.0 * x for x in wilson_interval(k, n)]
    if objects:
        s, n = sum(v["successes"] for v in objects), sum(v["episodes"] for v in objects)
        lo, hi = wilson_interval(s, n)
        summary["move_to_object"] = {"successes": s, "episodes": n, "rate": 100.0 * s / n, "ci95": [100 * lo, 100 * hi]}
        for key in ("tight", "final", "final_tight", "nearest_is_target"):
            ks = sum(v[key]["successes"] for v in objects)
            lo, hi = wilson_interval(ks, n)
            summary["move_to_object"][key] = {
                "successes": ks,
                "episodes": n,
                "rate": 100.0 * ks / n,
                "ci95": [100 * lo, 100 * hi],
            }
    return summary


def family_distances(episodes: Episodes, instructions) -> dict:
    """Per family ("directions", "objects"): median start and final distance (m) and their ratio, and the
    mean net progress (start minus final distance, m), over the episodes of that family."""
    is_object = np.asarray([name not in tasks.DIRECTIONS for name in instructions])[episodes.instruction]
    out = {}
    for family, mask in (("directions", ~is_object), ("objects", is_object)):
        if not mask.any():
            continue
        start = float(np.median(episodes.fields["start_distance"][mask]))
        final = float(np.median(episodes.fields["final_distance"][mask]))
        out[family] = {
            "start_distance_median_m": start,
            "final_distance_median_m": final,
            "final_over_start": final / start if start > 0 else None,
            "net_progress_mean_m": float(
                np.mean(episodes.fields["start_distance"][mask] - episodes.fields["final_distance"][mask])
            ),
        }
    return out


def evaluation_summary(episodes: Episodes, instructions) -> dict:
    """What a table reports of one policy's episodes: the per-instruction table, the pooled summary and the
    per-family distances."""
    table = summarize_episodes(episodes, instructions)
    return {"per_instruction": table, **summarize(table), "families": family_distances(episodes, instructions)}


def baseline_scenes(env_cfg, split: str, *, directions: int, per_object: int, seed: int) -> dict:
    """What decides the baselines' outcomes, as JSON: the unrendered env's settings, the split and the protocol. A
    report keeps it beside its baselines, so that another report on the same scenes can take them over
    (evaluate.write_evaluation's baselines_from) instead of running the two policies again."""
    env = dataclasses.asdict(env_cfg.replace(render=False))
    key = {"env": env, "split": split, "directions": directions, "per_object": per_object, "seed": seed}
    return json.loads(json.dumps(key))


def baseline_reports(
    env_cfg,
    split: str,
    *,
    directions: int,
    per_object: int,
    seed: int,
    batch_size: int,
    base_env_factory=None,
    progress: bool = False,
    scripted: Validator | None = None,
) -> dict:
    """The stay-put and the random policy on the protocol's scenes of `split` (the same scenes as a learned
    policy's run with the same seed), each summarised by evaluation_summary. `scripted`: a Validator of
    scripted_policy to reuse (its compiled runner), else one is built on unrendered scenes: a scripted policy reads
    no image, and the physics (so every outcome) is the same with and without the cameras."""
    unrendered = env_cfg.replace(render=False)
    validator = scripted or Validator(unrendered, scripted_policy(env_cfg.chunk), batch_size, base_env_factory)
    out = {}
    for name in BASELINES:
        episodes = validator.run(
            jnp.float32(SCRIPTED[name]),
            split,
            directions=directions,
            per_object=per_object,
            seed=seed,
            progress=progress,
        )
        out[name] = evaluation_summary(episodes, validator.instructions)
    return out


def summarize_swap(episodes: Episodes) -> dict:
    """The swapped-instruction control's numbers: over the episodes whose scene had another object (`excluded`:
    one-object scenes), how often the policy reached the object it was told (first passage, with its Wilson
    interval, and at the end), how often the scene's true target, both, and how often it ended nearest each. The
    told-object rate reads against the policy's own move-to-<object> rate; a policy that ignores the instruction
    reaches the true target about as often as when it was told it."""
    f = episodes.fields
    valid = f["valid"] > 0
    n = int(valid.sum())
    out = {"episodes": n, "excluded": int(valid.size - n)}
    if n == 0:
        return out
    told_object = f["told_instruction"][valid].astype(int) - NUM_DIRECTIONS
    true_object = episodes.instruction[valid].astype(int) - NUM_DIRECTIONS
    nearest = f["nearest_object"][valid].astype(int)

    def reached(first, final, ends_nearest):
        return {**_rate(f[first][valid]), "final": _rate(f[final][valid]), "nearest": _rate(ends_nearest)}

    out.update(
        told=reached("told_success", "told_final", nearest == told_object),
        true_target=reached("true_success", "true_final", nearest == true_object),
        both=_rate((f["told_success"][valid] > 0) & (f["true_success"][valid] > 0)),
        lockstep_gap_max_m=float(np.max(f["lockstep_gap"])),
    )
    return out


def swap_control_report(
    validator: Validator,
    params,
    split: str,
    *,
    directions: int,
    per_object: int,
    seed: int,
    progress: bool = False,
) -> dict:
    """The instruction control of `validator`'s policy (params): its move-to-<object> episodes of the protocol on
    `split` (the same scenes as validator.run with the same arguments) told another object present in the scene,
    summarised by summarize_swap, with the success radius it was measured at."""
    episodes = validator.run_swapped(
        params, split, directions=directions, per_object=per_object, seed=seed, progress=progress
    )
    return {**summarize_swap(episodes), "radius_m": float(validator.env.config.object_success_radius)}
