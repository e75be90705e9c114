"""The keypoint auxiliary head (policy aux_source "keypoints"): instruction-queried spatial softmax points."""

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from mjx_cdpr.instructions import NUM_DIRECTIONS
from policies import get_config
from policies.heads import KeypointPool, patch_centres
from train.algos.agent import path_string
from train.run.config import load_config
from train.run.trainer import build_policy

SIZE = 16


def test_patch_centres_are_row_major_image_points():
    """Patch i of the row-major grid (as the patch embedding flattens it) sits at column i % grid, row i // grid:
    a transposed table would send every point to its mirror image across the diagonal."""
    centres = patch_centres(4)
    assert centres.shape == (16, 2)
    np.testing.assert_allclose(centres[0], [-0.75, -0.75])
    np.testing.assert_allclose(centres[1], [-0.25, -0.75])  # next column, same row
    np.testing.assert_allclose(centres[4], [-0.75, -0.25])  # next row
    np.testing.assert_allclose(centres[15], [0.75, 0.75])


def _pool():
    cfg = get_config("tiny", aux_dim=3, aux_source="keypoints", aux_keypoints=2, camera_size=32, tower_size=32)
    pool = KeypointPool(cfg, rngs=nnx.Rngs(0))
    hidden, key_dim = cfg.llm.hidden, KeypointPool.KEY_DIM
    # keys: the first key_dim channels of a token, times 200; every query: channel 0 (from the bias alone)
    pool.keys.kernel[...] = 200.0 * jnp.eye(hidden, key_dim)
    pool.keys.bias[...] = jnp.zeros(key_dim)
    pool.queries.kernel[...] = jnp.zeros((hidden, cfg.aux_keypoints * key_dim))
    pool.queries.bias[...] = jnp.tile(jnp.eye(1, key_dim)[0], cfg.aux_keypoints)
    return cfg, pool


def test_keypoint_pool_points_at_each_cameras_marked_patch():
    """A token that the query scores highly pulls the camera's point onto its patch centre, for each camera on its
    own: a reshape that mixed the cameras' patches, or a softmax over the wrong axis, moves the points."""
    cfg, pool = _pool()
    patches, hidden = cfg.patches_per_image, cfg.llm.hidden
    tokens = np.zeros((1, cfg.num_images * patches, hidden), np.float32)
    tokens[0, 6, 0] = 1.0  # overview: column 2, row 1
    tokens[0, patches + 13, 0] = 1.0  # wrist: column 1, row 3
    out = pool(jnp.asarray(tokens), jnp.zeros((1, hidden)))
    points = np.asarray(out[0, : cfg.num_images * cfg.aux_keypoints * 2]).reshape(cfg.num_images, -1, 2)
    centres = patch_centres(4)
    np.testing.assert_allclose(points[0], np.broadcast_to(centres[6], (2, 2)), atol=0.02)
    np.testing.assert_allclose(points[1], np.broadcast_to(centres[13], (2, 2)), atol=0.02)
    assert out.shape == (1, KeypointPool.out_dim(cfg))


def _scenes(instruction):
    rng = np.random.default_rng(0)
    return {
        "pixels/overview": rng.integers(0, 255, (2, SIZE, SIZE, 3), dtype=np.uint8),
        "pixels/wrist": rng.integers(0, 255, (2, SIZE, SIZE, 3), dtype=np.uint8),
        "instruction": np.full((2,), instruction, np.int32),
        "proprio": np.zeros((2, 5), np.float32),
        "critic": np.zeros((2, 6), np.float32),
    }


def _in_llm_layers(path: str) -> bool:
    return path.startswith("language_model") and "embed_tokens" not in path


def test_keypoint_aux_head_reads_the_instruction_not_the_llm():
    """Without FiLM the prediction still changes with the instruction (the queries read it), and not with the
    LLM's layers (no LLM pass in a warm-up step): a pool that ignored the instruction, or a head wired to the
    action-token states, fails."""
    overrides = [f"env.camera_size={SIZE}", "policy.overrides.aux_source=keypoints", "policy.overrides.use_film=false"]
    cfg = load_config("cpu_pixels_objects", overrides + ["ppo.aux_warmup_steps=0"])
    agent, trainable, frozen, _ = build_policy(cfg, cfg.env)
    aux = agent.forward((trainable, frozen), _scenes(NUM_DIRECTIONS)).aux
    other = agent.forward((trainable, frozen), _scenes(NUM_DIRECTIONS + 3)).aux
    assert not np.allclose(aux, other, atol=1e-6)
    scrambled = jax.tree_util.tree_map_with_path(
        lambda p, x: x * 1.5 + 0.1 if _in_llm_layers(path_string(p)) else x, trainable
    )
    np.testing.assert_allclose(aux, agent.forward((scrambled, frozen), _scenes(NUM_DIRECTIONS)).aux, atol=1e-6)
