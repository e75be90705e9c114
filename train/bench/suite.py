"""One benchmark run: the chosen parts in order on one device, each figure saved as it comes; a part that
fails is noted in the results and the others still run."""

from __future__ import annotations

import time

from train.bench.common import Sizes
from train.bench.results import Results

PARTS = ("matmul", "baseline", "physics", "render", "policy", "update", "iteration")
IMPLS = ("warp", "jax")


def run_parts(
    res: Results,
    parts,
    sizes: Sizes,
    *,
    impls=IMPLS,
    configs=(),
    config_overrides=(),
    baseline_render: bool = True,
) -> list[str]:
    """Runs `parts` (of PARTS) into `res`, then finalizes it; returns the parts that failed."""
    from mjx_cdpr.rendering import quiet_warp
    from train.bench import baseline, iteration, matmul, policy, sim

    quiet_warp()
    print(f"[bench] {res.meta['device']}: parts {','.join(parts)}; writing {res.json_path}", flush=True)
    matmul_rate = None
    failed: list[str] = []
    for part in parts:
        t0 = time.perf_counter()
        try:
            if part == "matmul":
                matmul_rate = matmul.bench_matmul(res, sizes)
            elif part == "baseline":
                baseline.bench_baseline(res, sizes, render=baseline_render)
            elif part == "physics":
                sim.bench_physics(res, sizes, impls)
            elif part == "render":
                sim.bench_render(res, sizes)
            elif part == "policy":
                policy.bench_policy(res, sizes, matmul_rate)
            elif part == "update":
                policy.bench_update(res, sizes, matmul_rate)
            elif part == "iteration":
                iteration.bench_iteration(res, sizes, matmul_rate, configs, config_overrides)
        except Exception as err:  # keep the other parts' figures; say what broke
            res.note(f"part {part} failed: {type(err).__name__}: {str(err)[:400]}")
            failed.append(part)
        print(f"[bench] part {part} took {time.perf_counter() - t0:.1f} s", flush=True)
    res.finalize()
    print(f"[bench] wrote {res.json_path} and {res.md_path}")
    return failed
