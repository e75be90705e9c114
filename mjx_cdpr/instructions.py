"""The instruction set, defined here and nowhere else: the directions (with their axes), the objects (in model
order), their ids and the prompt template. Pure Python (numpy only), so the policy side imports it without the
simulator.

    DIRECTIONS        ("move left", "move right", "move forward", "move backward"); ids [0, NUM_DIRECTIONS).
    DIRECTION_AXES    (NUM_DIRECTIONS, 2) unit XY axis of each direction: left -x, right +x, forward +y, backward -y.
    OBJECT_NAMES      the object categories, in model order; each has its model in assets/objects/<name>.xml.
    MOVE_TO           "move to ": the prefix of an object instruction ("move to apple").
    INSTRUCTIONS      the directions, then "move to <object>" per object: an instruction's id is its index here.
    INSTRUCTION_SETS  the sets an env trains on by name: "directions" (the first NUM_DIRECTIONS ids) and "all".
    instruction_set(name), instruction_id(text, instructions), prompt(text)

Adding an instruction is one edit here (a new object also needs its model file): the word-level tokenizer, the
env, the validator and the reports read these. Checkpoints record INSTRUCTIONS, and one saved with another list is
refused by name (train.run.checkpoint.check_instructions) instead of reading renumbered ids.
"""

from __future__ import annotations

import numpy as np

# direction -> its unit XY axis; numpy, so that importing the task's facts (policies does) starts no JAX backend
_DIRECTION_AXES = {
    "move left": (-1.0, 0.0),
    "move right": (1.0, 0.0),
    "move forward": (0.0, 1.0),
    "move backward": (0.0, -1.0),
}
DIRECTIONS: tuple[str, ...] = tuple(_DIRECTION_AXES)
NUM_DIRECTIONS = len(DIRECTIONS)
DIRECTION_AXES = np.array(list(_DIRECTION_AXES.values()), dtype=np.float32)
OBJECT_NAMES: tuple[str, ...] = ("apple", "baseball", "bowl", "cup", "mug", "peach", "pear", "plate")
MOVE_TO = "move to "
INSTRUCTIONS: tuple[str, ...] = DIRECTIONS + tuple(MOVE_TO + name for name in OBJECT_NAMES)
INSTRUCTION_SETS: dict[str, tuple[str, ...]] = {"directions": DIRECTIONS, "all": INSTRUCTIONS}


def instruction_set(name: str) -> tuple[str, ...]:
    if name not in INSTRUCTION_SETS:
        raise ValueError(f"unknown instruction set {name!r}: must be 'directions' or 'all'")
    return INSTRUCTION_SETS[name]


def instruction_id(text: str, instructions: tuple[str, ...] = INSTRUCTIONS) -> int:
    if text not in instructions:
        raise ValueError(f"unknown instruction {text!r}: must be one of {list(instructions)}")
    return instructions.index(text)


def prompt(text: str) -> str:
    """OpenVLA's prompt: the instruction stripped and lower-cased, as OpenVLA builds it."""
    text = text.strip()
    if not text:
        raise ValueError("empty instruction")
    return f"In: What action should the robot take to {text.lower()}?\nOut:"
