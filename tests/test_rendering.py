"""Batch rendering (MJX-Warp) of both cameras through the env: dtype/size, scene dependence,
wrist motion, parked objects invisible, placed objects visible where the scene put them."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_cdpr import EnvConfig, video
from mjx_cdpr.rendering import BatchRenderer

N, SIZE = 4, 48


def project(cam_pos, cam_mat, fovy_deg, point, size):
    return tuple(video.project({"pos": cam_pos, "mat": cam_mat, "fovy": fovy_deg}, point, size))


def test_images_are_uint8_of_configured_size_and_differ_between_scenes(warp_env):
    state = warp_env.reset(warp_env.keys(10))
    for cam in ("overview", "wrist"):
        images = np.asarray(state.obs[f"pixels/{cam}"])
        assert images.shape == (N, SIZE, SIZE, 3) and images.dtype == np.uint8
        assert images.std() > 5  # not a blank frame
    overview = np.asarray(state.obs["pixels/overview"]).astype(np.int32)
    for i in range(N):
        for j in range(i + 1, N):
            assert np.abs(overview[i] - overview[j]).mean() > 1.0, (i, j)


def test_wrist_view_changes_when_the_ee_moves(warp_env):
    state = warp_env.reset_with(warp_env.keys(11), np.ones(N, np.int32))
    action = np.zeros((N, 8, 5), np.float32)
    action[:, :, 0] = 0.9
    moved = warp_env.step(state, jnp.asarray(action))
    assert np.all(np.asarray(moved.obs["proprio"][:, 0] - state.obs["proprio"][:, 0]) > 0.08)
    before = np.asarray(state.obs["pixels/wrist"]).astype(np.int32)
    after = np.asarray(moved.obs["pixels/wrist"]).astype(np.int32)
    changed_pixels = (np.abs(after - before).max(-1) > 1).sum(axis=(1, 2))
    assert np.all(changed_pixels >= 20), changed_pixels
    # Over the bare table the change is mostly shading; with the EE right above the target object
    # the object fills part of the wrist view.
    instructions = jnp.asarray(4 + np.array([1, 2, 5, 7]))
    scene = warp_env.reset_with(warp_env.keys(13), instructions).pipeline_state.scene
    target_xy = scene.object_pos[jnp.arange(N), instructions - 4, :2]
    above = scene.replace(ee_start=scene.ee_start.at[:, :2].set(target_xy - jnp.array([0.05, 0.0])))
    away = scene.replace(ee_start=scene.ee_start.at[:, :2].set(target_xy - jnp.array([0.05, 0.0]) * 5))
    seen = np.asarray(warp_env.reset_to(above, instructions).obs["pixels/wrist"]).astype(np.int32)
    unseen = np.asarray(warp_env.reset_to(away, instructions).obs["pixels/wrist"]).astype(np.int32)
    object_pixels = (np.abs(seen - unseen).max(-1) > 30).sum(axis=(1, 2))
    assert np.all(object_pixels >= 0.03 * SIZE * SIZE), object_pixels


def test_parked_objects_invisible_and_placed_objects_visible(warp_env):
    env = warp_env.env
    instructions = 4 + np.array([0, 2, 4, 6])
    state = warp_env.reset_with(warp_env.keys(12), instructions)
    scene = state.pipeline_state.scene
    park = jnp.asarray(env.layout.park_pos)
    # 1) Moving every parked object 40 m further away changes no pixel of either camera.
    present = scene.present[..., None]
    farther_pos = jnp.where(present, scene.object_pos, scene.object_pos + jnp.array([0, -40.0, 0]))
    farther = scene.replace(object_pos=farther_pos)
    base = warp_env.reset_to(scene, jnp.asarray(instructions))
    far = warp_env.reset_to(farther, jnp.asarray(instructions))
    for cam in ("overview", "wrist"):
        np.testing.assert_array_equal(np.asarray(base.obs[f"pixels/{cam}"]), np.asarray(far.obs[f"pixels/{cam}"]))
    # 2) Parking the target object changes the overview exactly around its projected position.
    target = instructions - 4
    rows = np.arange(N)
    parked_pos = scene.object_pos.at[rows, target].set(park[target])
    removed = warp_env.reset_to(scene.replace(object_pos=parked_pos), jnp.asarray(instructions))
    diff = (
        np.abs(
            np.asarray(base.obs["pixels/overview"]).astype(int) - np.asarray(removed.obs["pixels/overview"]).astype(int)
        ).max(-1)
        > 12
    )
    cam = env.index.overview_cam_id
    data = base.pipeline_state.data
    for w in range(N):
        assert diff[w].any(), f"object {target[w]} not visible in world {w}"
        centre = np.asarray(scene.object_pos[w, target[w]]) + np.array([0, 0, 0.03])
        row, col = project(
            np.asarray(data.cam_xpos[w, cam]),
            np.asarray(data.cam_xmat[w, cam]).reshape(3, 3),
            float(env.mj_model.cam_fovy[cam]),
            centre,
            SIZE,
        )
        changed = np.argwhere(diff[w])
        nearest = np.min(np.hypot(changed[:, 0] - row, changed[:, 1] - col))
        assert nearest <= 2.0, (w, row, col, changed.mean(0))
        assert np.hypot(*(changed.mean(0) - [row, col])) <= 4.0


def test_renderer_rejects_jax_impl_and_unknown_camera(warp_env):
    from mujoco import mjx

    with pytest.raises(ValueError, match="impl='jax'"):
        EnvConfig(impl="jax", render=True)
    m = warp_env.env.mj_model
    with pytest.raises(ValueError, match="camera 'top' not in the model"):
        BatchRenderer(m, 1, 16, ("top",))
    renderer = BatchRenderer(m, 1, 16, ("overview",))
    with pytest.raises(ValueError, match="Warp-impl model"):
        renderer.render(mjx.put_model(m, impl="jax"), None)


def test_video_rollout_writes_side_by_side_mp4(tmp_path):
    import imageio.v2 as imageio

    from mjx_cdpr import video

    cfg = EnvConfig(impl="warp", render=True, camera_size=32, episode_decisions=1)
    actions = np.zeros((1, 8, 5), np.float32)
    actions[:, :, 0] = -0.9
    path = tmp_path / "rollout.mp4"
    info = video.render_rollout(path, cfg, jax.random.PRNGKey(0), actions=actions, instruction="move left")
    assert info["frames"] == 1 + 8 and len(info["decision_rewards"]) == 1 and info["decision_rewards"][0] > 0
    frames = [frame for frame in imageio.get_reader(str(path))]
    assert len(frames) == 9 and frames[0].shape == (32, 64, 3)
    assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).max() > 8  # the robot moved
    with pytest.raises(ValueError, match="exactly one of policy= or actions="):
        video.rollout_frames(cfg, jax.random.PRNGKey(0))


def _camera_at_rest(views: str, name: str):
    """A camera's pose with the EE at its start height, from the C model (no rendering)."""
    import mujoco

    from mjx_cdpr import robot

    model, index = robot.build_model(EnvConfig(views=views))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
    return {
        "pos": data.cam_xpos[cam].copy(),
        "mat": data.cam_xmat[cam].reshape(3, 3).copy(),
        "fovy": model.cam_fovy[cam],
    }


