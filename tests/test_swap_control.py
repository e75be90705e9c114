"""The swapped-instruction control (train/eval/validator.py, issue 28): the same move-to-<object> scenes told
another object present in the scene. Scripted policies whose answers are known pin that the relabel reaches the
policy (its observation and the task both name the decoy) and that the scene's true target is still measured."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_cdpr import EnvConfig, tasks
from mjx_cdpr.instructions import NUM_DIRECTIONS
from train.eval import report
from train.eval.validator import (
    SCRIPTED,
    Episodes,
    Validator,
    decoy_instruction,
    oracle_actions,
    protocol_instructions,
    summarize_swap,
    swap_control_report,
    wilson_interval,
)

N = 16
# Beside SCRIPTED's oracle (1.0: heads to info target_pos), random (0.0) and stay (-1.0): a policy that reads the
# instruction from its observation as a learned one does, and one that reads the scene's original instruction.
READS_OBS, READS_ORIGINAL = 2.0, 3.0


def _object_position(priv, category):
    """(N, 3) position of object `category` (N,) in each scene (its slot in object_ids)."""
    slot = jnp.argmax(priv["object_ids"] == category[:, None], axis=-1)
    return jnp.take_along_axis(priv["object_pos"], slot[:, None, None], axis=1)[:, 0]


def _towards(state, point, chunk):
    delta = point[:, :2] - state.info["privileged"]["tool_pos"][:, :2]
    xy = jnp.clip(delta / (0.015 * chunk), -0.9, 0.9)
    action = jnp.concatenate([xy, jnp.zeros((xy.shape[0], 3))], axis=-1)
    return jnp.broadcast_to(action[:, None, :], (xy.shape[0], chunk, 5))


def scripted(chunk):
    def act(params, state, key):
        priv = state.info["privileged"]
        noise = jax.random.uniform(key, (state.reward.shape[0], chunk, 5), minval=-1.0, maxval=1.0)
        told = _towards(state, _object_position(priv, tasks.instruction_object(state.obs["instruction"])), chunk)
        original = state.info.get("scene_instruction", priv["instruction"])  # the runner's privileged extra
        remembered = _towards(state, _object_position(priv, tasks.instruction_object(original)), chunk)
        return jnp.select(
            [params == 1.0, params == 0.0, params == -1.0, params == READS_OBS],
            [oracle_actions(state, chunk), noise, jnp.zeros_like(noise), told],
            remembered,
        )

    return act


@pytest.fixture(scope="module")
def env_cfg():
    return EnvConfig(impl="warp", render=False, instructions="all", domain_randomization=False, episode_decisions=4)


@pytest.fixture(scope="module")
def validator(env_cfg):
    return Validator(env_cfg, scripted(env_cfg.chunk), N)


PROTOCOL = dict(directions=1, per_object=2, seed=5)  # 4 direction episodes, then 8 x 2 object episodes


def test_the_relabel_reaches_the_policys_observation_and_the_task(validator):
    """Reset for the true instruction, relabelled to the decoy: the scene is unchanged, and the observation's
    instruction id, its one-hot, the privileged target and the distance are the decoy's."""
    env = validator.env
    ids = protocol_instructions(validator.instructions, 0, 2)
    keys = jax.random.split(jax.random.PRNGKey(1), ids.size)
    true = jax.jit(env.reset_with)(keys, jnp.asarray(ids))
    priv = true.info["privileged"]
    decoy, valid = jax.vmap(decoy_instruction)(keys, jnp.asarray(ids), priv["object_ids"])
    told = jax.jit(env.relabel)(true, decoy)
    assert bool(jnp.all(valid)) and bool(jnp.all(decoy != ids))
    assert bool(jnp.all(jnp.any(priv["object_ids"] == (decoy - NUM_DIRECTIONS)[:, None], axis=-1)))  # present
    np.testing.assert_array_equal(told.obs["instruction"], decoy)
    np.testing.assert_array_equal(jnp.argmax(told.obs["state"][:, -len(validator.instructions) :], -1), decoy)
    np.testing.assert_array_equal(told.info["privileged"]["instruction"], decoy)
    decoy_pos = _object_position(priv, decoy - NUM_DIRECTIONS)
    np.testing.assert_allclose(told.info["privileged"]["target_pos"], decoy_pos, atol=1e-6)
    gap = jnp.linalg.norm(told.info["privileged"]["tool_pos"][:, :2] - decoy_pos[:, :2], axis=-1)
    np.testing.assert_allclose(told.metrics["distance"], gap, atol=1e-5)
    np.testing.assert_allclose(told.info["start_distance"], gap, atol=1e-5)
    np.testing.assert_array_equal(told.pipeline_state.scene.object_pos, true.pipeline_state.scene.object_pos)
    np.testing.assert_array_equal(told.pipeline_state.data.qpos, true.pipeline_state.data.qpos)
    # the decoy is a function of the episode's key: the same on every run
    again, _ = jax.vmap(decoy_instruction)(keys, jnp.asarray(ids), priv["object_ids"])
    np.testing.assert_array_equal(again, decoy)


