"""Run metrics: one JSON object per line (metrics.jsonl) plus TensorBoard scalars, and learning curves compared
across runs."""

from __future__ import annotations

import datetime
import json
import math
import os
import pathlib
import warnings


class MetricsLog:
    """Appends one line per update. On resume the lines of updates after the checkpoint (they are redone)
    are dropped by an atomic rewrite; a run that restarts from scratch keeps the old file beside it
    (metrics.jsonl.before-<time>). TensorBoard skips updates it already logged before the restart."""

    def __init__(self, run_dir, tensorboard: bool = True, resume_from_update: int | None = None):
        self.path = pathlib.Path(run_dir) / "metrics.jsonl"
        self.path.parent.mkdir(parents=True, exist_ok=True)
        old = read_metrics(self.path) if self.path.exists() else []
        self._logged_to_tensorboard = max((r.get("update", -1) for r in old), default=-1)
        start = resume_from_update or 0
        if old and start == 0:
            self._logged_to_tensorboard = -1
            stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
            os.replace(self.path, self.path.with_name(f"{self.path.name}.before-{stamp}"))
        elif old:
            kept = [r for r in old if r.get("update", -1) < start]
            tmp = self.path.with_name(self.path.name + ".tmp")
            tmp.write_text("".join(json.dumps(r, sort_keys=True) + "\n" for r in kept))
            os.replace(tmp, self.path)
        self._writer = None
        if tensorboard:
            from tensorboardX import SummaryWriter

            self._writer = SummaryWriter(str(pathlib.Path(run_dir) / "tensorboard"))

    def write(self, record: dict):
        clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in record.items()}
        with self.path.open("a") as f:
            f.write(json.dumps(clean, sort_keys=True) + "\n")
        if self._writer is not None and record.get("update", math.inf) > self._logged_to_tensorboard:
            step = int(record.get("env_steps", record.get("update", 0)))
            for key, value in record.items():
                if isinstance(value, (int, float)) and key not in ("update", "env_steps"):
                    self._writer.add_scalar(key, value, step)
            self._writer.flush()

    def scalars(self, values: dict, step: int):
        """TensorBoard-only scalars (e.g. the final test table)."""
        if self._writer is not None:
            for key, value in values.items():
                self._writer.add_scalar(key, value, step)
            self._writer.flush()

    def close(self):
        if self._writer is not None:
            self._writer.close()


def read_metrics(path) -> list[dict]:
    """The records of a metrics.jsonl (or a run folder); a torn line (a kill mid-write) is skipped with a
    warning. A whole JSON value that is not an object, or one without an int "update", is no record of ours, nor a
    torn one: a ValueError naming the line (the file is left as it is)."""
    path = pathlib.Path(path)
    if path.is_dir():
        path = path / "metrics.jsonl"
    records = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            warnings.warn(
                f"{path}:{number}: skipping a torn line (the run was killed mid-write)", RuntimeWarning, stacklevel=2
            )
            continue
        if not isinstance(record, dict):
            raise ValueError(
                f"{path}:{number}: holds a JSON {type(record).__name__}, not a record (a JSON object): "
                "move the file aside or fix the line"
            )
        update = record.get("update")
        if not isinstance(update, int) or isinstance(update, bool) or update < 0:
            what = 'has no "update" key' if "update" not in record else f'has "update": {update!r}'
            raise ValueError(
                f"{path}:{number}: {what} (every record of a metrics.jsonl holds the update, an int >= 0, it was "
                "written at): move the file aside or fix the line"
            )
        records.append(record)
    return records


# The record's wall-clock keys: the rest of a record depends only on the numbers, not on the machine.
TIMING_KEYS = ("sps", "update_time", "wall_time")
# The learning curve's metrics, compared across runs (e.g. one global batch on 1, 2, 4, 8 devices).
CURVE_METRICS = ("episode_return", "success", "loss", "policy_loss", "value_loss", "entropy", "approx_kl")


def _paired(reference, other, metrics):
    """(update, metric, reference value, other value) for every metric the reference logged, by update."""
    have = {r["update"]: r for r in read_metrics(other)}
    for a in read_metrics(reference):
        for key in metrics:
            if key in a:
                yield a["update"], key, a[key], have.get(a["update"], {}).get(key)


def curve_mismatches(reference, others, metrics=CURVE_METRICS, rtol: float = 1e-3, atol: float = 1e-5) -> list[str]:
    """Where runs' learning curves differ from `reference`'s beyond tolerance, update by update.

    `reference`, `others`: run folders or metrics.jsonl paths (e.g. one global batch on 1, 2, 4, 8 devices).
    Returns one line per mismatch (empty: the curves agree); metrics missing from the reference are skipped."""
    want = [r["update"] for r in read_metrics(reference)]
    problems = []
    for other in others:
        have = [r["update"] for r in read_metrics(other)]
        if have != want:
            problems.append(f"{other}: updates {have} != {want}")
            continue
        for update, key, x, y in _paired(reference, other, metrics):
            if x is None or y is None or abs(x - y) > atol + rtol * abs(x):
                problems.append(f"{other}: update {update} {key} {y} vs {x}")
    return problems


def largest_differences(reference, other, metrics=CURVE_METRICS) -> dict[str, float]:
    """Per metric, the largest |other - reference| / max(|reference|, 1e-12) over the updates both runs logged."""
    out = {}
    for _, key, x, y in _paired(reference, other, metrics):
        if x is not None and y is not None:
            out[key] = max(out.get(key, 0.0), abs(y - x) / max(abs(x), 1e-12))
    return out
