"""Scene sampler: bounds, gaps, EE distance, distinctness, required objects, seed streams, DR."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_cdpr import scenes
from mjx_cdpr.config import EnvConfig

NGEOM, NLIGHT, NCAM = 12, 2, 2
LAYOUT = scenes.SceneLayout(
    footprint_radius=np.array([0.04, 0.037, 0.07, 0.045, 0.05, 0.04, 0.045, 0.1]),
    rest_z=np.linspace(0.16, 0.2, 8),
    park_pos=np.stack([np.full(8, 3.0), np.arange(8) * 0.5, np.full(8, -1.0)], axis=-1),
    base_geom_rgba=np.tile([0.5, 0.4, 0.3, 1.0], (NGEOM, 1)),
    jitter_group=np.array([-1, -1, 0, 1, 2, 3, 4, 5, 6, 7, 8, 8]),
    base_light_diffuse=np.full((NLIGHT, 3), 0.6),
    base_light_dir=np.tile([0.0, 0.0, -1.0], (NLIGHT, 1)),
    base_cam_pos=np.zeros((NCAM, 3)),
    base_cam_quat=np.tile([1.0, 0.0, 0.0, 0.0], (NCAM, 1)),
)
CFG = EnvConfig(impl="jax", render=False)
N = 256


@pytest.fixture(scope="module")
def sampled():
    keys = jax.random.split(jax.random.key(3), N)
    sample = jax.jit(jax.vmap(lambda k: scenes.sample_scene(k, CFG, LAYOUT)))
    return jax.device_get(sample(keys))


def test_sampled_scenes_are_valid(sampled):
    valid = jax.jit(jax.vmap(lambda s: scenes.scene_is_valid(s, CFG, LAYOUT)))(sampled)
    assert bool(jnp.all(valid))
    assert not np.any(sampled.fallback)


def test_bounds_gaps_distance_distinct(sampled):
    for i in range(N):
        ids = sampled.object_ids[i]
        active = ids[ids >= 0]
        assert 2 <= len(active) <= 3 and len(set(active.tolist())) == len(active)
        assert sampled.present[i].sum() == len(active)
        ee = sampled.ee_start[i]
        assert np.all(np.abs(ee[:2]) <= 0.18) and ee[2] == pytest.approx(0.40)
        pos = sampled.object_pos[i]
        for a in active:
            assert np.all(np.abs(pos[a, :2]) <= 0.30)
            assert np.linalg.norm(pos[a, :2] - ee[:2]) >= 0.12
            assert pos[a, 2] == pytest.approx(LAYOUT.rest_z[a])
            for b in active:
                if a != b:
                    gap = np.linalg.norm(pos[a, :2] - pos[b, :2]) - LAYOUT.footprint_radius[[a, b]].sum()
                    assert gap >= 0.03 - 1e-6
        absent = np.setdiff1d(np.arange(8), active)
        np.testing.assert_allclose(pos[absent], LAYOUT.park_pos[absent])
    counts = (sampled.object_ids >= 0).sum(1)
    assert set(counts.tolist()) == {2, 3}
    assert len(set(sampled.object_ids[:, 0].tolist())) == 8  # every category gets used


def test_two_and_three_objects_equally_often(sampled):
    """The count is drawn once per scene: when each placement candidate drew its own, the first placeable one was
    a two-object candidate more often (247 of 400 test object scenes had 2 objects)."""
    three = float(np.mean((sampled.object_ids >= 0).sum(1) == 3))
    assert 0.42 <= three <= 0.58, three  # N = 256: +-2 standard errors of 0.5 is +-0.0625


def test_required_object_always_present():
    keys = jax.random.split(jax.random.key(1), 64)
    sample = jax.jit(jax.vmap(lambda k, obj: scenes.sample_scene(k, CFG, LAYOUT, obj), in_axes=(0, None)))
    for obj in range(8):
        assert bool(jnp.all(sample(keys, obj).present[:, obj]))


def test_fallback_layout_is_valid():
    tight = CFG.replace(scene_candidates=1, min_ee_distance=0.2, min_object_gap=0.02)
    keys = jax.random.split(jax.random.key(2), 256)
    s = jax.jit(jax.vmap(lambda k: scenes.sample_scene(k, tight, LAYOUT, 7)))(keys)
    assert bool(jnp.any(s.fallback))
    assert bool(jnp.all(jax.jit(jax.vmap(lambda x: scenes.scene_is_valid(x, tight, LAYOUT)))(s)))
    assert bool(jnp.all(s.present[:, 7]))


def test_seed_streams_are_disjoint_and_deterministic():
    key = jax.random.key(11)
    sample = jax.jit(lambda k, stream: scenes.sample_scene(scenes.scene_key(k, stream), CFG, LAYOUT))
    train, again, evals = sample(key, CFG.train_stream), sample(key, CFG.train_stream), sample(key, CFG.test_stream)
    jax.tree.map(np.testing.assert_array_equal, train, again)
    assert not np.allclose(train.ee_start, evals.ee_start)


def test_domain_randomisation_ranges(sampled):
    v = sampled.visuals
    base = LAYOUT.base_geom_rgba
    delta = v.geom_rgba - base
    assert np.all(np.abs(delta[:, :2]) < 1e-6)  # groups -1 untouched
    assert np.all(np.abs(delta) <= CFG.color_jitter + 1e-6) and np.abs(delta).max() > 0.01
    np.testing.assert_allclose(delta[:, 10], delta[:, 11])  # one offset per colour group
    scale = v.light_diffuse / LAYOUT.base_light_diffuse
    assert np.all(scale >= 0.7 - 1e-5) and np.all(scale <= 1.3 + 1e-5)
    np.testing.assert_allclose(np.linalg.norm(v.light_dir, axis=-1), 1.0, rtol=1e-5)
    assert np.all(np.abs(v.cam_pos) <= CFG.camera_position_noise + 1e-7)
    np.testing.assert_allclose(np.linalg.norm(v.cam_quat, axis=-1), 1.0, rtol=1e-5)
    angle = 2 * np.arccos(np.clip(np.abs(v.cam_quat[..., 0]), 0, 1))
    assert np.all(angle <= np.sqrt(3) * CFG.camera_rotation_noise + 1e-4) and angle.max() > 0
    off = jax.jit(lambda k: scenes.sample_scene(k, CFG.replace(domain_randomization=False), LAYOUT))(jax.random.key(0))
    np.testing.assert_allclose(off.visuals.geom_rgba, base)