def test_the_control_runs_on_the_protocols_object_scenes(validator):
    """run_swapped takes the same keys as run(): its start distances to the true target equal the protocol's."""
    episodes = validator.run(jnp.float32(SCRIPTED["stay"]), "val", **PROTOCOL)
    swapped = validator.run_swapped(jnp.float32(SCRIPTED["stay"]), "val", **PROTOCOL)
    objects = episodes.instruction >= NUM_DIRECTIONS
    np.testing.assert_array_equal(swapped.instruction, episodes.instruction[objects])
    assert swapped.fields["valid"].all() and (swapped.fields["told_instruction"] != swapped.instruction).all()
    # staying put reaches neither object (objects start >= min_ee_distance from the tool), and the copies agree
    assert swapped.fields["told_success"].sum() == 0 and swapped.fields["true_success"].sum() == 0
    assert swapped.fields["lockstep_gap"].max() < 1e-4


@pytest.mark.parametrize("policy", [SCRIPTED["oracle"], READS_OBS])
def test_a_policy_that_follows_the_instruction_reaches_the_told_object(validator, policy):
    summary = swap_control_report(validator, jnp.float32(policy), "val", **PROTOCOL)
    assert summary["episodes"] == 16 and summary["excluded"] == 0
    assert summary["told"]["rate"] >= 90.0 and summary["told"]["final"]["rate"] >= 80.0, summary
    assert summary["true_target"]["rate"] <= 30.0 and summary["true_target"]["final"]["rate"] <= 10.0, summary
    assert summary["lockstep_gap_max_m"] < 1e-4, summary  # the unobserved copy took the same path


def test_a_policy_that_reads_the_original_target_reaches_the_true_target(validator):
    """The relabel is effective: a policy that goes where the scene's own instruction says reaches the true
    target, not the told object (the control separates it from one that follows the instruction)."""
    summary = swap_control_report(validator, jnp.float32(READS_ORIGINAL), "val", **PROTOCOL)
    assert summary["true_target"]["rate"] >= 90.0 and summary["true_target"]["final"]["rate"] >= 80.0, summary
    assert summary["told"]["rate"] <= 30.0 and summary["told"]["final"]["rate"] <= 10.0, summary
    assert summary["true_target"]["nearest"]["rate"] >= 80.0, summary


def test_swap_summary_arithmetic_on_fixed_episodes():
    """Ten episodes, two of them one-object scenes (excluded): rates over the eight others, Wilson intervals."""
    apple, cup = 4, 7  # "move to apple", "move to cup"
    fields = {
        "valid": np.array([1, 1, 1, 1, 1, 1, 1, 1, 0, 0]),
        "told_instruction": np.array([cup] * 8 + [apple] * 2),
        "told_success": np.array([1, 1, 1, 1, 1, 0, 0, 0, 1, 1]),
        "told_final": np.array([1, 1, 1, 0, 0, 0, 0, 0, 1, 1]),
        "true_success": np.array([0, 0, 0, 1, 1, 1, 0, 0, 1, 1]),
        "true_final": np.array([0, 0, 0, 0, 0, 1, 0, 0, 1, 1]),
        "nearest_object": np.array([3, 3, 3, 3, 0, 0, -1, 1, 0, 0]),
        "lockstep_gap": np.zeros(10),
    }
    summary = summarize_swap(Episodes(instruction=np.full(10, apple), fields=fields))
    assert summary["episodes"] == 8 and summary["excluded"] == 2
    told, true = summary["told"], summary["true_target"]
    assert (told["successes"], told["episodes"], told["rate"]) == (5, 8, 62.5)
    np.testing.assert_allclose(told["ci95"], [100 * x for x in wilson_interval(5, 8)])
    assert told["final"]["rate"] == 37.5 and told["nearest"]["rate"] == 50.0
    assert (true["successes"], true["rate"], true["final"]["rate"], true["nearest"]["rate"]) == (3, 37.5, 12.5, 25.0)
    np.testing.assert_allclose(true["ci95"], [100 * x for x in wilson_interval(3, 8)])
    assert summary["both"]["successes"] == 2
    none = summarize_swap(Episodes(instruction=np.full(2, apple), fields={k: v[8:] for k, v in fields.items()}))
    assert none == {"episodes": 0, "excluded": 2}


SWAP = {
    "episodes": 400,
    "excluded": 0,
    "told": {"rate": 12.5, "ci95": [9.6, 16.1], "final": {"rate": 5.0}},
    "true_target": {"rate": 60.25, "ci95": [55.4, 64.9], "final": {"rate": 40.0}},
}


