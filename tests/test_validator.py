"""The validator (train/validator.py, train/report.py): Wilson intervals, disjoint scene streams, the
richer per-instruction metrics on scripted policies whose answers are known, and the paper's Table 1."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_cdpr import EnvConfig, tasks
from mjx_cdpr.batched import BatchedEnv
from train.eval import report
from train.eval.validator import Validator, oracle_actions, summarize, summarize_episodes, wilson_interval

N = 16


@pytest.mark.parametrize(
    "k, n, lo, hi",
    [  # published 95% Wilson score intervals (e.g. Newcombe 1998, Table I; any Wilson calculator)
        (0, 10, 0.0, 0.2775),
        (10, 10, 0.7225, 1.0),
        (39, 400, 0.0721, 0.1305),
        (52, 100, 0.4232, 0.6154),
        (1, 2, 0.0945, 0.9055),
    ],
)
def test_wilson_interval_matches_published_values(k, n, lo, hi):
    got = wilson_interval(k, n)
    np.testing.assert_allclose(got, (lo, hi), atol=6e-5)


def test_wilson_interval_needs_episodes():
    with pytest.raises(ValueError, match="at least one episode"):
        wilson_interval(0, 0)


@pytest.fixture(scope="module")
def state_env():
    """Warp physics, no rendering, all twelve instructions: what the validator steps on the CPU."""
    return EnvConfig(impl="warp", render=False, instructions="all", domain_randomization=False)


def test_scene_streams_are_disjoint_even_for_the_same_keys(state_env):
    """Training, validation and test scenes differ even when the same raw keys reach each split: the split's
    stream is folded into every reset, so no test scene can be seen in training or validation."""
    env = BatchedEnv(state_env, N)
    keys = jax.random.split(jax.random.PRNGKey(0), N)
    instructions = jnp.arange(N) % 12
    reset = jax.jit(env.reset_with)
    scenes = {
        split: reset(keys, instructions, jnp.int32(state_env.stream_of(split))).pipeline_state.scene
        for split in ("train", "val", "test")
    }
    again = reset(keys, instructions, jnp.int32(state_env.stream_of("test"))).pipeline_state.scene
    np.testing.assert_array_equal(np.asarray(again.ee_start), np.asarray(scenes["test"].ee_start))

    def fingerprints(scene):
        return {
            tuple(np.round(np.concatenate([e, p.ravel()]), 6))
            for e, p in zip(np.asarray(scene.ee_start), np.asarray(scene.object_pos))
        }

    test, val, train = (fingerprints(scenes[s]) for s in ("test", "val", "train"))
    assert len(test) == N and not (test & (train | val)) and not (val & train)
    assert env.stream == state_env.train_stream  # the trainer's env resets from the training stream
    assert len({state_env.train_stream, state_env.val_stream, state_env.test_stream}) == 3


# Scripted policies (privileged state), one compiled runner: params picks the policy.
ORACLE, OVERSHOOT, WRONG_OBJECT = 0, 1, 2


def _towards(state, point, chunk):
    priv = state.info["privileged"]
    delta = point[:, :2] - priv["tool_pos"][:, :2]
    xy = jnp.clip(delta / (0.015 * chunk), -0.9, 0.9)
    action = jnp.concatenate([xy, jnp.zeros((xy.shape[0], 3))], axis=-1)
    return jnp.broadcast_to(action[:, None, :], (xy.shape[0], chunk, 5))


def scripted(chunk):
    def act(params, state, key):
        del key
        priv = state.info["privileged"]
        target, start = priv["target_pos"], priv["start_pos"]
        # Overshoot: through the target to 0.15 m beyond it, on the line from the start.
        away = target[:, :2] - start[:, :2]
        away = away / jnp.maximum(jnp.linalg.norm(away, axis=-1, keepdims=True), 1e-6)
        beyond = target.at[:, :2].add(0.15 * away)
        # Wrong object: the first object of the scene that is not the target.
        is_target = priv["object_ids"] == tasks.instruction_object(priv["instruction"])[:, None]
        other = jnp.argmax((priv["object_ids"] >= 0) & ~is_target, axis=-1)
        wrong = jnp.take_along_axis(priv["object_pos"], other[:, None, None], axis=1)[:, 0]
        return jnp.select(
            [params == ORACLE, params == OVERSHOOT],
            [oracle_actions(state, chunk), _towards(state, beyond, chunk)],
            _towards(state, wrong, chunk),
        )

    return act


@pytest.fixture(scope="module")
def scripted_validator(state_env):
    return Validator(state_env.replace(episode_decisions=4), scripted(state_env.chunk), N)


def _objects(validator, policy):
    episodes = validator.run(jnp.int32(policy), "val", directions=0, per_object=2, seed=3)
    return summarize_episodes(episodes, validator.instructions), episodes


def test_oracle_succeeds_and_stays(scripted_validator):
    table, _ = _objects(scripted_validator, ORACLE)
    summary = summarize(table)
    assert summary["move_to_object"]["rate"] >= 75.0, table
    assert summary["move_to_object"]["final"]["rate"] >= 75.0, table
    for name, row in table.items():
        assert row["nearest_object"][name[len("move to ") :]] >= 1, (name, row["nearest_object"])


def test_overshoot_counts_as_first_passage_but_not_at_the_end(scripted_validator):
    """Episode by episode: first passage is counted exactly where the tool came within the radius, success at the
    end exactly where it ended within it; a scripted pass 0.15 m beyond the target gives many of the first kind
    and none of the second (how many pass through depends on the scenes: 9 of 16 here)."""
    table, episodes = _objects(scripted_validator, OVERSHOOT)
    f = episodes.fields
    np.testing.assert_array_equal(f["success"] > 0, f["closest"] <= 0.05)
    np.testing.assert_array_equal(f["final_success"] > 0, f["final_distance"] <= 0.05)
    summary = summarize(table)["move_to_object"]
    assert summary["successes"] >= 6 and summary["final"]["rate"] <= 25.0, table
    assert np.median(f["final_distance"]) > 0.05


def test_going_to_the_wrong_object_shows_in_the_nearest_object_counts(scripted_validator):
    table, episodes = _objects(scripted_validator, WRONG_OBJECT)
    assert summarize(table)["move_to_object"]["rate"] <= 25.0, table
    correct = sum(row["nearest_object"][name[len("move to ") :]] for name, row in table.items())
    assert correct <= 0.25 * len(episodes), table


def test_pushed_metric_counts_only_objects_other_than_the_target():
    """The push measure on known end states: the target's own displacement does not count."""
    from train.eval.validator import _end_metrics

    cfg = EnvConfig(impl="jax", render=False)
    ids = jnp.array([[0, 3, -1]])
    start = jnp.array([[[0.1, 0.1, 0.2], [0.2, -0.1, 0.2], [0.0, 0.0, 0.0]]])
    moved = start.at[0, 0, 0].add(0.10).at[0, 1, 1].add(0.03)  # the target 10 cm, the other object 3 cm
    priv = {
        "instruction": jnp.array([4]),  # move to apple (object 0)
        "tool_pos": jnp.array([[0.2, -0.13, 0.4]]),
        "start_pos": jnp.array([[0.0, 0.0, 0.4]]),
        "target_pos": moved[:, 0],
        "object_ids": ids,
        "object_pos": moved,
        "object_start_pos": start,
    }

    class S:
        info = {"privileged": priv}

    _, _, nearest, pushed = _end_metrics(cfg, S)
    np.testing.assert_allclose(pushed, [0.03], atol=1e-6)
    np.testing.assert_array_equal(nearest, [3])


