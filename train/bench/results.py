"""The benchmark's figures: one Results per run, flushed to JSON after every figure; ratios to the
sequential baseline, the issues' targets, and the markdown table."""

from __future__ import annotations

import datetime
import json
import os
import platform
from pathlib import Path

TARGETS = {
    "physics/control_steps_per_s@8192": 1_000_000,
    "render/frames_per_s@128": 250_000,
    "render/frames_per_s@224": 100_000,
    "policy/mfu/openvla-7b": 0.65,
    "update/mfu/openvla-7b": 0.65,
    "iteration/control_steps_per_s/small@128": 200_000,
    "sim_render_vs_sequential": 150.0,
    # Issue 6: data-parallel scaling of the small-policy iteration (per-device rate at 8 vs 1 device).
    "iteration/scaling_efficiency/small@8": 0.90,
}


class Results:
    """Figures in one run; flushed to JSON after every figure."""

    def __init__(self, out_dir: Path, device: str, tag: str):
        stamp = datetime.date.today().isoformat()
        stem = _free_stem(out_dir, f"{device}-{stamp}" + (f"-{tag}" if tag else ""))
        out_dir.mkdir(parents=True, exist_ok=True)
        self.json_path = out_dir / f"{stem}.json"
        self.md_path = out_dir / f"{stem}.md"
        import jax

        self.meta = {
            "device": device,
            "date": stamp,
            "jax": jax.__version__,
            "python": platform.python_version(),
            "host_cpus": os.cpu_count(),
            "devices": [str(d) for d in jax.devices()],
        }
        self.rows: list[dict] = []
        self.notes: list[str] = []

    def add(self, part: str, name: str, value: float, unit: str, **extra) -> dict:
        row = {"part": part, "name": name, "value": float(value), "unit": unit, **extra}
        self.rows.append(row)
        print(
            f"[bench] {part:9s} {name:48s} {value:14,.4g} {unit}  " + " ".join(f"{k}={v}" for k, v in extra.items()),
            flush=True,
        )
        self.flush()
        return row

    def note(self, text: str) -> None:
        print(f"[bench] note: {text}", flush=True)
        self.notes.append(text)
        self.flush()

    def get(self, part: str, name: str) -> dict | None:
        return next((r for r in self.rows if r["part"] == part and r["name"] == name), None)

    def finalize(self) -> None:
        """Ratios to the sequential baseline and target checks."""
        base = {
            "physics steps/s": self.get("baseline", "sequential physics steps/s"),
            "control steps/s": self.get("baseline", "sequential control steps/s"),
        }
        for r in self.rows:
            if r["part"] == "baseline":
                continue
            size = r.get("image_size")
            if size is None:
                ref = base.get(r["unit"])
            elif r["unit"] == "camera frames/s":
                ref = self.get("baseline", f"sequential camera frames/s@{size}")
            elif r["unit"] == "control steps/s":
                ref = self.get("baseline", f"sequential sim+render control steps/s@{size}")
            else:
                ref = None
            if ref:
                r["ratio_vs_sequential"] = r["value"] / ref["value"]
        add_scaling_efficiency(self.rows)
        self.targets = []
        for key, target in TARGETS.items():
            achieved = self._achieved(key)
            entry = {"target": key, "required": target, "achieved": achieved}
            if achieved is not None:
                entry["met"] = achieved >= target
                entry["fraction_of_target"] = achieved / target
            self.targets.append(entry)
        self.flush()
        self.write_markdown()

    def _achieved(self, key: str) -> float | None:
        def best(pred):
            vals = [r["value"] for r in self.rows if pred(r)]
            return max(vals) if vals else None

        if key == "physics/control_steps_per_s@8192":
            return best(lambda r: r["part"] == "physics" and r["unit"] == "control steps/s" and r.get("worlds") == 8192)
        if key.startswith("render/frames_per_s@"):
            size = int(key.split("@")[1])
            return best(lambda r: r["part"] == "render" and r.get("image_size") == size)
        if key.startswith(("policy/mfu/", "update/mfu/")):
            part, _, name = key.split("/")
            return max(
                (
                    r["mfu"]
                    for r in self.rows
                    if r["part"] == part and r.get("policy") == name and r.get("mfu") is not None
                ),
                default=None,
            )
        if key.startswith("iteration/scaling_efficiency/"):
            policy, devices = key.split("/")[-1].split("@")
            return max(
                (
                    r["scaling_efficiency"]
                    for r in self.rows
                    if r["part"] == "iteration"
                    and r.get("policy") == policy
                    and r.get("devices") == int(devices)
                    and "scaling_efficiency" in r
                ),
                default=None,
            )
        if key.startswith("iteration/"):
            size = int(key.split("@")[1])
            return best(
                lambda r: (
                    r["part"] == "iteration"
                    and r.get("image_size") == size
                    and r.get("policy") == "small"
                    and r.get("devices", 1) == 1
                )
            )
        if key == "sim_render_vs_sequential":
            vals = [
                r["ratio_vs_sequential"] for r in self.rows if r["part"] == "sim_render" and "ratio_vs_sequential" in r
            ]
            return max(vals) if vals else None
        return None

    def flush(self) -> None:
        payload = {
            "meta": self.meta,
            "results": self.rows,
            "notes": self.notes,
            "targets": getattr(self, "targets", []),
        }
        tmp = self.json_path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(payload, indent=1, default=float))
        os.replace(tmp, self.json_path)

    def write_markdown(self) -> None:
        lines = [
            f"# Benchmark: {self.meta['device']}, {self.meta['date']}",
            "",
            f"jax {self.meta['jax']}, Python {self.meta['python']}, {self.meta['host_cpus']} host CPUs.",
            "",
            "| part | figure | value | unit | vs sequential | details |",
            "|---|---|---:|---|---:|---|",
        ]
        for r in self.rows:
            ratio = f"{r['ratio_vs_sequential']:.1f}x" if "ratio_vs_sequential" in r else ""
            details = ", ".join(
                f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}"
                for k, v in r.items()
                if k not in ("part", "name", "value", "unit", "ratio_vs_sequential")
            )
            lines.append(f"| {r['part']} | {r['name']} | {r['value']:,.4g} | {r['unit']} | {ratio} | {details} |")
        if self.targets:
            lines += [
                "",
                "## Targets (issue 5, one H100)",
                "",
                "| target | required | achieved | met |",
                "|---|---:|---:|---|",
            ]
            for t in self.targets:
                ach = "not measured" if t["achieved"] is None else f"{t['achieved']:,.3g}"
                met = "" if t["achieved"] is None else ("yes" if t["met"] else f"no ({t['fraction_of_target']:.0%})")
                lines.append(f"| {t['target']} | {t['required']:,} | {ach} | {met} |")
        if self.notes:
            lines += ["", "## Notes", ""] + [f"- {n}" for n in self.notes]
        self.md_path.write_text("\n".join(lines) + "\n")


