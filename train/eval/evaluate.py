"""Evaluation of one policy on held-out scenes, written as a report: the one writer that the final test of a
training run and mjx-cdpr-eval both call; and what mjx-cdpr-eval adds: a run's policy or a scripted one, videos,
the paper's Figure 1, the paper's Table 1 from two runs' test reports.

    write_evaluation(out_dir, split, validator, params, meta, *, directions, per_object, seed, ...) -> report
    evaluate_run(cfg, learned, out_dir, *, policy_kind="learned", ...) -> report
    write_videos(out_dir, env_cfg, instructions, agent, params, count, seed, split="test") -> [mp4 paths]
    write_table1(ppo_run, grpo_run, out_dir) -> Table 1
    one_world_policy(agent, params, use_pixels=True)      the learned policy as mjx_cdpr.video calls it

A report is <out_dir>/<split>.md and <split>.json (per instruction: first-passage success with its 95% Wilson
interval, success at 0.02 m, success at the end of the episode, closest approach, final distance, pushing of other
objects, and the object the tool ended nearest; beside them the stay-put and random policies on the same scenes and,
when move-to-<object> episodes are evaluated, the swapped-instruction control: the same policy on the same scenes
told another object present, how often it reached the told object and how often the scene's true target) and the
run's learning curve (learning_curve.png).
"""

from __future__ import annotations

import json
import pathlib

import jax
import jax.numpy as jnp

from mjx_cdpr import tasks
from train.eval import report as report_lib
from train.eval.paired import write_episodes
from train.eval.validator import (
    BASELINES,
    SCRIPTED,
    Validator,
    baseline_reports,
    baseline_scenes,
    evaluation_summary,
    learned_policy,
    protocol_instructions,
    scripted_policy,
    swap_control_report,
)


def write_evaluation(
    out_dir,
    split: str,
    validator: Validator,
    params,
    meta: dict,
    *,
    directions: int,
    per_object: int,
    seed: int,
    baselines: bool = True,
    base_env_factory=None,
    progress: bool = False,
    scripted: bool = False,
    records=None,
    extra: dict | None = None,
    baselines_from: dict | None = None,
) -> dict:
    """The report of one policy on `split` (report.run_report): its episodes' summary, `meta`, unless
    baselines=False the stay-put and random policies on the same scenes and, when there are move-to-<object>
    episodes (per_object > 0), the swapped-instruction control (validator.swap_control_report: the policy told
    another object present in the same scenes), the learning curve of `records` (a run's metrics, when given) and
    `extra` (figure, videos) -> <out_dir>/<split>.json and .md, the policy's per-episode outcomes ->
    <out_dir>/<split>_episodes.csv (train.eval.paired); returns the report. `scripted`: `validator` runs
    scripted_policy, so the baselines reuse its compiled runner. `baselines_from`: an earlier report whose
    baselines ran on the same scenes (the same baseline_scenes) gives them instead of a second run (the outcomes
    of a scripted policy depend on nothing else); the report names its run. A base env without relabel (a test
    stand-in) gets no control."""
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    protocol = dict(directions=directions, per_object=per_object, seed=seed)
    episodes = validator.run(params, split, progress=progress, **protocol)
    base = None
    scenes = baseline_scenes(validator.env.config, split, **protocol) if baselines else None
    taken = baselines_from if scenes is not None and _same_baseline_scenes(baselines_from, scenes) else None
    if taken is not None:
        base = taken["baselines"]
    elif baselines:
        base = baseline_reports(
            validator.env.config,
            split,
            batch_size=validator.batch_size,
            base_env_factory=base_env_factory,
            progress=progress,
            scripted=validator if scripted else None,
            **protocol,
        )
    swap = None
    has_objects = per_object > 0 and any(name not in tasks.DIRECTIONS for name in validator.instructions)
    if baselines and has_objects and hasattr(validator.env.base, "relabel"):
        swap = swap_control_report(validator, params, split, progress=progress, **protocol)
    write_episodes(out_dir / f"{split}_episodes.csv", episodes, validator.instructions)
    report = report_lib.run_report(evaluation_summary(episodes, validator.instructions), meta, base, swap)
    if scenes is not None:
        report.update(baseline_scenes=scenes, baselines_from=None if taken is None else taken.get("run"))
    if records is not None:
        png = out_dir / "learning_curve.png"
        report["learning_curve"] = str(png) if report_lib.plot_learning_curve(records, png) else None
    report.update(extra or {})
    report_lib.write_report(out_dir, split, report)
    return report


