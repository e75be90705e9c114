"""The perception probe's references (bench/perception_probe.py), the yardsticks its error is read against."""

import importlib.util
from pathlib import Path

import jax.numpy as jnp
import numpy as np

_spec = importlib.util.spec_from_file_location(
    "perception_probe", Path(__file__).parents[1] / "bench/perception_probe.py"
)
probe = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(probe)


def _scenes(targets, objects, ids, tool):
    tool = jnp.asarray(tool, jnp.float32)
    targets = jnp.asarray(targets, jnp.float32)
    critic = jnp.concatenate([targets - tool, tool], axis=-1)
    privileged = {"object_pos": jnp.asarray(objects, jnp.float32), "object_ids": jnp.asarray(ids), "tool_pos": tool}
    return {"critic": critic, "privileged": privileged}


def test_references_average_only_the_objects_present():
    """The objects reference is the mean offset of the objects in the scene: counting an empty slot (its
    position zeroed) as an object at the origin would pull it towards the tool and misstate the yardstick."""
    tool = [[0.0, 0.0, 0.1], [0.1, 0.0, 0.1]]
    objects = [
        [[0.2, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 0.0]],
        [[0.3, 0.0, 0.0], [0.1, 0.2, 0.0], [0.1, -0.2, 0.0]],
    ]
    ids = [[3, 5, -1], [0, 1, 2]]
    targets = [objects[0][0], objects[1][2]]  # the instructed object of each scene
    test = _scenes(targets, objects, ids, tool)
    refs = probe.references(test, test)
    # scene 0: objects mean (0.1, 0.1) from the tool at the origin, target (0.2, 0): error (0.1, -0.1)
    # scene 1: objects mean (0.1667, 0) - tool x 0.1 = (0.0667, 0), target offset (0, -0.2): error (0.0667, 0.2)
    expected = np.sqrt((0.02 + (0.0667**2 + 0.04)) / 2)
    np.testing.assert_allclose(refs["objects"], expected, rtol=1e-3)
    # the constant predictor: the mean of the two offsets, (0.1, -0.1); each scene is 0.1414 m from it
    np.testing.assert_allclose(refs["constant"], np.sqrt(0.02), rtol=1e-4)