def test_the_control_block_in_the_markdown():
    row = {
        "successes": 1,
        "episodes": 2,
        "rate": 50.0,
        "ci95": [9.5, 90.5],
        "tight": {"rate": 0.0},
        "final": {"rate": 0.0},
        "final_tight": {"rate": 0.0},
        "closest_median_m": 0.0,
        "final_distance_median_m": 0.0,
        "pushed_over_2cm": 0,
    }
    evaluation = {"per_instruction": {"move to apple": row}}
    rep = report.run_report(evaluation, {}, None, SWAP)
    with_control = report.run_markdown(rep)
    assert (
        "told another object present in the scene (400 episodes): reached the told object 12.5% [9.6, 16.1], "
        "reached the scene's true target 60.2% [55.4, 64.9]; at the end 5.0%/40.0%" in with_control
    )
    assert "told another object" not in report.run_markdown(report.run_report(evaluation, {}, None))
    empty = report.run_markdown(report.run_report(evaluation, {}, None, {"episodes": 0, "excluded": 3}))
    assert "no scene had a second object (3 excluded)" in empty
    table = report.table1(rep, None)  # Table 1 says it too, per run that has it
    assert table["swap_control"] == {"ppo": SWAP}
    assert "- ppo, instruction control (the same move-to-<object> scenes): told another object" in (
        report.table1_markdown(table)
    )


def test_write_evaluation_runs_the_control_with_objects_and_not_for_directions_only(validator, tmp_path):
    """The evaluation writer: test.md / test.json get the control when the evaluated instructions include
    move-to-<object> and the baselines are on; a directions-only evaluation (per_object=0) does not."""
    import json

    from train.eval.evaluate import write_evaluation

    common = dict(directions=1, seed=5, scripted=True, baselines=True)
    oracle = jnp.float32(SCRIPTED["oracle"])
    rep = write_evaluation(tmp_path / "objects", "test", validator, oracle, {}, per_object=1, **common)
    saved = json.loads((tmp_path / "objects" / "test.json").read_text())
    assert saved["swap_control"]["episodes"] == 8 and saved["swap_control"] == rep["swap_control"]
    md = (tmp_path / "objects" / "test.md").read_text()
    assert "Against baselines on the same scenes" in md and "told another object present in the scene" in md
    rep = write_evaluation(tmp_path / "directions", "test", validator, oracle, {}, per_object=0, **common)
    assert rep["swap_control"] is None
    assert "told another object" not in (tmp_path / "directions" / "test.md").read_text()
    off = dict(common, baselines=False)
    rep = write_evaluation(tmp_path / "off", "test", validator, oracle, {}, per_object=1, **off)
    assert rep["swap_control"] is None and rep["baselines"] is None


def test_a_table_on_the_same_scenes_takes_over_the_baselines_and_no_other(validator, tmp_path, monkeypatch):
    """Bug: a second stage's test table ran the stay-put and random policies again on scenes the first stage's
    table had already run them on (make train: minutes of physics on a CPU), or took them from a table of
    other scenes (another seed): only a matching baseline_scenes may give them, and the report says whose."""
    from train.eval import evaluate

    common = dict(directions=1, per_object=1, scripted=True, baselines=True)
    oracle = jnp.float32(SCRIPTED["oracle"])
    first = evaluate.write_evaluation(tmp_path / "a", "test", validator, oracle, {"run": "runs/a"}, seed=5, **common)
    assert first["baseline_scenes"]["seed"] == 5 and first["baselines_from"] is None

    def no_second_run(*args, **kwargs):
        raise AssertionError("the baselines ran again")

    monkeypatch.setattr(evaluate, "baseline_reports", no_second_run)
    second = evaluate.write_evaluation(
        tmp_path / "b", "test", validator, oracle, {}, seed=5, baselines_from=first, **common
    )
    assert second["baselines"] == first["baselines"] and second["baselines_from"] == "runs/a"
    assert "(their episodes ran for runs/a's table)" in (tmp_path / "b" / "test.md").read_text()

    ran = []
    monkeypatch.setattr(evaluate, "baseline_reports", lambda *a, **k: ran.append(k["seed"]) or first["baselines"])
    other = evaluate.write_evaluation(
        tmp_path / "c", "test", validator, oracle, {}, seed=6, baselines_from=first, **common
    )
    assert ran == [6] and other["baselines_from"] is None


def test_a_second_stage_finds_the_table_of_the_run_it_started_from(tmp_path):
    """Bug: a GRPO stage looked for its --init-from run's test table in one place only; --init-from takes the run,
    its checkpoints folder or a checkpoint, and a run without a table (or a damaged one) gives none, not an error."""
    import json

    from train.run.loop import _init_run_report

    run = tmp_path / "ppo"
    (run / "checkpoints" / "best").mkdir(parents=True)
    (run / "config.json").write_text("{}")
    assert _init_run_report(f"{run} update 3") is None and _init_run_report(None) is None
    (run / "eval").mkdir()
    (run / "eval" / "test.json").write_text(json.dumps({"run": "runs/ppo"}))
    for given in (run, run / "checkpoints", run / "checkpoints" / "best"):
        assert _init_run_report(f"{given} update 3") == {"run": "runs/ppo"}, given
    (run / "eval" / "test.json").write_text("{not json")
    assert _init_run_report(f"{run} update 3") is None
