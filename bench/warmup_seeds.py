"""The trainer's perception warm-up at several training seeds, without the RL that follows it.

Each seed builds the run's Trainer (`seed` and `policy.seed` set to it) and runs `Trainer.aux_warm_up`: the same
scene pools, steps, batch and learning rate as `mjx-cdpr-train CONFIG seed=S policy.seed=S`, so the curve is the
one that run's warm-up gives. Used to tell whether a warm-up recipe holds on every seed before RL is spent on it.

  python bench/warmup_seeds.py [config] [dotted overrides] --seeds 0 7 11 [--out curves.json]
"""

import argparse
import json
import sys
import time
from pathlib import Path

from train.run.config import ConfigError, load_config
from train.run.trainer import Trainer


def main(argv=None):
    p = argparse.ArgumentParser(
        prog="warmup_seeds", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("items", nargs="*", help="[config name] then dotted overrides")
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--out", type=Path)
    args = p.parse_args(argv)
    name, overrides = "cpu_pixels_objects", list(args.items)
    if overrides and "=" not in overrides[0]:
        name = overrides.pop(0)
    results = {"config": name, "overrides": overrides, "seeds": {}}
    for seed in args.seeds:
        try:
            cfg = load_config(name, overrides + [f"seed={seed}", f"policy.seed={seed}"])
            if cfg.stage_section.aux_warmup_steps <= 0:
                raise ConfigError(f"config {name}: {cfg.stage}.aux_warmup_steps is 0, there is no warm-up to run")
        except ConfigError as err:
            sys.exit(f"error: {err}")
        start = time.perf_counter()
        curve = Trainer(cfg).aux_warm_up(log=lambda line: print(f"[seed {seed}] {line}", flush=True))
        results["seeds"][str(seed)] = {"curve": curve, "seconds": round(time.perf_counter() - start, 1)}
        if args.out:  # after every seed: a stopped sweep keeps what it measured
            args.out.write_text(json.dumps(results, indent=1) + "\n")
    for seed, row in results["seeds"].items():
        print(f"[warmup_seeds] seed {seed}: held-out {row['curve'][-1]['held_out_error_m']:.3f} m ({row['seconds']} s)")


if __name__ == "__main__":
    main()
