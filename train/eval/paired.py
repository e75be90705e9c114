"""Per-episode outcomes of a test table, and the paired comparison of two policies on the same scenes.

A report's episodes file (<split>_episodes.csv beside <split>.json) holds one row per protocol episode: its index
in the protocol (the scene: the same index, seed and split give the same scene to every policy), the instruction,
first-passage and at-the-end success at the spec's radius and at 0.02 m, and the start, closest and final
distances. Two such files of the same protocol are paired by scene.

API:
    EPISODE_COLUMNS                          the file's columns, in order.
    write_episodes(path, episodes, instructions)   validator.Episodes -> CSV.
    read_episodes(path) -> dict of numpy columns.
    mcnemar_exact(only_a, only_b) -> float   two-sided exact McNemar p (binomial on the discordant pairs).
    compare(a, b, outcome, objects_only=True) -> dict   the paired counts, both rates, their difference, p.
    paired_markdown(name_a, name_b, rows) -> str
"""

from __future__ import annotations

import csv
import math
import pathlib

import numpy as np

from mjx_cdpr import tasks

EPISODE_COLUMNS = (
    "scene",
    "instruction",
    "first_passage",
    "at_end",
    "first_passage_2cm",
    "at_end_2cm",
    "start_distance_m",
    "closest_m",
    "final_distance_m",
)
OUTCOMES = {  # column -> what a table calls it
    "first_passage": "first passage (5 cm)",
    "at_end": "within 5 cm at the end",
    "at_end_2cm": "within 0.02 m at the end",
}


def write_episodes(path, episodes, instructions) -> None:
    f = episodes.fields
    columns = {
        "scene": np.arange(len(episodes)),
        "instruction": [instructions[i] for i in episodes.instruction],
        "first_passage": f["success"] > 0,
        "at_end": f["final_success"] > 0,
        "first_passage_2cm": f["success_tight"] > 0,
        "at_end_2cm": f["final_tight"] > 0,
        "start_distance_m": f["start_distance"],
        "closest_m": f["closest"],
        "final_distance_m": f["final_distance"],
    }
    with open(path, "w", newline="") as out:
        writer = csv.writer(out)
        writer.writerow(EPISODE_COLUMNS)
        for row in zip(*(columns[name] for name in EPISODE_COLUMNS)):
            writer.writerow(_cell(value) for value in row)


def _cell(value):
    if isinstance(value, (bool, np.bool_)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.4f}"
    return value


def read_episodes(path) -> dict:
    path = pathlib.Path(path)
    with open(path, newline="") as src:
        rows = list(csv.DictReader(src))
    if not rows or tuple(rows[0]) != EPISODE_COLUMNS:
        raise ValueError(f"{path}: not an episodes file (its header must be {','.join(EPISODE_COLUMNS)})")
    out = {name: np.asarray([r[name] for r in rows]) for name in EPISODE_COLUMNS}
    for name in EPISODE_COLUMNS[2:6]:
        out[name] = out[name].astype(int) > 0
    for name in EPISODE_COLUMNS[6:]:
        out[name] = out[name].astype(float)
    out["scene"] = out["scene"].astype(int)
    return out


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar test: under no difference each discordant pair is a fair coin."""
    n, k = only_a + only_b, min(only_a, only_b)
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


def compare(a: dict, b: dict, outcome: str, objects_only: bool = True) -> dict:
    """Policy a against policy b on the same protocol's episodes (read_episodes), for one outcome column."""
    if outcome not in OUTCOMES:
        raise ValueError(f"outcome {outcome!r} must be one of {tuple(OUTCOMES)}")
    if len(a["scene"]) != len(b["scene"]) or np.any(a["instruction"] != b["instruction"]):
        raise ValueError("the two episode files are not of the same protocol (scenes or instructions differ)")
    mask = np.ones(len(a["scene"]), bool)
    if objects_only:
        mask = np.asarray([name.startswith(tasks.MOVE_TO) for name in a["instruction"]])
    x, y = a[outcome][mask], b[outcome][mask]
    only_a, only_b = int(np.sum(x & ~y)), int(np.sum(~x & y))
    n = int(mask.sum())
    return {
        "outcome": outcome,
        "episodes": n,
        "rate_a": 100.0 * float(np.mean(x)),
        "rate_b": 100.0 * float(np.mean(y)),
        "difference": 100.0 * (float(np.mean(x)) - float(np.mean(y))),
        "both": int(np.sum(x & y)),
        "only_a": only_a,
        "only_b": only_b,
        "neither": int(np.sum(~x & ~y)),
        "mcnemar_p": mcnemar_exact(only_a, only_b),
    }


def paired_markdown(name_a: str, name_b: str, rows: list[dict]) -> str:
    lines = [
        f"Paired on the same test scenes: {name_a} (a) against {name_b} (b), move to <object>, exact McNemar test.",
        "",
        "| outcome | episodes | a (%) | b (%) | a - b (points) | only a | only b | p |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {OUTCOMES[r['outcome']]} | {r['episodes']} | {r['rate_a']:.1f} | {r['rate_b']:.1f} "
            f"| {r['difference']:+.1f} | {r['only_a']} | {r['only_b']} | {r['mcnemar_p']:.3g} |"
        )
    return "\n".join(lines) + "\n"
