"""Instructions, prompts, goals and success predicates on constructed states."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_cdpr import tasks
from mjx_cdpr.config import OBJECT_NAMES, EnvConfig

CFG = EnvConfig(impl="jax", render=False)
START = jnp.array([0.05, -0.02, 0.40])
OBJECTS = jnp.array([[0.1 * i - 0.35, 0.2, 0.17] for i in range(8)])


def test_instruction_sets_share_direction_ids():
    directions = tasks.instruction_set("directions")
    everything = tasks.instruction_set("all")
    assert everything[:4] == directions == ("move left", "move right", "move forward", "move backward")
    assert everything[4:] == tuple(f"move to {name}" for name in OBJECT_NAMES)
    assert tasks.INSTRUCTIONS == everything


def test_unknown_instruction_and_set_raise():
    with pytest.raises(ValueError, match="unknown instruction 'move up'"):
        tasks.instruction_id("move up")
    with pytest.raises(ValueError, match="unknown instruction set"):
        tasks.instruction_set("some")
    with pytest.raises(ValueError, match="move to apple"):
        tasks.instruction_id("move to apple", tasks.instruction_set("directions"))


def test_prompt_text():
    assert tasks.prompt("move left") == "In: What action should the robot take to move left?\nOut:"


@pytest.mark.parametrize(
    "name,axis", [("move left", (-1, 0)), ("move right", (1, 0)), ("move forward", (0, 1)), ("move backward", (0, -1))]
)
def test_directional_goal_and_success_edges(name, axis):
    idx = tasks.instruction_id(name)
    axis3 = jnp.array([*axis, 0.0])
    goal = tasks.target_position(idx, START, OBJECTS, CFG.direction_goal_distance)
    np.testing.assert_allclose(goal, START + 0.25 * axis3, atol=1e-6)
    assert float(goal[2]) == pytest.approx(0.40)
    for moved, expected in [(0.1999, 0.0), (0.2001, 1.0), (0.3, 1.0), (-0.3, 0.0)]:
        ee = START + moved * axis3 + jnp.array([0.0, 0.0, -0.05])  # height does not matter
        ok, tight = tasks.success(idx, ee, START, goal, CFG)
        assert float(ok) == expected == float(tight), (name, moved)
    # Moving perpendicular never counts.
    perp = START + 0.3 * jnp.array([axis[1], axis[0], 0.0])
    assert float(tasks.success(idx, perp, START, goal, CFG)[0]) == 0.0
    np.testing.assert_allclose(tasks.distance_to_target(idx, START, goal), 0.25, atol=1e-6)


@pytest.mark.parametrize("obj", range(8))
def test_object_goal_and_success_edges(obj):
    idx = tasks.instruction_id(f"move to {OBJECT_NAMES[obj]}")
    assert bool(tasks.is_object_instruction(idx)) and int(tasks.instruction_object(idx)) == obj
    goal = tasks.target_position(idx, START, OBJECTS, CFG.direction_goal_distance)
    np.testing.assert_allclose(goal, OBJECTS[obj])
    for offset, strict, tight in [(0.049, 1.0, 0.0), (0.051, 0.0, 0.0), (0.019, 1.0, 1.0), (0.021, 1.0, 0.0)]:
        ee = OBJECTS[obj] + jnp.array([offset * 0.6, offset * 0.8, 0.2])  # XY distance only
        ok, ok_tight = tasks.success(idx, ee, START, goal, CFG)
        assert (float(ok), float(ok_tight)) == (strict, tight), (obj, offset)
        np.testing.assert_allclose(tasks.distance_to_target(idx, ee, goal), offset, rtol=1e-4)


def test_sample_instruction_only_present_objects():
    present = jnp.zeros(8, bool).at[jnp.array([2, 6])].set(True)
    keys = jax.random.split(jax.random.key(0), 2000)
    ids = np.asarray(jax.vmap(lambda k: tasks.sample_instruction(k, 12, present))(keys))
    assert set(ids.tolist()) == {0, 1, 2, 3, 4 + 2, 4 + 6}
    dir_only = np.asarray(jax.vmap(lambda k: tasks.sample_instruction(k, 4, present))(keys))
    assert set(dir_only.tolist()) == {0, 1, 2, 3}


def test_object_share_sets_the_family_mix_of_training_instructions():
    """env.object_share: a "move to" with that probability, split evenly over the present objects; < 0 keeps
    the paper's uniform draw over the valid ids (4 of 6 directions with two objects present)."""
    present = jnp.zeros(8, bool).at[jnp.array([2, 6])].set(True)
    keys = jax.random.split(jax.random.key(1), 8000)
    draw = lambda share: np.asarray(jax.vmap(lambda k: tasks.sample_instruction(k, 12, present, share))(keys))
    mixed = draw(0.75)
    assert set(mixed.tolist()) == {0, 1, 2, 3, 4 + 2, 4 + 6}
    assert abs(np.mean(mixed >= 4) - 0.75) < 0.02
    assert abs(np.mean(mixed == 4 + 2) - np.mean(mixed == 4 + 6)) < 0.03
    assert abs(np.mean(draw(-1.0) >= 4) - 2 / 6) < 0.02
    assert set(draw(0.0).tolist()) == {0, 1, 2, 3}
    assert set(draw(1.0).tolist()) == {4 + 2, 4 + 6}
