"""One recipe trained at several seeds: each run's test table side by side, and the mean.

    python bench/seed_table.py runs/cpo_s0 runs/cpo_s7 runs/cpo_s1 [--out results/<dir>/seeds]

Reads each run folder's config.json (the training and policy seeds), eval/test.json (the final test table),
aux_warmup.json (the perception warm-up's last held-out error, where the run had one) and metrics.jsonl (the
updates and the training wall time). Writes <out>.md and <out>.json where --out is given; prints the markdown.
"""

import argparse
import json
import statistics
import sys
from pathlib import Path

DIRECTIONS = ("move left", "move right", "move forward", "move backward")


def _last_record(path: Path) -> dict:
    last = {}
    for line in path.read_text().splitlines():
        if line.strip():
            last = json.loads(line)
    return last


def _init_seed(init_from: str | None) -> int | None:
    """The training seed of the run a second stage started from ("<run folder> update N"), when its config is
    still there: the seed that tells a second stage's runs apart (their own seed is the stage's)."""
    if not init_from:
        return None
    config = Path(init_from.rsplit(" update ", 1)[0]) / "config.json"
    return json.loads(config.read_text())["seed"] if config.is_file() else None


def seed_row(run: Path) -> dict:
    """The figures of one run that the table compares."""
    config = json.loads((run / "config.json").read_text())
    test = json.loads((run / "eval" / "test.json").read_text())
    objects = test["move_to_object"]
    stay = test["baselines"]["stay"]["move_to_object"] if test.get("baselines") else None
    warmup = run / "aux_warmup.json"
    warmup_error = json.loads(warmup.read_text())["curve"][-1]["held_out_error_m"] if warmup.exists() else None
    last = _last_record(run / "metrics.jsonl")
    swap = test.get("swap_control") or {}
    return {
        "run": str(run),
        "seed": config["seed"],
        "policy_seed": config["policy"]["seed"],
        "init_seed": _init_seed(test.get("init_from")),
        "checkpoint": test.get("checkpoint"),
        "directions": {name: test["per_instruction"][name]["rate"] for name in DIRECTIONS},
        "directions_at_end": {name: test["per_instruction"][name]["final"]["rate"] for name in DIRECTIONS},
        "objects": objects["rate"],
        "objects_ci95": objects["ci95"],
        "objects_episodes": objects["episodes"],
        "tight": objects["tight"]["rate"],
        "at_end": objects["final"]["rate"],
        "at_end_ci95": objects["final"].get("ci95"),
        "at_end_tight": (objects.get("final_tight") or {}).get("rate"),
        "nearest": objects["nearest_is_target"]["rate"],
        "nearest_stay_put": stay["nearest_is_target"]["rate"] if stay else None,
        "final_over_start": test["families"]["objects"]["final_over_start"],
        "swap_told": swap.get("told", {}).get("rate"),
        "swap_true_target": swap.get("true_target", {}).get("rate"),
        "swap_told_at_end": swap.get("told", {}).get("final", {}).get("rate"),
        "swap_true_at_end": swap.get("true_target", {}).get("final", {}).get("rate"),
        "warmup_error_m": warmup_error,
        "updates": last.get("update", -1) + 1,
        "wall_s": last.get("wall_time"),
    }


def _mean(rows, key):
    values = [r[key] for r in rows if r[key] is not None]
    return statistics.fmean(values) if values else None


def _pct(value):
    return "-" if value is None else f"{value:.1f}%"


def table_markdown(rows: list[dict]) -> str:
    head = [
        f"seed {r['seed']}"
        + (f" (policy {r['policy_seed']})" if r["policy_seed"] != r["seed"] else "")
        + (f", from seed {r['init_seed']}" if r.get("init_seed") is not None else "")
        for r in rows
    ]
    lines = ["| | " + " | ".join(head) + " | mean |", "|---" * (len(rows) + 2) + "|"]

    def add(label, cells, mean=""):
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {mean} |")

    add(
        "each direction (lowest of four)",
        [_pct(min(r["directions"].values())) for r in rows],
        _pct(statistics.fmean(min(r["directions"].values()) for r in rows)),
    )
    add(
        "move to <object>, first passage",
        [f"**{r['objects']:.1f}%** [{r['objects_ci95'][0]:.1f}, {r['objects_ci95'][1]:.1f}]" for r in rows],
        f"**{_pct(_mean(rows, 'objects'))}**",
    )
    add(
        "each direction at the end (lowest of four)",
        [_pct(min(r["directions_at_end"].values())) for r in rows],
        _pct(statistics.fmean(min(r["directions_at_end"].values()) for r in rows)),
    )
    add(
        "... within 5 cm at the end",
        [
            _pct(r["at_end"]) + (f" [{r['at_end_ci95'][0]:.1f}, {r['at_end_ci95'][1]:.1f}]" if r["at_end_ci95"] else "")
            for r in rows
        ],
        _pct(_mean(rows, "at_end")),
    )
    add("... within 0.02 m at the end", [_pct(r["at_end_tight"]) for r in rows], _pct(_mean(rows, "at_end_tight")))
    add("... within 0.02 m at some point", [_pct(r["tight"]) for r in rows], _pct(_mean(rows, "tight")))
    add(
        "... median final / start distance",
        [f"{r['final_over_start']:.2f}" for r in rows],
        f"{_mean(rows, 'final_over_start'):.2f}",
    )
    add(
        "ends nearest the instructed object (stay-put)",
        [f"{_pct(r['nearest'])} ({_pct(r['nearest_stay_put'])})" for r in rows],
        _pct(_mean(rows, "nearest")),
    )
    if any(r["swap_told"] is not None for r in rows):
        add(
            "told another present object: reaches the told one / the true target",
            [f"{_pct(r['swap_told'])} / {_pct(r['swap_true_target'])}" for r in rows],
            f"{_pct(_mean(rows, 'swap_told'))} / {_pct(_mean(rows, 'swap_true_target'))}",
        )
        add(
            "... at the end",
            [f"{_pct(r['swap_told_at_end'])} / {_pct(r['swap_true_at_end'])}" for r in rows],
            f"{_pct(_mean(rows, 'swap_told_at_end'))} / {_pct(_mean(rows, 'swap_true_at_end'))}",
        )
    add(
        "perception warm-up, held-out error at its end",
        ["-" if r["warmup_error_m"] is None else f"{r['warmup_error_m']:.3f} m" for r in rows],
    )
    add("updates, training wall time", [f"{r['updates']}, {r['wall_s']:.0f} s" for r in rows])
    return "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, help="writes <out>.md and <out>.json")
    args = parser.parse_args(argv)
    for run in args.runs:
        if not (run / "eval" / "test.json").is_file():
            sys.exit(f"[seed_table] error: {run}/eval/test.json not found (a finished run folder is needed)")
    rows = [seed_row(run) for run in args.runs]
    text = table_markdown(rows)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.with_suffix(".md").write_text(text)
        args.out.with_suffix(".json").write_text(json.dumps(rows, indent=1) + "\n")
    print(text, end="")


if __name__ == "__main__":
    main()
