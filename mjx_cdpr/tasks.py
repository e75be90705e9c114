"""Goals and success predicates of the instructions (spec section 6). Pure JAX, jit/vmap friendly. The
instruction set itself (directions, objects, ids, prompts) is mjx_cdpr/instructions.py; its names are re-exported
here.

API:
    DIRECTIONS                   ("move left", "move right", "move forward", "move backward").
    MOVE_TO                      "move to ": the prefix of an object instruction ("move to apple").
    INSTRUCTIONS                 the directions then "move to <object>" for each object.
    NUM_DIRECTIONS               ids [0, NUM_DIRECTIONS) are directions in every instruction set.
    instruction_set(name)        tuple of instructions for "directions" | "all".
    instruction_id(text, set)    index of `text` in the set; ValueError if unknown.
    prompt(text)                 the OpenVLA prompt of an instruction (stripped, lower-cased); the policy's
                                 tokenizer (policies.prompts) uses this one template.
    is_object_instruction(id)    bool array.
    instruction_object(id)       object category index (into OBJECT_NAMES) of a "move to" id, -1 for directions.
    direction_axis(id)           (..., 2) unit XY axis of a direction id (ids are clipped into the directions).
    target_position(id, start_pos, object_pos, goal_distance)   directional goal point or object centre.
    distance_to_target(id, ee_pos, target_pos)                  3-D for directions, XY for objects.
    success(id, ee_pos, start_pos, target_pos, config)          -> (success, success_tight) float32.
    sample_instruction(key, instruction_count, present, object_share=-1.0)
                                 uniform over the valid ids, or a "move to" with probability object_share.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mjx_cdpr.config import EnvConfig
from mjx_cdpr.instructions import (  # noqa: F401 (re-exported: the task's API)
    DIRECTION_AXES,
    DIRECTIONS,
    INSTRUCTIONS,
    MOVE_TO,
    NUM_DIRECTIONS,
    OBJECT_NAMES,
    instruction_id,
    instruction_set,
    prompt,
)


def is_object_instruction(instruction: jax.Array) -> jax.Array:
    return jnp.asarray(instruction) >= NUM_DIRECTIONS


def instruction_object(instruction: jax.Array) -> jax.Array:
    instruction = jnp.asarray(instruction, jnp.int32)
    return jnp.where(is_object_instruction(instruction), instruction - NUM_DIRECTIONS, -1)


def direction_axis(instruction: jax.Array) -> jax.Array:
    return jnp.asarray(DIRECTION_AXES)[jnp.clip(instruction, 0, NUM_DIRECTIONS - 1)]


def target_position(instruction, start_pos, object_pos, goal_distance: float) -> jax.Array:
    """object_pos: (8, 3) centres of all object categories (parked ones included)."""
    axis = direction_axis(instruction)
    direction_goal = start_pos + goal_distance * jnp.concatenate([axis, jnp.zeros(1)])
    object_goal = object_pos[jnp.clip(instruction_object(instruction), 0, len(OBJECT_NAMES) - 1)]
    return jnp.where(is_object_instruction(instruction), object_goal, direction_goal)


def distance_to_target(instruction, ee_pos, target_pos) -> jax.Array:
    full = jnp.linalg.norm(ee_pos - target_pos)
    planar = jnp.linalg.norm(ee_pos[:2] - target_pos[:2])
    return jnp.where(is_object_instruction(instruction), planar, full)


def success(instruction, ee_pos, start_pos, target_pos, config: EnvConfig) -> tuple[jax.Array, jax.Array]:
    """Directional: signed XY displacement along the axis >= threshold. Object: XY distance <= radius."""
    displacement = jnp.dot(ee_pos[:2] - start_pos[:2], direction_axis(instruction))
    direction_ok = displacement >= config.direction_success_distance
    planar = jnp.linalg.norm(ee_pos[:2] - target_pos[:2])
    is_object = is_object_instruction(instruction)
    ok = jnp.where(is_object, planar <= config.object_success_radius, direction_ok)
    tight = jnp.where(is_object, planar <= config.object_success_radius_tight, direction_ok)
    return ok.astype(jnp.float32), tight.astype(jnp.float32)


def sample_instruction(key, instruction_count: int, present: jax.Array, object_share: float = -1.0) -> jax.Array:
    """Uniform over the directions and the "move to" ids of objects present in the scene; with
    object_share in [0, 1], a "move to" (uniform over the present objects) with that probability and a
    direction (uniform) otherwise.

    present: (8,) bool, which object categories are in the scene (at least one when object_share > 0).
    """
    is_direction = jnp.arange(instruction_count) < NUM_DIRECTIONS
    objects = jnp.zeros(instruction_count, bool)
    if instruction_count > NUM_DIRECTIONS:
        objects = jnp.concatenate([jnp.zeros(NUM_DIRECTIONS, bool), present[: instruction_count - NUM_DIRECTIONS]])
    if object_share < 0:
        logits = jnp.where(is_direction | objects, 0.0, -jnp.inf)
    else:  # per-family weights, split evenly within each family
        weight = jnp.where(is_direction, (1.0 - object_share) / NUM_DIRECTIONS, 0.0)
        weight = jnp.where(objects, object_share / jnp.maximum(jnp.sum(objects), 1), weight)
        logits = jnp.where(weight > 0, jnp.log(jnp.maximum(weight, 1e-30)), -jnp.inf)
    return jax.random.categorical(key, logits).astype(jnp.int32)
