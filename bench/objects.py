"""The objects' asset sets ("scans": YCB scans, "proxies": hand-made meshes; EnvConfig.objects) side by side.

    python bench/objects.py pictures [OUT_DIR]      # docs/objects-overview.png, docs/objects-wrist.png
    python bench/objects.py render [OUT_FILE] [--worlds N] [--sizes 32,64,128] [--repeats R]

pictures: all eight objects on the table in one scene (no domain randomisation), the EE high above their middle (0.6 m),
rendered by the batch renderer at 256 px; each PNG holds one camera, the scans on the left and the proxies on the
right.

render: the batch renderer's camera frames/s (both cameras in one call, as the env renders them) for each asset set
and image size, in one process: N worlds (default 8) of sampled training scenes (the env's reset, domain
randomisation on), the jitted render call timed after its compile, the two asset sets interleaved over R rounds
(median of each), so that a machine shared with other work slows both alike. Prints a table and writes OUT_FILE
(JSON) with the scans/proxies ratio of each size.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import platform
import statistics
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from mjx_cdpr import EnvConfig, scenes  # noqa: E402
from mjx_cdpr.batched import BatchedEnv  # noqa: E402
from mjx_cdpr.config import CAMERAS, OBJECT_NAMES, OBJECT_SETS, image_key  # noqa: E402

SETS = tuple(OBJECT_SETS)  # ("scans", "proxies")
# Body-origin x/y of the eight objects (OBJECT_NAMES order) for the pictures: apart by their footprints, all
# inside the wrist camera's view from 0.6 m.
PICTURE_XY = {
    "apple": (0.08, -0.12),
    "baseball": (0.2, -0.12),
    "bowl": (-0.15, 0.13),
    "cup": (-0.04, -0.1),
    "mug": (-0.17, -0.08),
    "peach": (-0.05, 0.03),
    "pear": (0.3, -0.02),
    "plate": (0.12, 0.1),
}
PICTURE_EE = (0.06, 0.03, 0.6)  # above the middle of the layout


def picture(objects: str, size: int) -> dict[str, np.ndarray]:
    """Both cameras' images (H, W, 3) of the eight objects of the set ``objects``."""
    n = len(OBJECT_NAMES)
    config = EnvConfig(
        objects=objects, camera_size=size, min_objects=n, max_objects=n, domain_randomization=False, ee_start_z=0.6
    )
    batched = BatchedEnv(config, 1)
    env = batched.base
    scene = scenes.sample_scene(jax.random.PRNGKey(0), config, env.layout)
    pos = np.array([[*PICTURE_XY[name], env.layout.rest_z[k]] for k, name in enumerate(OBJECT_NAMES)])
    scene = scene.replace(
        object_ids=jnp.arange(n, dtype=jnp.int32),
        present=jnp.ones(n, bool),
        object_pos=jnp.asarray(pos, jnp.float32),
        ee_start=jnp.asarray(PICTURE_EE, jnp.float32),
    )
    assert bool(scenes.scene_is_valid(scene, config.replace(min_ee_distance=0.0, min_object_gap=0.0), env.layout))
    batch = jax.tree.map(lambda x: x[None], scene)
    state = jax.jit(jax.vmap(env.reset_to))(batch, jnp.zeros(1, jnp.int32))
    return {camera: np.asarray(state.obs[image_key(camera)][0]) for camera in CAMERAS}


def pictures(out_dir: pathlib.Path, size: int = 256) -> None:
    import imageio.v3 as iio

    images = {objects: picture(objects, size) for objects in SETS}
    out_dir.mkdir(parents=True, exist_ok=True)
    gap = np.full((size, 4, 3), 255, np.uint8)
    for camera in CAMERAS:
        path = out_dir / f"objects-{camera}.png"
        iio.imwrite(path, np.concatenate([images["scans"][camera], gap, images["proxies"][camera]], axis=1))
        print(f"wrote {path}")


def _render_fn(objects: str, size: int, worlds: int):
    """(jitted render of both cameras over the batch, its inputs) for sampled scenes of the set ``objects``."""
    config = EnvConfig(objects=objects, camera_size=size)
    batched = BatchedEnv(config, worlds)
    env = batched.base
    state = jax.jit(batched.reset)(jax.random.split(jax.random.PRNGKey(0), worlds))
    ps = state.pipeline_state

    @jax.jit
    @jax.vmap
    def render(visuals, data):  # per-world domain randomisation, as in the env
        return env.renderer.render(scenes.apply_visuals(env.mx, visuals), data)

    triangles = int(sum(env.mj_model.mesh_facenum[env.mj_model.geom_dataid[g]] for g in env.index.object_main_geom_ids))
    return render, (ps.scene.visuals, ps.data), triangles


def _seconds(fn, args, calls: int = 3) -> float:
    t0 = time.perf_counter()
    for _ in range(calls):
        jax.block_until_ready(fn(*args)[0])
    return (time.perf_counter() - t0) / calls


def render_bench(out: pathlib.Path | None, worlds: int, sizes: tuple[int, ...], repeats: int) -> dict:
    rows = []
    for size in sizes:
        fns, compile_s, tris = {}, {}, {}
        for objects in SETS:
            fn, args, tris[objects] = _render_fn(objects, size, worlds)
            t0 = time.perf_counter()
            jax.block_until_ready(fn(*args)[0])
            compile_s[objects] = time.perf_counter() - t0
            fns[objects] = (fn, args)
        times = {objects: [] for objects in SETS}
        for _ in range(repeats):  # interleaved: the sets share whatever else the machine is doing
            for objects in SETS:
                times[objects].append(_seconds(*fns[objects]))
        fps = {objects: 2 * worlds / statistics.median(times[objects]) for objects in SETS}
        row = dict(image_size=size, worlds=worlds, ratio_scans_vs_proxies=fps["scans"] / fps["proxies"])
        for objects in SETS:
            row[objects] = dict(
                camera_frames_per_s=fps[objects],
                seconds_per_call=sorted(times[objects]),
                compile_s=compile_s[objects],
                object_mesh_triangles=tris[objects],
            )
        rows.append(row)
        print(
            f"{size:4d} px, {worlds} worlds: scans {fps['scans']:8.1f}  proxies {fps['proxies']:8.1f} camera frames/s"
            f"  (scans/proxies {row['ratio_scans_vs_proxies']:.3f})",
            flush=True,
        )
    result = dict(
        what="batch renderer camera frames/s (overview + wrist in one call), per asset set",
        device=str(jax.devices()[0]),
        machine=platform.processor() or platform.machine(),
        repeats=repeats,
        rows=rows,
    )
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(result, indent=1) + "\n")
        print(f"wrote {out}")
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    pics = sub.add_parser("pictures")
    pics.add_argument("out_dir", nargs="?", type=pathlib.Path, default=ROOT / "docs")
    bench = sub.add_parser("render")
    bench.add_argument("out", nargs="?", type=pathlib.Path, default=None)
    bench.add_argument("--worlds", type=int, default=8)
    bench.add_argument("--sizes", default="32,64,128")
    bench.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    if args.command == "pictures":
        pictures(args.out_dir)
    else:
        render_bench(args.out, args.worlds, tuple(int(s) for s in args.sizes.split(",")), args.repeats)


if __name__ == "__main__":
    main()
