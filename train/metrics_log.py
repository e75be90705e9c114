"""Run metrics: one JSON object per line (metrics.jsonl) plus TensorBoard scalars."""
from __future__ import annotations

import json
import math
import pathlib


class MetricsLog:
    def __init__(self, run_dir, tensorboard: bool = True, resume_from_update: int | None = None):
        self.path = pathlib.Path(run_dir) / "metrics.jsonl"
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if resume_from_update is not None and self.path.exists():
            # Drop lines from updates after the checkpoint we resume from (they will be redone).
            kept = [line for line in self.path.read_text().splitlines()
                    if line.strip() and json.loads(line).get("update", -1) < resume_from_update]
            self.path.write_text("".join(line + "\n" for line in kept))
        elif resume_from_update is None:
            self.path.write_text("")
        self._writer = None
        if tensorboard:
            from tensorboardX import SummaryWriter
            self._writer = SummaryWriter(str(pathlib.Path(run_dir) / "tensorboard"))

    def write(self, record: dict):
        clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in record.items()}
        with self.path.open("a") as f:
            f.write(json.dumps(clean, sort_keys=True) + "\n")
        if self._writer is not None:
            step = int(record.get("env_steps", record.get("update", 0)))
            for key, value in record.items():
                if isinstance(value, (int, float)) and key not in ("update", "env_steps"):
                    self._writer.add_scalar(key, value, step)
            self._writer.flush()

    def close(self):
        if self._writer is not None:
            self._writer.close()


def read_metrics(path) -> list[dict]:
    path = pathlib.Path(path)
    if path.is_dir():
        path = path / "metrics.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
