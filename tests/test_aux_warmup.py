"""The perception warm-up (ppo.aux_warmup_steps), the vision-token auxiliary head and the fixed patch positions."""

import json
import re

import jax
import numpy as np
import pytest
from conftest import train_test_config

from mjx_cdpr.instructions import NUM_DIRECTIONS
from policies.vision import sincos_2d
from train.algos.agent import path_string
from train.algos.aux_warmup import _draw, every_object_a_target, warm_up
from train.run.config import ConfigError, load_config
from train.run.trainer import Trainer, build_policy

SIZE = 16


def _policy(aux_source="vision"):
    cfg = load_config(
        "cpu_pixels_objects",
        [f"env.camera_size={SIZE}", f"policy.overrides.aux_source={aux_source}", "ppo.aux_warmup_steps=0"],
    )
    return build_policy(cfg, cfg.env)


def _scenes(count, seed):
    """Overview images of one grey level each; the target's offset is a linear function of it (what a pooled
    readout can learn in a few steps)."""
    rng = np.random.default_rng(seed)
    grey = rng.integers(60, 200, count)
    overview = np.broadcast_to(grey[:, None, None, None], (count, SIZE, SIZE, 3)).astype(np.uint8)
    offset = np.stack([(grey - 130) / 70 * 0.15, (130 - grey) / 70 * 0.1, np.zeros(count)], axis=1)
    return {
        "pixels/overview": overview,
        "pixels/wrist": np.full((count, SIZE, SIZE, 3), 90, np.uint8),
        "instruction": np.full((count,), NUM_DIRECTIONS, np.int32),  # "move to <first object>"
        "proprio": np.zeros((count, 5), np.float32),
        "critic": np.concatenate([offset, np.zeros((count, 3))], axis=1).astype(np.float32),
    }


def _leaves(params):
    flat = jax.tree_util.tree_leaves_with_path(params)
    return {path_string(path): np.asarray(leaf) for path, leaf in flat}


def test_warm_up_lowers_the_aux_error_and_leaves_the_action_head_alone():
    """Supervised steps of the auxiliary loss alone: its error on the scenes falls, the towers move, and the
    action head, the log-std and the value head are bit-for-bit what they were (a warm-up that optimised the
    PPO loss, or one whose updates were dropped, fails here)."""
    agent, trainable, frozen, _ = _policy()
    scenes = _scenes(8, seed=0)
    new, curve = warm_up(
        agent, trainable, frozen, scenes, scenes, steps=36, batch=8, lr=3e-3, seed=0, log=lambda line: None
    )
    assert [row["step"] for row in curve] == [0, 6, 12, 18, 24, 30, 36]
    assert curve[-1]["held_out_error_m"] < 0.5 * curve[0]["held_out_error_m"], curve
    before, after = _leaves(trainable), _leaves(new)
    untouched = [k for k in before if k.split("/")[0] in ("action_head", "log_std", "value_head")]
    assert untouched and all(np.array_equal(before[k], after[k]) for k in untouched)
    towers = [k for k in before if k.startswith("vision_backbone")]
    assert any(not np.array_equal(before[k], after[k]) for k in towers)


def _in_llm_layers(path: str) -> bool:
    return path.startswith("language_model") and "embed_tokens" not in path


def test_vision_aux_head_reads_the_image_tokens_not_the_llm():
    """aux_source "vision": the auxiliary prediction does not change when the LLM's layers do (it reads the
    pooled projected image tokens; the token embeddings, which FiLM reads, are left as they are); "actions": it
    does (it reads the action-token states after the LLM)."""
    scenes = {k: v[:4] for k, v in _scenes(4, seed=1).items()}
    for source, depends in (("vision", False), ("actions", True)):
        agent, trainable, frozen, _ = _policy(source)
        aux = agent.forward((trainable, frozen), scenes).aux
        scrambled = jax.tree_util.tree_map_with_path(
            lambda p, x: x * 1.5 + 0.1 if _in_llm_layers(path_string(p)) else x, trainable
        )
        moved = not np.allclose(aux, agent.forward((scrambled, frozen), scenes).aux, atol=1e-6)
        assert moved == depends, source


