"""Scene sampler (spec section 5): objects, EE start and per-world domain randomisation. Pure JAX.

API:
    layout_from_model(mj_model, index) -> SceneLayout   read off a built robot model.
    SceneLayout        static per-model facts the sampler needs (object footprints, rest heights,
                       parking poses, base visual fields, which geoms get colour jitter).
    Visuals            per-world model fields the renderer reads (geom_rgba, light_*, cam_*).
    Scene              one sampled episode scene (pytree; vmap for many worlds).
    scene_key(key, stream)                 fold a seed-stream id (train/val/test) into a key.
    sample_scene(key, config, layout, required_object=-1) -> Scene
    scene_is_valid(scene, config, layout)  bool: bounds, gaps, EE distance, distinctness.
    apply_visuals(mx, visuals)             model with the per-world visual fields replaced.

Rejection sampling is jit-friendly: `config.scene_candidates` candidates are drawn at once and
the first valid one is taken; if none is valid a fixed, valid-by-construction layout (EE at the
centre, objects on a ring) is used and `Scene.fallback` is set.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax import math as brax_math
from flax import struct

from mjx_cdpr.config import OBJECT_NAMES, EnvConfig

NUM_OBJECTS = len(OBJECT_NAMES)
FALLBACK_RING_RADIUS = 0.25


@dataclasses.dataclass(frozen=True)
class SceneLayout:
    footprint_radius: np.ndarray  # (8,) XY radius of each object's footprint, m
    rest_z: np.ndarray  # (8,) z of the object body origin when resting on the table
    park_pos: np.ndarray  # (8, 3) parking position (out of every camera's view)
    base_geom_rgba: np.ndarray  # (ngeom, 4)
    jitter_group: np.ndarray  # (ngeom,) int: -1 = no jitter, else colour group id (table, each object)
    base_light_diffuse: np.ndarray  # (nlight, 3)
    base_light_dir: np.ndarray  # (nlight, 3)
    base_cam_pos: np.ndarray  # (ncam, 3)
    base_cam_quat: np.ndarray  # (ncam, 4)

    def __post_init__(self):
        for name in ("footprint_radius", "rest_z"):
            if np.shape(getattr(self, name)) != (NUM_OBJECTS,):
                raise ValueError(
                    f"SceneLayout.{name} must have shape ({NUM_OBJECTS},), got {np.shape(getattr(self, name))}"
                )
        if np.shape(self.park_pos) != (NUM_OBJECTS, 3):
            raise ValueError(f"SceneLayout.park_pos must have shape ({NUM_OBJECTS}, 3), got {np.shape(self.park_pos)}")


@struct.dataclass
class Visuals:
    geom_rgba: jax.Array
    light_diffuse: jax.Array
    light_dir: jax.Array
    cam_pos: jax.Array
    cam_quat: jax.Array


@struct.dataclass
class Scene:
    object_ids: jax.Array  # (max_objects,) int32 category ids, -1 for unused slots
    present: jax.Array  # (8,) bool
    object_pos: jax.Array  # (8, 3) every category's position (parked when absent)
    ee_start: jax.Array  # (3,)
    visuals: Visuals
    fallback: jax.Array  # bool: no candidate was valid, the fixed layout was used


def layout_from_model(mj_model: mujoco.MjModel, index) -> SceneLayout:
    """index: robot.ModelIndex of the model."""
    """Static sampler facts read off the model: object footprints/rest heights, visual fields."""
    if tuple(index.object_names) != OBJECT_NAMES:
        raise ValueError(f"model objects {index.object_names} differ from config.OBJECT_NAMES {OBJECT_NAMES}")
    jitter_group = np.full(mj_model.ngeom, -1)
    jitter_group[index.table_geom_id] = 0
    footprint = np.zeros(len(OBJECT_NAMES))
    for k, geoms in enumerate(index.object_geom_ids):
        jitter_group[geoms] = k + 1
        footprint[k] = max([index.object_radius[k]] + [footprint_radius(mj_model, g) for g in geoms])
    return SceneLayout(
        footprint_radius=footprint,
        rest_z=np.asarray(index.object_rest_z, np.float64),
        park_pos=np.asarray(index.park_positions, np.float64),
        base_geom_rgba=np.array(mj_model.geom_rgba),
        jitter_group=jitter_group,
        base_light_diffuse=np.array(mj_model.light_diffuse),
        base_light_dir=np.array(mj_model.light_dir),
        base_cam_pos=np.array(mj_model.cam_pos),
        base_cam_quat=np.array(mj_model.cam_quat),
    )


def footprint_radius(mj_model: mujoco.MjModel, geom: int) -> float:
    """XY radius about the body origin of a geom's (round-ish) footprint: centre offset + half extent; for a mesh,
    its farthest vertex (MuJoCo turns a mesh's frame to its principal axes, where the turned bounding box of a
    round footprint would overstate it by up to sqrt(2))."""
    rotation = np.zeros(9)
    mujoco.mju_quat2Mat(rotation, mj_model.geom_quat[geom])
    rotation = rotation.reshape(3, 3)
    mesh = mj_model.geom_dataid[geom]
    if mj_model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_MESH and mesh >= 0:
        start, count = mj_model.mesh_vertadr[mesh], mj_model.mesh_vertnum[mesh]
        points = mj_model.mesh_vert[start : start + count] @ rotation.T + mj_model.geom_pos[geom]
        return float(np.max(np.linalg.norm(points[:, :2], axis=1)))
    center = rotation @ mj_model.geom_aabb[geom, :3] + mj_model.geom_pos[geom]
    half = np.abs(rotation) @ mj_model.geom_aabb[geom, 3:]
    return float(np.linalg.norm(center[:2]) + np.max(half[:2]))


def scene_key(key: jax.Array, stream: int) -> jax.Array:
    return jax.random.fold_in(key, stream)


def _pairwise_ok(xy, radius, active, gap) -> jax.Array:
    distance = jnp.linalg.norm(xy[:, None, :] - xy[None, :, :], axis=-1)
    needed = radius[:, None] + radius[None, :] + gap
    both = active[:, None] & active[None, :] & ~jnp.eye(xy.shape[0], dtype=bool)
    return jnp.all(jnp.where(both, distance >= needed, True))


def _placement_ok(xy, ee_xy, radius, active, config: EnvConfig) -> jax.Array:
    in_bounds = jnp.all(jnp.abs(xy) <= config.object_xy_bound, axis=-1)
    far_from_ee = jnp.linalg.norm(xy - ee_xy, axis=-1) >= config.min_ee_distance
    per_object = jnp.all(jnp.where(active, in_bounds & far_from_ee, True))
    return per_object & _pairwise_ok(xy, radius, active, config.min_object_gap)


def _draw_candidate(key, config: EnvConfig, required_object, count):
    k_perm, k_xy, k_ee = jax.random.split(key, 3)
    order = jax.random.permutation(k_perm, NUM_OBJECTS)
    # Move the required category (if any) to slot 0 so it is always in the scene.
    slot_of_required = jnp.argmax(order == required_object)
    swapped = order.at[slot_of_required].set(order[0]).at[0].set(required_object)
    order = jnp.where(required_object >= 0, swapped, order)
    ids = order[: config.max_objects]
    active = jnp.arange(config.max_objects) < count
    xy = jax.random.uniform(
        k_xy, (config.max_objects, 2), minval=-config.object_xy_bound, maxval=config.object_xy_bound
    )
    ee_xy = jax.random.uniform(k_ee, (2,), minval=-config.ee_start_xy_bound, maxval=config.ee_start_xy_bound)
    return ids, active, xy, ee_xy


def _fallback(config: EnvConfig, required_object):
    ids = jnp.arange(config.max_objects)
    ids = jnp.where((required_object >= config.max_objects) & (ids == 0), required_object, ids)
    active = jnp.arange(config.max_objects) < config.min_objects
    angles = 2 * jnp.pi * jnp.arange(config.max_objects) / config.max_objects
    xy = FALLBACK_RING_RADIUS * jnp.stack([jnp.cos(angles), jnp.sin(angles)], axis=-1)
    return ids, active, xy, jnp.zeros(2)


def _sample_visuals(key, config: EnvConfig, layout: SceneLayout) -> Visuals:
    base = Visuals(
        geom_rgba=jnp.asarray(layout.base_geom_rgba, jnp.float32),
        light_diffuse=jnp.asarray(layout.base_light_diffuse, jnp.float32),
        light_dir=jnp.asarray(layout.base_light_dir, jnp.float32),
        cam_pos=jnp.asarray(layout.base_cam_pos, jnp.float32),
        cam_quat=jnp.asarray(layout.base_cam_quat, jnp.float32),
    )
    if not config.domain_randomization:
        return base
    k_color, k_light, k_dir, k_cpos, k_crot = jax.random.split(key, 5)
    group = jnp.asarray(layout.jitter_group)
    n_groups = int(np.max(layout.jitter_group, initial=-1)) + 1
    offsets = jax.random.uniform(
        k_color, (max(n_groups, 1), 3), minval=-config.color_jitter, maxval=config.color_jitter
    )
    geom_offset = jnp.where((group >= 0)[:, None], offsets[jnp.clip(group, 0)], 0.0)
    rgb = jnp.clip(base.geom_rgba[:, :3] + geom_offset, 0.0, 1.0)
    nlight, ncam = base.light_dir.shape[0], base.cam_pos.shape[0]
    lo, hi = config.light_intensity_range
    intensity = jax.random.uniform(k_light, (nlight, 1), minval=lo, maxval=hi)
    light_dir = base.light_dir + config.light_direction_noise * jax.random.normal(k_dir, (nlight, 3))
    light_dir = light_dir / jnp.maximum(jnp.linalg.norm(light_dir, axis=-1, keepdims=True), 1e-6)
    cam_pos = base.cam_pos + jax.random.uniform(
        k_cpos, (ncam, 3), minval=-config.camera_position_noise, maxval=config.camera_position_noise
    )
    rotvec = jax.random.uniform(
        k_crot, (ncam, 3), minval=-config.camera_rotation_noise, maxval=config.camera_rotation_noise
    )
    angle = jnp.linalg.norm(rotvec, axis=-1)
    axis = rotvec / jnp.maximum(angle, 1e-9)[:, None]
    noise_quat = jax.vmap(brax_math.quat_rot_axis)(axis, angle)
    cam_quat = jax.vmap(brax_math.quat_mul)(base.cam_quat, noise_quat)
    return Visuals(
        geom_rgba=base.geom_rgba.at[:, :3].set(rgb),
        light_diffuse=base.light_diffuse * intensity,
        light_dir=light_dir,
        cam_pos=cam_pos,
        cam_quat=cam_quat,
    )


def sample_scene(key, config: EnvConfig, layout: SceneLayout, required_object=-1) -> Scene:
    """required_object: category id that must be in the scene (traced int), -1 for none."""
    required_object = jnp.asarray(required_object, jnp.int32)
    k_candidates, k_visuals, k_count = jax.random.split(key, 3)
    radius_all = jnp.asarray(layout.footprint_radius, jnp.float32)
    # The object count is the scene's, drawn once: were each candidate to draw its own, the first placeable one
    # would favour the fewer objects that fit more easily.
    count = jax.random.randint(k_count, (), config.min_objects, config.max_objects + 1)
    ids, active, xy, ee_xy = jax.vmap(lambda k: _draw_candidate(k, config, required_object, count))(
        jax.random.split(k_candidates, config.scene_candidates)
    )
    valid = jax.vmap(lambda i, a, p, e: _placement_ok(p, e, radius_all[i], a, config))(ids, active, xy, ee_xy)
    first = jnp.argmax(valid)
    chosen = jax.tree.map(lambda x: x[first], (ids, active, xy, ee_xy))
    fallback = ~jnp.any(valid)
    ids, active, xy, ee_xy = jax.tree.map(
        lambda c, f: jnp.where(fallback, f, c), chosen, _fallback(config, required_object)
    )

    park = jnp.asarray(layout.park_pos, jnp.float32)
    rest_z = jnp.asarray(layout.rest_z, jnp.float32)
    placed = jnp.concatenate([xy, rest_z[ids][:, None]], axis=-1)
    # Unused slots scatter to an out-of-range index and are dropped.
    target_rows = jnp.where(active, ids, NUM_OBJECTS)
    object_pos = park.at[target_rows].set(placed, mode="drop")
    present = jnp.zeros(NUM_OBJECTS, bool).at[target_rows].set(True, mode="drop")
    return Scene(
        object_ids=jnp.where(active, ids, -1).astype(jnp.int32),
        present=present,
        object_pos=object_pos,
        ee_start=jnp.concatenate([ee_xy, jnp.array([config.ee_start_z])]).astype(jnp.float32),
        visuals=_sample_visuals(k_visuals, config, layout),
        fallback=fallback,
    )


def scene_is_valid(scene: Scene, config: EnvConfig, layout: SceneLayout) -> jax.Array:
    active = scene.object_ids >= 0
    ids = jnp.clip(scene.object_ids, 0)
    xy = scene.object_pos[ids, :2]
    count = jnp.sum(active)
    distinct = jnp.sum(scene.present) == count
    count_ok = (count >= config.min_objects) & (count <= config.max_objects)
    ee_ok = jnp.all(jnp.abs(scene.ee_start[:2]) <= config.ee_start_xy_bound + 1e-6)
    radius = jnp.asarray(layout.footprint_radius, jnp.float32)[ids]
    return _placement_ok(xy, scene.ee_start[:2], radius, active, config) & distinct & count_ok & ee_ok


def apply_visuals(mx, visuals: Visuals):
    return mx.replace(
        geom_rgba=visuals.geom_rgba,
        light_diffuse=visuals.light_diffuse,
        light_dir=visuals.light_dir,
        cam_pos=visuals.cam_pos,
        cam_quat=visuals.cam_quat,
    )
