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
            kept = [
                line
                for line in self.path.read_text().splitlines()
                if line.strip() and json.loads(line).get("update", -1) < resume_from_update
            ]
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


# Metrics that depend only on the numbers (not on wall-clock or the machine).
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


def main(argv=None) -> int:
    """python -m train.metrics_log REFERENCE_RUN OTHER_RUN... [--rtol R]: compare learning curves."""
    import argparse

    p = argparse.ArgumentParser(prog="python -m train.metrics_log", description=main.__doc__)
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
    raise SystemExit(main())
