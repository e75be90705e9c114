"""Batch rendering of the overview and wrist cameras through MJX-Warp's renderer.

API:
    CAMERAS                            ("overview", "wrist"), config.CAMERAS: the cameras the env renders.
    BatchRenderer(mj_model, num_worlds, camera_size, camera_names, devices=None)
        .render(mx, data) -> (dict name -> uint8 (H, W, 3), data)
            Call on one world's (mx, data) inside `jax.vmap` over exactly `num_worlds` worlds
            (or directly on data with a leading world axis of that size). The returned data
            must be passed on: it carries the token that keeps renderer calls ordered.

Requirements: `mx`/`data` must be Warp-impl (`mjx.put_model(..., impl="warp")`); the renderer
reads geometry poses from Warp data, so rendering a JAX-impl simulation is not supported (use
impl="warp"). Per-world visual randomisation works by batching model fields the renderer reads
(geom_rgba, light_*, cam_*) along the world axis, e.g. `mx.replace(geom_rgba=...)` inside vmap.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import os
import sys
from collections.abc import Sequence

import warp


@functools.cache
def _cuda_driver_loads() -> bool:
    """Whether the NVIDIA CUDA driver library loads (the one Warp's native init looks for)."""
    for name in ("nvcuda.dll",) if sys.platform == "win32" else ("libcuda.so", "libcuda.so.1"):
        try:
            ctypes.CDLL(name)
        except OSError:
            continue
        return True
    return False


@contextlib.contextmanager
def _native_stderr_muted():
    """File descriptor 2 goes to the null device (native code's fprintf(stderr) included), then comes back."""
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def quiet_warp() -> None:
    """Keep Warp to warnings: it otherwise logs an init banner and a line per kernel module it loads. Where the
    CUDA driver does not load (a CPU machine), Warp's runtime is started here with native stderr muted: its init
    prints "Could not find or load the NVIDIA CUDA driver" there, which on the CPU is no news."""
    warp.config.log_level = warp.LOG_WARNING
    if not _cuda_driver_loads():
        with _native_stderr_muted():
            warp.init()


quiet_warp()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
from mujoco import mjx  # noqa: E402
from mujoco.mjx._src import render_util  # noqa: E402

from mjx_cdpr.config import CAMERAS  # noqa: E402, F401 -- the env and the video writer take it from here


class BatchRenderer:
    def __init__(
        self,
        mj_model: mujoco.MjModel,
        num_worlds: int,
        camera_size: int,
        camera_names: Sequence[str],
        devices: Sequence[str] | None = None,
    ):
        if num_worlds < 1:
            raise ValueError(f"num_worlds={num_worlds} must be >= 1")
        ids = []
        for name in camera_names:
            cam_id = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_CAMERA, name)
            if cam_id < 0:
                known = [mj_model.camera(i).name for i in range(mj_model.ncam)]
                raise ValueError(f"camera {name!r} not in the model (cameras: {known})")
            ids.append(cam_id)
        self.camera_ids = dict(zip(camera_names, ids))
        self.num_worlds = num_worlds
        self.camera_size = camera_size
        wanted = [i in ids for i in range(mj_model.ncam)]
        self.context = mjx.create_render_context(
            mjm=mj_model,
            nworld=num_worlds,
            devices=list(devices) if devices else None,
            cam_res=(camera_size, camera_size),
            use_textures=False,
            use_shadows=False,
            render_rgb=wanted,
            render_depth=[False] * mj_model.ncam,
            enabled_geom_groups=[0, 1, 2],
        )
        quiet_warp()

    def render(self, mx: mjx.Model, data: mjx.Data) -> tuple[dict[str, jax.Array], mjx.Data]:
        if getattr(mx, "impl", None) != mjx.Impl.WARP:
            raise ValueError(f"BatchRenderer needs a Warp-impl model (impl='warp'), got impl={mx.impl}")
        context = self.context.pytree()
        data = mjx.refit_bvh(mx, data, context)
        pixels, _, data = mjx.render(mx, data, context)
        images = {}
        for name, cam_id in self.camera_ids.items():
            rgb = render_util.get_rgb(context, cam_id, pixels)
            images[name] = jnp.round(rgb * 255.0).astype(jnp.uint8)
        return images, data
