"""python -m train.cli.curves REFERENCE_RUN OTHER_RUN... [--rtol R]: compare learning curves, update by update
(e.g. one global batch on 1, 2, 4, 8 devices); exit status 1 when they differ beyond tolerance."""

from __future__ import annotations

import argparse
import pathlib
import sys

from train.run.metrics import curve_mismatches, largest_differences


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m train.cli.curves", description=__doc__)
    p.add_argument("reference", type=pathlib.Path)
    p.add_argument("others", type=pathlib.Path, nargs="+")
    p.add_argument("--rtol", type=float, default=1e-3)
    p.add_argument("--atol", type=float, default=1e-5)
    args = p.parse_args(argv)
    for run in [args.reference, *args.others]:
        if not (run if run.suffix == ".jsonl" else run / "metrics.jsonl").exists():
            p.error(f"{run}: no metrics.jsonl")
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


if __name__ == "__main__":
    sys.exit(main())