def test_sincos_positions_tell_every_patch_apart_row_major():
    table = sincos_2d(4, 32)[0]
    assert table.shape == (16, 32) and np.abs(table).max() <= 1.0
    assert len({tuple(np.round(row, 5)) for row in table}) == 16  # every patch its own code
    # row-major like the flattened patch grid: patch 1 is the next column (column channels change, rows' don't)
    np.testing.assert_array_equal(table[1, 16:], table[0, 16:])
    assert not np.allclose(table[1, :16], table[0, :16])
    np.testing.assert_array_equal(table[4, :16], table[0, :16])


def test_warm_up_settings_are_checked_in_one_line():
    with pytest.raises(ConfigError, match=r"ppo.aux_warmup_steps=5 is invalid: must be 0 unless ppo.aux_coef > 0"):
        load_config("cpu_pixels_objects", ["ppo.aux_coef=0", "ppo.aux_warmup_steps=5"])
    with pytest.raises(ConfigError, match=r"ppo.aux_warmup_steps=5 is invalid: .*env.render is true"):
        load_config("cpu_pixels_objects", ["env.render=false", "ppo.aux_warmup_steps=5"])
    with pytest.raises(ConfigError, match=r"^config ppo.aux_direction_weight=-1.0 is invalid: must be a finite"):
        load_config("cpu_pixels_objects", ["ppo.aux_direction_weight=-1.0"])
    with pytest.raises(
        ConfigError, match=r"^config policy.overrides.aux_to_action=True is invalid: .*ppo.aux_coef > 0"
    ):
        Trainer(
            load_config(
                "cpu_pixels_objects",
                ["ppo.aux_coef=0", "ppo.aux_warmup_steps=0", "ppo.aux_direction_weight=0"],
            )
        )
    with pytest.raises(ConfigError, match=r"ppo.aux_warmup_batch=0"):
        load_config("cpu_pixels_objects", ["ppo.aux_warmup_batch=0"])
    with pytest.raises(ConfigError, match=r"aux_source='pixels' is invalid: must be one of"):
        cfg = load_config("cpu_pixels_objects", ["policy.overrides.aux_source=pixels"])
        Trainer(cfg)


@pytest.mark.parametrize("direction_weight, targets", [(0.0, "instructed"), (0.5, "every_object")])
def test_trainer_warms_up_on_rendered_scenes(tmp_path, direction_weight, targets):
    """The trainer's warm-up on the real rendered env: training-stream scenes to learn from and validation-stream
    scenes to measure on, then its params are the trainer's (and the optimiser starts afresh). With a direction
    weight, direction scenes come beside the object scenes and their error is measured apart; with every_object
    targets, each object scene gives a row per present object, whose offsets agree with the env's own."""
    cfg = train_test_config(
        tmp_path,
        num_worlds=4,
        env={"impl": "warp", "render": True, "camera_size": SIZE, "instructions": "all"},
        policy={"name": "tiny", "seed": 0, "overrides": {"proprio_dim": 0, "aux_source": "vision"}},
        ppo={
            "aux_coef": 0.5,
            "aux_warmup_steps": 2,
            "aux_warmup_scenes": 8,
            "aux_warmup_batch": 4,
            "aux_direction_weight": direction_weight,
            "aux_warmup_targets": targets,
        },
        log={"tensorboard": False, "progress": False},
    )
    trainer = Trainer(cfg)
    before = _leaves(jax.device_get(trainer.trainable))
    lines = []
    curve = trainer.aux_warm_up(log=lines.append)
    assert [row["step"] for row in curve] == [0, 1, 2] and all(np.isfinite(r["held_out_error_m"]) for r in curve)
    if direction_weight:
        assert re.match(r"\[aux warm-up\] 16 training \((1[6-9]|2[0-4]) object targets\) \+ 16 held-out", lines[0])
        assert all(np.isfinite(r["held_out_direction_error_m"]) for r in curve)
    else:
        assert lines[0].startswith("[aux warm-up] 8 training + 8 held-out scenes")
        assert "held_out_direction_error_m" not in curve[0]
    after = _leaves(jax.device_get(trainer.trainable))
    assert any(not np.array_equal(before[k], after[k]) for k in before if k.startswith("vision_backbone"))
    json.dumps(curve)  # what fit writes to aux_warmup.json