def test_workspace_overview_puts_the_table_across_the_image():
    """views="workspace": the object area (|x|, |y| <= 0.30 m on the table top) spans most of the overview
    image in both axes; the paper's overview squeezes its depth into about a quarter of the rows."""
    size = 32
    corners = np.array([[x, y, 0.15] for x in (-0.3, 0.3) for y in (-0.3, 0.3)])
    span = {}
    for views in ("paper", "workspace"):
        pixels = video.project(_camera_at_rest(views, "overview"), corners, size)
        assert np.all((pixels >= 0) & (pixels <= size)), (views, pixels)
        span[views] = np.ptp(pixels, axis=0) / size  # (rows, cols) covered
    assert np.all(span["workspace"] >= 0.6), span
    assert span["paper"][0] <= 0.3 and span["workspace"][0] >= 2.5 * span["paper"][0], span


def test_workspace_wrist_camera_sees_objects_a_paper_wrist_camera_misses():
    """views="workspace": the wrist camera (110 deg) sees a table point 0.25 m beside the tool, the paper's
    (60 deg) does not."""
    size = 32
    for views, seen in (("paper", False), ("workspace", True)):
        camera = _camera_at_rest(views, "wrist")
        point = camera["pos"] * np.array([1, 1, 0]) + np.array([0.25, 0.0, 0.15])
        row, col = video.project(camera, point, size)
        assert (0 <= row < size and 0 <= col < size) == seen, (views, row, col)


def test_the_table_is_not_burnt_out_in_either_camera(warp_env):
    """Exposure: at nominal and randomised light intensity the wrist camera, which looks straight down at
    the table, keeps most of it below white (before the fix: a saturated table in most wrist frames). The scenes'
    objects are parked first: YCB's plate is white and 26 cm across, and fills much of a wrist view above it."""
    state = warp_env.reset(warp_env.keys(21))
    scene = state.pipeline_state.scene
    park = jnp.broadcast_to(jnp.asarray(warp_env.env.layout.park_pos, jnp.float32), scene.object_pos.shape)
    state = warp_env.reset_to(scene.replace(object_pos=park), state.pipeline_state.instruction)
    for cam in ("overview", "wrist"):
        images = np.asarray(state.obs[f"pixels/{cam}"])
        saturated = (images.max(-1) >= 250).mean(axis=(1, 2))
        assert np.all(saturated < 0.2), (cam, saturated)
