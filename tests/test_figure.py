"""Figure 1 (train/eval/figure.py) without the simulator: the rollout is stood in for."""

import numpy as np
import pytest

from mjx_cdpr import EnvConfig, video
from train.eval import figure


@pytest.mark.parametrize("render", [True, False])
def test_figure_rolls_out_a_pixel_policy_at_the_size_it_reads(tmp_path, monkeypatch, render):
    """`mjx-cdpr-eval --figure` on a pixel run rendered 192 px frames into a 32 px policy, which refused them:
    a policy that reads the cameras must be rolled out at its own image size."""
    sizes = []

    def rollout_frames(cfg, key, *, policy, instruction, split):
        sizes.append(cfg.camera_size)
        frame = np.zeros((cfg.camera_size, 2 * cfg.camera_size, 3), np.uint8)
        camera = {"pos": np.zeros(3), "mat": np.eye(3), "fovy": 45.0}
        info = {"overview_camera": camera, "tool_path": np.zeros((2, 3)), "target_pos": np.ones(3), "success": [0.0]}
        return [frame], info

    monkeypatch.setattr(video, "rollout_frames", rollout_frames)
    monkeypatch.setattr(video, "project", lambda camera, pos, size: np.zeros(np.shape(pos)[:-1] + (2,)))
    cfg = EnvConfig(impl="warp", render=render, camera_size=32)
    panels = figure.object_figure(tmp_path / "figure1.png", cfg, policy=None, seed=0)
    assert sizes == [32 if render else 192] * 8 and len(panels) == 8
    assert (tmp_path / "figure1.png").stat().st_size > 1000