def _free_stem(out_dir: Path, stem: str) -> str:
    """`stem`, or `stem`-2, -3, ...: the first that names no result file in out_dir yet, so that a second run on a
    day (with the same tag) keeps the first one's results; says so when it is not `stem`."""

    def taken(name):
        return any((out_dir / f"{name}{ext}").exists() for ext in (".json", ".md"))

    free, n = stem, 1
    while taken(free):
        n += 1
        free = f"{stem}-{n}"
    if free != stem:
        print(f"[bench] {out_dir / stem}.json exists (kept): writing {out_dir / free}.json and .md", flush=True)
    return free


def add_scaling_efficiency(rows: list[dict]) -> None:
    """Iteration rows on d devices get scaling_efficiency = per-device rate / the 1-device rate of the
    same policy, resolution and worlds per device."""

    def case(r):
        return r.get("policy"), r.get("image_size"), r.get("worlds_per_device")

    single = {case(r): r["value"] for r in rows if r["part"] == "iteration" and r.get("devices") == 1}
    for r in rows:
        if r["part"] == "iteration" and r.get("devices") and case(r) in single:
            r["scaling_efficiency"] = r["value"] / r["devices"] / single[case(r)]


# --------------------------------------------------------------------------------------------
# Parts


def combine(paths: list[Path], out_dir: Path, tag: str) -> Results:
    """One table (with ratios and targets) from result files written by earlier runs on one device."""
    payloads = [json.loads(p.read_text()) for p in paths]
    devices = {pl["meta"]["device"] for pl in payloads}
    if len(devices) != 1:
        raise SystemExit(f"--combine: files come from different devices {sorted(devices)}")
    res = Results(out_dir, devices.pop(), tag)
    res.meta = dict(payloads[0]["meta"], combined_from=[p.name for p in paths])
    for pl in payloads:
        res.rows += pl["results"]
        res.notes += pl["notes"]
    res.finalize()
    return res
