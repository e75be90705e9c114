"""The card's real bf16 matrix rate: the denominator of model FLOPs utilisation.

One n^3 product is a few milliseconds, so dispatch and the first call's set-up would flatter nothing but
deflate the rate (the earlier one-call-per-product timing read 566-588 TFLOP/s on cards that do 770-800).
Here `chain` dependent products run inside one compiled loop on random data, after warm-up runs, and
the median of several timed runs is taken.
"""

from __future__ import annotations

import time

from train.bench.common import Sizes, block
from train.bench.results import Results

CHAIN = 16  # dependent products per timed call
WARMUP, REPEATS = 2, 5


def bench_matmul(res: Results, sizes: Sizes) -> float:
    import jax
    import jax.numpy as jnp
    import numpy as np

    n = sizes.matmul_n
    a = jax.random.normal(jax.random.key(0), (n, n), jnp.bfloat16)
    # Scaled so that repeated products keep unit-size entries (no overflow to inf along the chain).
    b = (jax.random.normal(jax.random.key(1), (n, n), jnp.float32) / np.sqrt(n)).astype(jnp.bfloat16)

    @jax.jit
    def chain(x, y):
        return jax.lax.fori_loop(0, CHAIN, lambda _, acc: acc @ y, x)

    for _ in range(WARMUP + 1):  # compile, then warm the clocks
        block(chain(a, b))
    times = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        block(chain(a, b))
        times.append(time.perf_counter() - t0)
    seconds = float(np.median(times)) / CHAIN
    rate = 2 * n**3 / seconds
    res.add(
        "matmul",
        f"bf16 {n}^3 matmul",
        rate / 1e12,
        "TFLOP/s",
        n=n,
        chain=CHAIN,
        repeats=REPEATS,
        spread=float((max(times) - min(times)) / np.median(times)),
    )
    return rate
