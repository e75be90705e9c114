"""Render one world's rollout to an mp4, overview and wrist views side by side.

API:
    rollout_frames(config, key, *, policy=None, actions=None, instruction=None, split="test")
        -> (frames uint8 (T, H, 2W, 3), info dict with per-decision rewards/success)
        policy(obs, key) -> (chunk, 5) action chunk for one world (obs as in Contract 1), or
        actions: array (decisions, chunk, 5). One frame per sub-action (the chunk is replayed one
        sub-action at a time: same physics as a chunked step, since sub-actions run in sequence).
    write_mp4(path, frames, fps=None)   fps defaults to 1 / ctrl_dt (real time).
    render_rollout(path, config, key, **kw) -> info   both of the above.
"""

from __future__ import annotations

import functools

import imageio.v2 as imageio
import jax
import jax.numpy as jnp
import numpy as np

from mjx_cdpr.config import ACTION_DIM, EnvConfig
from mjx_cdpr.env import CDPREnv
from mjx_cdpr.rendering import CAMERAS


def _side_by_side(obs) -> np.ndarray:
    return np.concatenate([np.asarray(obs[f"pixels/{name}"][0]) for name in CAMERAS], axis=1)


@functools.lru_cache(maxsize=2)
def _one_world_env(config: EnvConfig, split: str):
    """A one-world rendering env and its jitted reset / reset_with / step on `split`'s scenes, built once
    per config (the validator renders several episodes per instruction)."""
    env = CDPREnv(config, num_worlds=1)
    stream = config.stream_of(split)
    reset = jax.jit(jax.vmap(lambda k: env.reset(k, stream=stream)))
    reset_with = jax.jit(jax.vmap(lambda k, i: env.reset_with(k, i, stream=stream)))
    return env, reset, reset_with, jax.jit(jax.vmap(env.step))


def rollout_frames(config: EnvConfig, key, *, policy=None, actions=None, instruction=None, split: str = "test"):
    if (policy is None) == (actions is None):
        raise ValueError("rollout_frames needs exactly one of policy= or actions=")
    chunk = config.chunk
    if actions is not None:
        actions = np.asarray(actions, np.float32)
        if actions.ndim != 3 or actions.shape[1:] != (chunk, ACTION_DIM):
            raise ValueError(f"actions shape {actions.shape} must be (decisions, {chunk}, {ACTION_DIM})")
    env, reset, reset_with, step = _one_world_env(config.replace(chunk=1, render=True, impl="warp"), split)
    key_reset, key_policy = jax.random.split(key)
    if instruction is None:
        state = reset(key_reset[None])
    else:
        state = reset_with(key_reset[None], jnp.asarray([env.instruction_index(instruction)], jnp.int32))
    frames, rewards, successes = [_side_by_side(state.obs)], [], []
    path = [np.asarray(state.info["privileged"]["tool_pos"][0])]
    decisions = config.episode_decisions if actions is None else len(actions)
    for t in range(decisions):
        if actions is not None:
            chunk_actions = actions[t]
        else:
            one_obs = jax.tree.map(lambda x: x[0], state.obs)
            chunk_actions = np.asarray(policy(one_obs, jax.random.fold_in(key_policy, t)), np.float32)
            chunk_actions = chunk_actions.reshape(chunk, ACTION_DIM)
        decision_reward = 0.0
        for sub in chunk_actions:
            state = step(state, jnp.asarray(sub)[None, None])
            frames.append(_side_by_side(state.obs))
            path.append(np.asarray(state.info["privileged"]["tool_pos"][0]))
            decision_reward += float(state.reward[0])
            if float(state.done[0]) > 0:
                break
        rewards.append(decision_reward)
        successes.append(float(state.info["success"][0]))
        if successes[-1] > 0:
            break
    priv = jax.tree.map(lambda x: np.asarray(x[0]), state.info["privileged"])
    cam = env.index.overview_cam_id
    data = state.pipeline_state.data
    overview = {
        "pos": np.asarray(data.cam_xpos[0, cam]),
        "mat": np.asarray(data.cam_xmat[0, cam]).reshape(3, 3),
        "fovy": float(env.mj_model.cam_fovy[cam]),
    }
    info = {
        "decision_rewards": rewards,
        "success": successes,
        "tool_path": np.stack(path),
        "target_pos": priv["target_pos"],
        "object_pos": priv["object_pos"],
        "object_ids": priv["object_ids"],
        "overview_camera": overview,
    }
    return np.stack(frames), info


def project(camera: dict, points, size: int) -> np.ndarray:
    """Pixel (row, col) of world points (..., 3) in a square `size` image of a camera (pos, mat, fovy)."""
    local = (np.asarray(points) - camera["pos"]) @ camera["mat"]  # camera looks along -z, x right, y up
    focal = (size / 2) / np.tan(np.deg2rad(camera["fovy"]) / 2)
    col = size / 2 + focal * local[..., 0] / -local[..., 2]
    row = size / 2 - focal * local[..., 1] / -local[..., 2]
    return np.stack([row, col], axis=-1)


def write_mp4(path, frames: np.ndarray, fps: float) -> None:
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
        raise ValueError(f"frames must be uint8 (T, H, W, 3), got {frames.dtype} {frames.shape}")
    imageio.mimwrite(str(path), list(frames), fps=fps, codec="libx264", macro_block_size=1)


def render_rollout(path, config: EnvConfig, key, **kwargs) -> dict:
    frames, info = rollout_frames(config, key, **kwargs)
    write_mp4(path, frames, fps=1.0 / config.ctrl_dt)
    return dict(info, frames=len(frames))
