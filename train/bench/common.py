"""What every benchmark part shares: sizes per device, timing, device names, peak memory, random weights."""

from __future__ import annotations

import dataclasses
import os
import re
import time
from collections.abc import Callable
from typing import Any

POLICIES = ("tiny", "small", "openvla-7b")


@dataclasses.dataclass
class Sizes:
    worlds: tuple[int, ...]
    render_worlds: tuple[int, ...]
    image_sizes: tuple[int, ...]
    policies: tuple[str, ...]
    batch_sizes: tuple[int, ...]
    matmul_n: int
    decisions: int
    baseline_worlds: int
    baseline_seconds: float
    iteration_worlds: tuple[int, ...]  # per device
    device_counts: tuple[int, ...] = (1,)


def default_sizes(on_gpu: bool) -> Sizes:
    if on_gpu:
        return Sizes(
            worlds=(256, 1024, 4096, 8192, 16384),
            render_worlds=(1024, 4096),
            image_sizes=(64, 128, 224),
            policies=POLICIES,
            batch_sizes=(16, 64, 256),
            matmul_n=8192,
            decisions=8,
            baseline_worlds=12,
            baseline_seconds=6.0,
            iteration_worlds=(1024,),
        )
    return Sizes(
        worlds=(16, 64),
        render_worlds=(8,),
        image_sizes=(32, 64),
        policies=("tiny",),
        batch_sizes=(4, 16),
        matmul_n=1024,
        decisions=2,
        baseline_worlds=4,
        baseline_seconds=3.0,
        iteration_worlds=(8,),
    )


def device_name() -> str:
    import jax

    dev = jax.devices()[0]
    if dev.platform == "cpu":
        return f"cpu-{os.cpu_count()}core"
    return re.sub(r"[^A-Za-z0-9]+", "-", dev.device_kind).strip("-").lower()


def block(tree):
    import jax

    return jax.block_until_ready(tree)


def time_call(fn: Callable, *args, repeats: int = 3) -> tuple[float, float, Any]:
    """(compile+first-call seconds, mean seconds per later call, last output)."""
    t0 = time.perf_counter()
    out = block(fn(*args))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(repeats):
        out = block(fn(*args))
    return first, (time.perf_counter() - t0) / repeats, out


def peak_memory_gb() -> float | None:
    import jax

    stats = jax.devices()[0].memory_stats() or {}
    peak = stats.get("peak_bytes_in_use")
    return None if peak is None else peak / 2**30