def test_table1_from_two_reports_with_deltas_and_sources():
    def fake(rates, objects=None):
        table = {
            name: {"successes": r, "episodes": 100, "rate": float(r), "ci95": [r - 5.0, r + 5.0]}
            for name, r in zip(tasks.DIRECTIONS, rates)
        }
        summary = {"direction_mean": float(np.mean(rates)), "direction_pooled_ci95": [1.0, 2.0]}
        if objects is not None:
            summary["move_to_object"] = {"successes": objects, "episodes": 400, "rate": objects / 4, "ci95": [0.0, 1.0]}
        return {
            "per_instruction": table,
            "run": "r",
            "checkpoint": "best (update 9)",
            "split": "test",
            "seed": 1,
            "paper_setting": True,
            **summary,
        }

    table = report.table1(fake([90, 92, 94, 96]), fake([98, 98, 98, 98], objects=200))
    rows = {r["instruction"]: r for r in table["rows"]}
    assert rows["move left"]["ppo"]["delta_vs_paper_pp"] == pytest.approx(90 - 17.0)
    assert rows["mean"]["ppo->grpo"]["delta_vs_paper_pp"] == pytest.approx(98 - 53.5)
    assert rows["move to <object>"]["ppo->grpo"]["delta_vs_paper_pp"] == pytest.approx(50 - 9.75)
    assert rows["move to <object>"]["ppo"] is None
    assert table["sources"]["ppo"]["checkpoint"] == "best (update 9)"
    md = report.table1_markdown(table)
    assert "| Move left | 90.00 [85.0, 95.0] (90/100) | 17.00 | +73.00 |" in md


