"""python -m train.cli.paired RUN_A RUN_B [--out DIR]: two runs' test tables compared episode by episode on the
same test scenes (move to <object>: first passage, within 5 cm and within 0.02 m at the end), with the exact McNemar
test. Each run folder (or eval folder) must hold eval/test_episodes.csv of the same protocol."""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

from train.eval.paired import OUTCOMES, compare, paired_markdown, read_episodes


def episodes_file(run: pathlib.Path) -> pathlib.Path:
    for path in (run, run / "test_episodes.csv", run / "eval" / "test_episodes.csv"):
        if path.is_file():
            return path
    raise FileNotFoundError(f"{run}: no eval/test_episodes.csv (the run's final test table writes it)")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m train.cli.paired", description=__doc__)
    p.add_argument("run_a", type=pathlib.Path)
    p.add_argument("run_b", type=pathlib.Path)
    p.add_argument("--out", type=pathlib.Path, default=None, help="folder for paired.md and paired.json")
    args = p.parse_args(argv)
    try:
        a, b = (read_episodes(episodes_file(run)) for run in (args.run_a, args.run_b))
        rows = [compare(a, b, outcome) for outcome in OUTCOMES]
    except (OSError, ValueError) as err:
        print(f"python -m train.cli.paired: error: {err}", file=sys.stderr)
        return 2
    text = paired_markdown(str(args.run_a), str(args.run_b), rows)
    print(text, end="")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "paired.md").write_text(text)
        (args.out / "paired.json").write_text(json.dumps({"a": str(args.run_a), "b": str(args.run_b), "rows": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
