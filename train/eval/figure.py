"""The paper's Figure 1: one held-out "move to <object>" rollout per object, the overview camera's last
frame with the tool's path drawn on it, as one PNG grid of a panel per object.

    object_figure(png_path, env_cfg, policy, seed, size=192, split="test") -> list of per-panel dicts

The rollout of each object is the first test-scene episode of that instruction (key fold_in(seed, i)),
not a chosen one; each panel's title says whether it succeeded.
"""

from __future__ import annotations

import pathlib

import jax
import numpy as np

from mjx_cdpr import tasks, video
from mjx_cdpr.instructions import OBJECT_NAMES


def object_figure(png_path, env_cfg, policy, seed: int, size: int = 192, split: str = "test") -> list[dict]:
    """`policy(obs, key) -> (chunk, 5)` for one world, as mjx_cdpr.video takes it. A policy that reads the
    cameras (env_cfg.render) is rolled out at its own image size, so the panels show what it saw."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    size = env_cfg.camera_size if env_cfg.render else size
    cfg = env_cfg.replace(instructions="all", camera_size=size)
    fig, axes = plt.subplots(2, 4, figsize=(16, 8.6))
    panels = []
    for k, name in enumerate(OBJECT_NAMES):
        instruction = f"move to {name}"
        key = jax.random.fold_in(jax.random.PRNGKey(seed + 7), tasks.instruction_id(instruction))
        frames, info = video.rollout_frames(cfg, key, policy=policy, instruction=instruction, split=split)
        overview = frames[-1][:, :size]
        camera = info["overview_camera"]
        path = video.project(camera, info["tool_path"], size)
        target = video.project(camera, info["target_pos"], size)
        ax = axes.flat[k]
        ax.imshow(overview)
        ax.plot(path[:, 1], path[:, 0], "-", color="yellow", lw=1.5)
        ax.plot(path[0, 1], path[0, 0], "o", color="white", ms=5)
        ax.plot(path[-1, 1], path[-1, 0], "x", color="red", ms=7, mew=2)
        ax.plot(target[1], target[0], "+", color="cyan", ms=10, mew=2)
        success = bool(info["success"] and info["success"][-1] > 0)
        ax.set_title(f"({'abcdefgh'[k]}) {name.capitalize()}: {'success' if success else 'miss'}")
        ax.axis("off")
        final = float(np.linalg.norm(info["tool_path"][-1, :2] - info["target_pos"][:2]))
        panels.append({"object": name, "success": success, "final_xy_distance_m": final})
    fig.suptitle(
        "Move to <object>, held-out test scenes: overview at the end; path of the gripper centre "
        "(yellow, from o to x), target object (+)"
    )
    fig.tight_layout()
    pathlib.Path(png_path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png_path, dpi=80)
    plt.close(fig)
    return panels
