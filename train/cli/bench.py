"""mjx-cdpr-bench: the benchmark's command line. The benchmark is train.bench, each part its own module."""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import sys
from collections.abc import Callable
from pathlib import Path

import train.bench
from train.bench.common import POLICIES, default_sizes, device_name
from train.bench.results import Results, combine
from train.bench.suite import IMPLS, PARTS
from train.cli.common import OneLineParser, path_option
from train.run.rundir import cannot_write


def _ints(text: str) -> tuple[int, ...]:
    try:
        values = tuple(int(v) for v in text.split(",") if v)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"expected positive integers, got {text!r}")
    return values


def _choices(allowed: tuple[str, ...]) -> Callable[[str], tuple[str, ...]]:
    def parse(text: str) -> tuple[str, ...]:
        values = tuple(v for v in text.split(",") if v)
        unknown = [v for v in values if v not in allowed]
        if unknown or not values:
            raise argparse.ArgumentTypeError(f"unknown {unknown or text!r}; choose from {', '.join(allowed)}")
        return values

    return parse


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = OneLineParser(
        prog="mjx-cdpr-bench",
        description=__doc__ + "\n\n" + (train.bench.__doc__ or ""),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--parts", type=_choices(PARTS), default=PARTS, help=f"comma list of {PARTS}")
    p.add_argument("--impls", type=_choices(IMPLS), default=IMPLS)
    p.add_argument("--worlds", type=_ints, help="world counts for physics")
    p.add_argument(
        "--iteration-configs",
        help="comma list of training configs (names or .yaml paths) whose iteration to time "
        "(default on a GPU: gpu, gpu_grpo and bench/configs/gpu-2026-12-13.yaml)",
    )
    p.add_argument(
        "--devices",
        type=_ints,
        help="device counts for the iteration's data-parallel scaling (default: 1); each runs the config's "
        "worlds on every device",
    )
    p.add_argument("--render-worlds", type=_ints, help="world counts for rendering")
    p.add_argument("--image-sizes", type=_ints, help="camera resolutions (px)")
    p.add_argument("--policies", type=_choices(POLICIES), help="policy configs")
    p.add_argument("--batch-sizes", type=_ints, help="policy/update batch sizes")
    p.add_argument("--decisions", type=_ints, help="decisions per timed call (scan length)")
    p.add_argument("--out", default="bench/results", help="output folder")
    p.add_argument("--tag", default="", help="suffix for the output file names (letters, digits, '.', '_', '-')")
    p.add_argument(
        "--combine",
        type=Path,
        nargs="+",
        metavar="JSON",
        help="merge saved result files of one device (e.g. a run and its baseline) into one table",
    )
    p.add_argument(
        "--no-baseline-render",
        action="store_true",
        help="baseline: step C MuJoCo only, skip the mujoco.Renderer (OpenGL) frames",
    )
    p.add_argument("overrides", nargs="*", help="dotted overrides for the iteration's configs (key=value)")
    return p.parse_intermixed_args(argv)


def _check_inputs(args) -> None:
    """The bad inputs that would otherwise surface only inside a part (after minutes of other parts)."""
    try:
        args.out = path_option("--out", args.out)
    except ValueError as err:
        raise SystemExit(f"error: {err}") from None
    why = cannot_write(args.out)
    if why:
        raise SystemExit(f"error: --out {args.out} {why}")
    if args.tag and not re.fullmatch(r"[\w.-]+", args.tag, re.ASCII):
        raise SystemExit(f"error: --tag {args.tag!r} is invalid: must be letters, digits, '.', '_' or '-' (no '/')")
    for path in args.combine or ():
        if not path.is_file():
            raise SystemExit(f"error: --combine {path}: no such file (give result .json files of mjx-cdpr-bench)")
        try:
            payload = json.loads(path.read_text())
        except (OSError, ValueError) as err:
            raise SystemExit(f"error: --combine {path}: not a readable JSON file ({err})") from None
        if not isinstance(payload, dict) or not {"meta", "results", "notes"} <= set(payload):
            raise SystemExit(f"error: --combine {path}: not a mjx-cdpr-bench result file (no meta/results/notes)")
    if args.overrides and "iteration" not in args.parts:
        raise SystemExit(
            f"error: overrides {list(args.overrides)} apply to the iteration part only: add --parts ...,iteration"
        )


def _check_iteration_configs(configs, overrides) -> None:
    from train.run.config import ConfigError, load_config

    for name in configs:
        try:
            load_config(name, overrides)
        except ConfigError as err:
            raise SystemExit(f"error: --iteration-configs {name}: {err}") from None


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    _check_inputs(args)
    if args.combine:
        res = combine(args.combine, args.out, args.tag)
        print(f"[bench] wrote {res.json_path} and {res.md_path}")
        return 0
    import jax

    from train.bench import iteration, suite

    on_gpu = jax.devices()[0].platform == "gpu"
    sizes = default_sizes(on_gpu)
    overrides = {
        "worlds": args.worlds,
        "render_worlds": args.render_worlds,
        "image_sizes": args.image_sizes,
        "policies": args.policies,
        "batch_sizes": args.batch_sizes,
        "decisions": args.decisions[0] if args.decisions else None,
        "device_counts": args.devices,
    }
    if max(args.devices or (1,)) > jax.device_count():
        raise SystemExit(
            f"error: --devices {','.join(map(str, args.devices))}: this process sees {jax.device_count()} "
            f"device(s): give counts from 1 to {jax.device_count()}"
        )
    sizes = dataclasses.replace(sizes, **{k: v for k, v in overrides.items() if v is not None})
    if args.iteration_configs:
        configs = tuple(c for c in args.iteration_configs.split(",") if c)
    else:
        configs = iteration.GPU_CONFIGS if on_gpu else ("cpu",)
    config_overrides = tuple(args.overrides) or (() if on_gpu else iteration.CPU_OVERRIDES)
    if "iteration" in args.parts:
        _check_iteration_configs(configs, config_overrides)
    failed = suite.run_parts(
        Results(args.out, device_name(), args.tag),
        args.parts,
        sizes,
        impls=args.impls,
        configs=configs,
        config_overrides=config_overrides,
        baseline_render=not args.no_baseline_render,
    )
    if failed:
        print(f"[bench] parts that failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
