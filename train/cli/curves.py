"""mjx-cdpr-curves REFERENCE_RUN OTHER_RUN... [--rtol R] [--atol A]: compare learning curves, update by update
(e.g. one global batch on 1, 2, 4, 8 devices); exit status 1 when they differ beyond tolerance."""

from __future__ import annotations

import argparse
import pathlib
import sys

from train.cli.common import OneLineParser, run_cli


def non_negative_float(text: str) -> float:
    """An argparse type: a finite float >= 0 (a tolerance)."""
    import math

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid float value: {text!r}") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"{text} is invalid: must be a finite number >= 0")
    return value


def parse_args(argv):
    p = OneLineParser(prog="mjx-cdpr-curves", description=__doc__)
    p.add_argument("reference", type=pathlib.Path, help="a run folder or its metrics.jsonl")
    p.add_argument("others", type=pathlib.Path, nargs="+")
    p.add_argument("--rtol", type=non_negative_float, default=1e-3)
    p.add_argument("--atol", type=non_negative_float, default=1e-5)
    p.add_argument("--debug", action="store_true", help="show tracebacks instead of one-line errors")
    return p.parse_args(argv)


def run(args) -> int:
    from train.run.metrics import curve_mismatches, largest_differences

    for run_path in [args.reference, *args.others]:
        if not (run_path if run_path.suffix == ".jsonl" else run_path / "metrics.jsonl").is_file():
            raise FileNotFoundError(f"{run_path}: no metrics.jsonl")
    problems = curve_mismatches(args.reference, args.others, rtol=args.rtol, atol=args.atol)
    for other in args.others:
        diffs = largest_differences(args.reference, other)
        print(f"{other}: largest relative difference " + ", ".join(f"{k} {v:.2e}" for k, v in diffs.items()))
    for line in problems:
        print(line)
    print(
        f"{len(args.others)} run(s) vs {args.reference}: "
        + ("curves agree" if not problems else f"{len(problems)} mismatch(es)")
    )
    return 1 if problems else 0


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    return run_cli(run, args, (OSError, ValueError, KeyError, TypeError), prog="mjx-cdpr-curves")


if __name__ == "__main__":
    sys.exit(main())