def _same_baseline_scenes(report: dict | None, scenes: dict) -> bool:
    return bool(report) and bool(report.get("baselines")) and report.get("baseline_scenes") == scenes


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
        i = tasks.instruction_id(name, tasks.instruction_set(all_cfg.instructions))
        for k in range(count):
            slug = name.replace(" ", "_").replace("<", "").replace(">", "")
            path = out_dir / f"{slug}_{k}.mp4"
            key = jax.random.fold_in(jax.random.PRNGKey(seed + 1), i * 1000 + k)
            video.render_rollout(path, all_cfg, key, policy=policy, instruction=i, split=split)
            written.append(str(path))
    return written


def evaluate_run(
    cfg,
    learned,
    out_dir,
    *,
    policy_kind="learned",
    split="test",
    directions=100,
    per_object=50,
    videos=0,
    batch_size=800,
    seed=None,
    records=None,
    checkpoint=None,
    base_env_factory=None,
    figure=False,
    sample=False,
    baselines=True,
):
    """A run's policy on its held-out scenes of all twelve instructions: `learned` = (agent, params, policy config)
    of its checkpoint (trainer.restore_policy) for policy_kind "learned", else a scripted policy (SCRIPTED);
    `records`: the run's metrics, for the learning curve. Returns the report write_evaluation writes."""
    env_cfg = cfg.env.replace(instructions="all")
    episodes = protocol_instructions(tasks.instruction_set(env_cfg.instructions), directions, per_object).size
    batch_size = max(1, min(batch_size, episodes))
    agent = pcfg = None
    if policy_kind == "learned":
        agent, params, pcfg = learned
        policy = learned_policy(agent, sample=sample)
    elif policy_kind in SCRIPTED:
        params = jnp.float32(SCRIPTED[policy_kind])
        policy = scripted_policy(env_cfg.chunk)
    else:
        raise ValueError(f"--policy {policy_kind!r} must be one of learned, {', '.join(SCRIPTED)}")
    validator = Validator(env_cfg, policy, batch_size, base_env_factory)
    seed = cfg.eval.seed if seed is None else seed
    meta = report_lib.evaluation_meta(
        cfg, env_cfg, pcfg, split=split, seed=seed, checkpoint=checkpoint, policy_kind=policy_kind, sample=sample
    )
    extra = {}
    if figure and agent is not None:
        from train.eval.figure import object_figure

        policy_fn = one_world_policy(agent, params, use_pixels=env_cfg.render)
        extra["figure1"] = object_figure(pathlib.Path(out_dir) / "figure1.png", env_cfg, policy_fn, seed)
    if videos > 0 and agent is not None:
        extra["videos"] = write_videos(
            pathlib.Path(out_dir) / "videos", env_cfg, validator.instructions, agent, params, videos, seed, split
        )
    return write_evaluation(
        out_dir,
        split,
        validator,
        params,
        meta,
        directions=directions,
        per_object=per_object,
        seed=seed,
        baselines=baselines and policy_kind not in BASELINES,
        base_env_factory=base_env_factory,
        progress=True,
        scripted=policy_kind in SCRIPTED,
        records=records,
        extra=extra,
    )


def _check_table_runs(runs, reports) -> None:
    """Refuses (one line) a Table 1 whose PPO column is not a PPO run's test table or whose PPO->GRPO column is
    not a GRPO run's (the two given the other way round, too), or one run given twice (its report's "stage" and
    "run": the training run that wrote it)."""
    given = [(run, report) for run, report in zip(runs, reports) if report is not None]
    if len(given) == 2:
        (a, ra), (b, rb) = given
        same_folder = pathlib.Path(a).resolve() == pathlib.Path(b).resolve()
        if same_folder or (ra.get("run") is not None and ra.get("run") == rb.get("run")):
            raise ValueError(
                f"--table {a} {b}: both are the test table of run {ra.get('run') or a}: give a PPO run, then the "
                "GRPO run started from it"
            )
        if ra.get("stage") == "grpo" and rb.get("stage") == "ppo":
            raise ValueError(f"--table {a} {b}: {a} is a GRPO run and {b} a PPO run: give the PPO run first")
    for (run, report), want in zip(given, ("ppo", "grpo")):
        stage = report.get("stage")
        if stage is not None and stage != want:
            column = "PPO" if want == "ppo" else "PPO->GRPO"
            raise ValueError(
                f"--table {run}: its eval/test.json is of a {stage.upper()} run ({report.get('run')}), not the "
                f"{column} column's: give PPO_RUN [GRPO_RUN]"
            )


def write_table1(ppo_run, grpo_run, out_dir) -> dict:
    """The paper's Table 1 from the test reports of a PPO run and a PPO->GRPO run (_check_table_runs: their stages);
    its markdown says so when their episodes are not the paper's protocol (report.protocol_episodes)."""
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
    _check_table_runs((ppo_run, grpo_run), reports)
    table = report_lib.table1(*reports)
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "table1.json").write_text(json.dumps(table, indent=2))
    (out_dir / "table1.md").write_text(report_lib.table1_markdown(table))
    return table
