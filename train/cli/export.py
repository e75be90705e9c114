"""mjx-cdpr-export: a trained run's policy in the public OpenVLA-OFT layout, for the PyTorch stack.

    mjx-cdpr-export --run runs/gpu_ppo [--checkpoint best|latest|STEP] --out exported/gpu_ppo
                    [--max-shard-size 7GB]

Errors (no such run, no checkpoint, a non-empty or unwritable --out) are one line on stderr, exit status 1 (a
usage mistake, e.g. no --out: one line, exit status 2).
"""

from __future__ import annotations

import argparse
import sys

from train.cli.common import OneLineParser, path_option, run_cli
from train.run import export


def parse_args(argv):
    p = OneLineParser(
        prog="mjx-cdpr-export",
        description=__doc__ + "\n" + export.__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--run", required=True, help="run directory written by mjx-cdpr-train")
    p.add_argument("--checkpoint", default="best", help="best (selected on validation scenes), latest, or a step")
    p.add_argument("--out", required=True, help="new or empty folder to write the export into")
    p.add_argument("--max-shard-size", default=export.DEFAULT_MAX_SHARD, help="largest safetensors shard (default 7GB)")
    p.add_argument("--debug", action="store_true", help="show tracebacks instead of one-line errors")
    return p.parse_args(argv)


def run(args) -> int:
    export.parse_size(args.max_shard_size)  # a bad size fails before the model is built
    info = export.export_run(
        path_option("--run", args.run), path_option("--out", args.out), args.checkpoint, args.max_shard_size
    )
    print(
        f"[mjx-cdpr-export] {args.run} ({info['checkpoint']}) -> {args.out}: "
        f"{info['shards']} safetensors shard(s), {', '.join(info['side_files'])}, dataset_statistics.json "
        f"(unnorm_key {export.UNNORM_KEY!r}); load it back with policy.pretrained={args.out}"
    )
    return 0


def main(argv=None):
    from train.run.config import ConfigError

    args = parse_args(sys.argv[1:] if argv is None else argv)
    errors = (export.ExportError, ConfigError, FileNotFoundError, ValueError, KeyError)
    return run_cli(run, args, errors, prog="mjx-cdpr-export")


if __name__ == "__main__":
    sys.exit(main())