def _scene_pool():
    """Two scenes of two and three objects (slot order is not category order), their instructed target first."""
    object_ids = np.array([[5, 2, -1], [0, 7, 3]])
    object_pos = np.array(
        [[[0.1, 0.2, 0.8], [-0.3, 0.0, 0.8], [0, 0, 0]], [[0.2, -0.2, 0.8], [0, 0.3, 0.8], [-0.1, 0, 0.8]]]
    )
    tool = np.array([[0.0, 0.0, 1.0], [0.1, 0.1, 1.0]])
    return {
        "pixels/overview": np.arange(2)[:, None, None, None] * np.ones((2, 4, 4, 3), np.uint8),
        "instruction": NUM_DIRECTIONS + object_ids[:, 0],
        "critic": np.concatenate([object_pos[:, 0] - tool, tool], axis=1),
        "privileged": {"object_ids": object_ids, "object_pos": object_pos, "tool_pos": tool},
    }


def test_every_object_a_target_gives_each_present_object_its_own_row():
    """One row per present object, named by its category's instruction, with its offset from the tool; the
    instructed object's row is the scene's own (instruction, critic): a slot/category mix-up, an absent slot taken
    for an object, or an offset from the wrong point fails."""
    scenes = _scene_pool()
    rows = every_object_a_target(scenes)
    np.testing.assert_array_equal(rows["scene"], [0, 0, 1, 1, 1])
    np.testing.assert_array_equal(rows["instruction"], NUM_DIRECTIONS + np.array([5, 2, 0, 7, 3]))
    np.testing.assert_allclose(rows["critic"][[0, 2]], scenes["critic"])
    np.testing.assert_allclose(rows["critic"][4], [-0.2, -0.1, -0.2, 0.1, 0.1, 1.0])
    draw = _draw(np.random.default_rng(0), scenes, 64, rows)
    assert "privileged" not in draw
    first = draw["pixels/overview"][:, 0, 0, 0]  # each sample's image is its row's scene
    row_of = {(int(i), tuple(np.round(c, 6))): s for s, i, c in zip(rows["scene"], rows["instruction"], rows["critic"])}
    assert all(
        row_of[(int(i), tuple(np.round(c, 6)))] == f for i, c, f in zip(draw["instruction"], draw["critic"], first)
    )
    assert len(set(draw["instruction"].tolist())) == 5  # every row is drawn


def test_the_tables_say_a_run_was_warmed_up():
    """The "trained with" line of every table names the warm-up (training-time help from simulator labels)."""
    from train.eval.report import training_help

    line = training_help(load_config("cpu_pixels_objects", ["ppo.aux_warmup_steps=3000"]))
    assert "a perception warm-up first (3000 supervised steps of that loss on 32768 reset scenes)" in line
    assert "warm-up" not in training_help(load_config("cpu_pixels_objects", ["ppo.aux_warmup_steps=0"]))
    assert "(weight 0.25, the directions' axes at 0.25 m too at weight 0.1)" in line
    goal_points = training_help(load_config("cpu_pixels_objects", ["ppo.aux_direction_axis_m=0"]))
    assert "(weight 0.25, the directions' goal points too at weight 0.1)" in goal_points
    assert "directions'" not in training_help(load_config("cpu_pixels_objects", ["ppo.aux_direction_weight=0"]))
    every = training_help(load_config("cpu_pixels_objects", ["ppo.aux_warmup_targets=every_object"]))
    assert "reset scenes, each present object a target)" in every


def test_the_shipped_cpu_recipe_is_a_number_of_updates_not_minutes():
    """Issue 28: max_minutes made the number of updates depend on the machine; the recipe is its num_updates."""
    cfg = load_config("cpu_pixels_objects")
    assert cfg.num_updates == 111 and cfg.max_minutes == 0