def test_table1_says_what_grpo_changed_against_ppo_and_whether_it_stays():
    """Issue 28: Table 1 gives GRPO minus PPO per row, flags a row that fell below PPO's interval, and both
    stages' within-0.02 m and at-the-end rates (the paper's late-stage instability is not staying)."""

    def fake(rate, low, tight, final):
        cell = {
            "successes": rate,
            "episodes": 100,
            "rate": float(rate),
            "ci95": [low, rate + 5.0],
            "tight": {"rate": float(tight)},
            "final": {"rate": float(final)},
        }
        per = {name: dict(cell) for name in tasks.DIRECTIONS}
        return {"per_instruction": per, "direction_mean": float(rate), "move_to_object": dict(cell), "run": "r"}

    table = report.table1(fake(70, 60.0, 30, 40), fake(55, 50.0, 35, 62))
    rows = {r["instruction"]: r for r in table["rows"]}
    objects = rows["move to <object>"]
    assert objects["grpo_minus_ppo_pp"] == pytest.approx(-15.0)
    assert objects["grpo_below_ppo_interval"]  # 55 < 60, the PPO row's lower bound
    assert objects["ppo"]["final"] == 40.0 and objects["ppo->grpo"]["tight"] == 35.0
    assert not report.table1(fake(70, 60.0, 30, 40), fake(61, 50.0, 35, 62))["rows"][0]["grpo_below_ppo_interval"]
    md = report.table1_markdown(table)
    assert "| Move to <object> | -15.00 | **yes** | 30.0 / 40.0 | 35.0 / 62.0 |" in md
    assert "GRPO - PPO" not in report.table1_markdown(report.table1(fake(70, 60.0, 30, 40), None))


def test_runs_outside_the_paper_setting_never_stand_beside_its_numbers():
    """Proprio, privileged or blank-image runs (the CPU demo) get no paper columns, in either table."""
    row = {
        "successes": 8,
        "episodes": 8,
        "rate": 100.0,
        "ci95": [67.6, 100.0],
        "tight": {"rate": 100.0},
        "final": {"rate": 100.0},
        "final_tight": {"rate": 100.0},
        "closest_median_m": 0.0,
        "final_distance_median_m": 0.0,
        "pushed_over_2cm": 0,
    }
    meta = {"observation": "instruction + proprio", "paper_setting": False}
    demo = report.run_report({"per_instruction": {"move left": row}, "direction_mean": 100.0}, meta)
    md = report.run_markdown(demo)
    assert "paper PPO" not in md and "34.25" not in md and "| 17.0 |" not in md
    both = report.table1(demo, None)
    assert not both["paper_setting"] and all(r["paper"] == {"ppo": None, "ppo->grpo": None} for r in both["rows"])
    assert "17.00" not in report.table1_markdown(both)


def test_each_split_runs_on_its_own_scene_stream(state_env):
    """The validator hands its runner the evaluated split's stream, for the plain and the swapped runs alike:
    a validator that ran "test" on the validation stream would select and report on the same scenes."""
    import collections

    from train.eval.validator import scripted_policy

    validator = Validator(state_env, scripted_policy(state_env.chunk), N)
    seen = []

    def runner(params, keys, instructions, stream, policy_key):
        seen.append(int(stream))
        return collections.defaultdict(lambda: np.zeros(keys.shape[0]))  # every field: zeros

    validator._run = validator._swap_run = runner
    for split in ("val", "test"):
        validator.run(None, split, directions=1, per_object=0)
        validator.run_swapped(None, split, directions=0, per_object=1)
    val, test = state_env.stream_of("val"), state_env.stream_of("test")
    assert val != test and seen == [val, val, test, test], seen


@pytest.fixture(scope="module")
def baselines(state_env):
    from train.eval.validator import baseline_reports

    cfg = state_env.replace(episode_decisions=4)
    return baseline_reports(cfg, "test", directions=2, per_object=2, seed=7, batch_size=N)


