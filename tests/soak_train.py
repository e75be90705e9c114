"""One training process of the soak test (tests/test_soak.py), meant to be killed with SIGKILL and re-run.

    python tests/soak_train.py RUN_DIR [--save-delay SECONDS]

Trains (or resumes) the soak's fixed run in RUN_DIR: the tiny policy on the pure-JAX stand-in env
(tests/train_pointmass.py), a checkpoint after every update, TensorBoard on, no final test table.
`--save-delay` holds each save for that long after its files are written and before orbax renames its
`*.orbax-checkpoint-tmp*` folder into place, so that a kill lands mid-save reliably. Prints
`soak: done` on a finished run; Ctrl-C stops it as mjx-cdpr-train stops (train.cli.common.run_cli).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from conftest import train_test_config  # noqa: E402  (sets the test session's XLA flags and compile cache)
from train_pointmass import PointMassEnv  # noqa: E402

NUM_UPDATES = 10


def cache_every_compile():
    """Each process builds the same model: cache even its sub-second init programs, so a restart takes seconds."""
    import jax

    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


def soak_config(run_dir):
    return train_test_config(
        run_dir,
        num_updates=NUM_UPDATES,
        num_worlds=8,
        ppo={"lr": 1e-3},
        checkpoint={"every": 1, "keep": 2},
    )


def hold_saves(seconds: float):
    """Sleeps in every save between writing its files and renaming its temporary folder."""
    from orbax.checkpoint._src.handlers import composite_checkpoint_handler as composite

    finalize = composite.CompositeCheckpointHandler.finalize

    def slow_finalize(self, directory):
        time.sleep(seconds)
        return finalize(self, directory)

    composite.CompositeCheckpointHandler.finalize = slow_finalize


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("run_dir")
    p.add_argument("--save-delay", type=float, default=0.0)
    args = p.parse_args(argv)
    cache_every_compile()
    if args.save_delay > 0:
        hold_saves(args.save_delay)
    from train.cli.common import run_cli
    from train.run.loop import fit

    def train(args):
        fit(soak_config(args.run_dir), resume=True, quiet=True, base_env_factory=PointMassEnv, final_eval=False)
        print("soak: done", flush=True)

    run_cli(train, args, (), prog="soak")  # as the commands run (Ctrl-C: one line, exit status 130)


if __name__ == "__main__":
    main()