def test_stay_put_baseline_ends_where_it_started_on_the_same_scenes(baselines):
    """The stay-put policy (zero action) is what the learned "move to" rates are read against: its tool
    ends where it started, it succeeds at nothing, and it runs on exactly the scenes the random policy sees.
    Its nearest-object rate is chance for scenes of 2-3 objects, not 1/8."""
    stay, rand = baselines["stay"], baselines["random"]
    for name, row in stay["per_instruction"].items():
        assert row["rate"] == 0.0, name
        assert abs(row["final_distance_median_m"] - row["start_distance_median_m"]) < 0.01, (name, row)
        assert row["start_distance_median_m"] == rand["per_instruction"][name]["start_distance_median_m"]
    assert stay["families"]["objects"]["final_over_start"] == pytest.approx(1.0, abs=0.05)
    assert 20.0 <= stay["move_to_object"]["nearest_is_target"]["rate"] <= 80.0
    assert rand["families"]["objects"]["net_progress_mean_m"] < 0.05


def test_every_table_prints_the_baselines_beside_the_learned_rates(baselines):
    """run_markdown and Table 1: stay-put and random columns beside the learned policy's."""
    learned = dict(baselines["random"])  # stands in for a learned policy's evaluation
    rep = report.run_report(learned, {"label": "PPO tiny", "paper_setting": False}, baselines)
    md = report.run_markdown(rep)
    assert "stay (%)" in md and "random (%)" in md and "Against baselines on the same scenes" in md
    assert "median final / median start distance" in md and "nearest the tool at the end is the instructed" in md
    table = report.table1(rep, rep)
    row = next(r for r in table["rows"] if r["instruction"] == "move to <object>")
    assert set(row["baselines"]) == {"stay", "random"}
    assert "stay (%)" in report.table1_markdown(table)


def test_sampled_actions_differ_from_the_mean_and_repeat_with_the_key():
    """--actions sampled: the learned policy's samples (reproducible for a key), beside the deterministic mean."""
    from types import SimpleNamespace

    from train.eval.validator import learned_policy

    mean = jnp.full((3, 8, 5), 0.3)
    agent = SimpleNamespace(
        act_deterministic=lambda params, obs: jnp.tanh(mean),
        act=lambda params, obs, keys: (jnp.tanh(mean + jax.vmap(lambda k: jax.random.normal(k, (8, 5)))(keys)),),
    )
    state = SimpleNamespace(obs={}, reward=jnp.zeros(3))
    key = jax.random.PRNGKey(0)
    sampled = learned_policy(agent, sample=True)(None, state, key)
    np.testing.assert_array_equal(sampled, learned_policy(agent, sample=True)(None, state, key))
    assert float(jnp.abs(sampled - learned_policy(agent)(None, state, key)).max()) > 0.1


def test_baselines_on_unrendered_scenes_equal_the_rendered_ones(state_env):
    """baseline_reports runs the scripted policies without the cameras (they read no image): catches a renderer
    that changes the physics state it is handed, which would make those baselines differ from the rendered scenes'."""
    from train.eval.validator import SCRIPTED, scripted_policy

    cfg = state_env.replace(episode_decisions=2)
    outcomes = []
    for render in (True, False):
        validator = Validator(cfg.replace(render=render, camera_size=16), scripted_policy(cfg.chunk), N)
        random = jnp.float32(SCRIPTED["random"])
        outcomes.append(validator.run(random, "test", directions=1, per_object=1, seed=5).fields)
    for name, rendered in outcomes[0].items():
        np.testing.assert_array_equal(rendered, outcomes[1][name], err_msg=name)


def test_not_the_papers_setting_names_each_reason():
    """The line "Not the paper's setting" once read only the observation: a run trained with the simulator's target
    offset as supervision, a privileged critic or our hold reward was called the paper's setting whenever it saw the
    paper's cameras. Each reason is named; the paper-faithful configs have none."""
    from train.eval.report import setting_differences
    from train.run.config import load_config
    from train.run.trainer import policy_config

    def reasons(name, *overrides):
        cfg = load_config(name, list(overrides))
        return setting_differences(cfg, cfg.env, policy_config(cfg, cfg.env, value_head=cfg.stage == "ppo"))

    assert reasons("gpu") == [] and reasons("gpu_grpo") == []
    ours = " | ".join(reasons("cpu_pixels_objects", "env.views=paper"))
    for part in ("supervision from the simulator", "perception warm-up", "critic that reads simulator state", "hold"):
        assert part in ours, ours
    assert "workspace views" in reasons("cpu_pixels_objects")[0]
    assert any("proprio" in r for r in reasons("cpu"))
