"""What the validator writes: a run's table (markdown + JSON), the paper's Table 1 from two runs, and the
learning curve.

API:
    PAPER                                   the paper's Table 1 (percent) and move-to-object 39/400.
    run_report(table, summary, meta) -> dict        the JSON of one evaluation (eval/<split>.json).
    run_markdown(report) -> str                     its markdown table.
    table1(ppo_report, grpo_report) -> dict         the paper's rows, our two columns, the paper's, deltas.
    table1_markdown(table) -> str
    plot_learning_curve(metrics_path, png_path) -> bool
"""

from __future__ import annotations

import pathlib

from mjx_cdpr.tasks import DIRECTIONS

PAPER = {  # spec cdpr.md section 7 (percent); move to <object>: 39 / 400
    "ppo": {"move left": 17.0, "move right": 43.0, "move forward": 62.0, "move backward": 15.0},
    "ppo->grpo": {
        "move left": 52.0,
        "move right": 52.0,
        "move forward": 62.0,
        "move backward": 48.0,
        "move to <object>": 9.75,
    },
}
PAPER_MEANS = {"ppo": 34.25, "ppo->grpo": 53.50}
PAPER_OBJECT_COUNTS = (39, 400)


def run_report(table: dict, summary: dict, meta: dict) -> dict:
    return {**meta, "per_instruction": table, **summary, "paper": PAPER}


def _ci(row) -> str:
    lo, hi = row["ci95"]
    return f"{row['rate']:.1f} [{lo:.1f}, {hi:.1f}]"


def run_markdown(report: dict) -> str:
    """One row per instruction: first-passage success with its 95% interval, the tight and final-state
    rates, distances, pushing; then the four-direction mean and move-to-<object>."""
    label = report.get("label", "")
    lines = [
        f"Policy: {label}. Split: {report.get('split')} scenes (seed {report.get('seed')}); checkpoint: "
        f"{report.get('checkpoint', 'in memory')}. Success = first passage (spec); rates in %, [95% Wilson].",
        "",
        "| Instruction | success (%) | n | tight 0.02 m (%) | at end (%) | closest (m, median) | final (m, median) "
        "| pushed > 2 cm | paper PPO | paper PPO->GRPO |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, row in report["per_instruction"].items():
        ppo, grpo = PAPER["ppo"].get(name, ""), PAPER["ppo->grpo"].get(name, "")
        lines.append(
            f"| {name.capitalize()} | {_ci(row)} | {row['successes']}/{row['episodes']} | {row['tight']['rate']:.1f} "
            f"| {row['final']['rate']:.1f} | {row['closest_median_m']:.3f} | {row['final_distance_median_m']:.3f} "
            f"| {row['pushed_over_2cm']} | {ppo} | {grpo} |"
        )
    if report.get("direction_mean") is not None:
        lines.append(
            f"| **Four-direction mean** | {report['direction_mean']:.2f} | | | | | | | "
            f"{PAPER_MEANS['ppo']} | {PAPER_MEANS['ppo->grpo']} |"
        )
    if "move_to_object" in report:
        m = report["move_to_object"]
        lines.append(
            f"| **Move to <object>** | {_ci(m)} | {m['successes']}/{m['episodes']} | {m['tight']['rate']:.1f} "
            f"| {m['final']['rate']:.1f} | | | | | {PAPER['ppo->grpo']['move to <object>']} |"
        )
        confusion = [
            f"| {name[len('move to ') :]} | " + " | ".join(str(v) for v in row["nearest_object"].values()) + " |"
            for name, row in report["per_instruction"].items()
            if "nearest_object" in row
        ]
        if confusion:
            objects = list(
                next(r for r in report["per_instruction"].values() if "nearest_object" in r)["nearest_object"]
            )
            lines += [
                "",
                "Object nearest the tool at the end of each move-to-<object> episode (rows: instructed object):",
                "",
                "| instructed | " + " | ".join(objects) + " |",
                "|---|" + "---|" * len(objects),
                *confusion,
            ]
    return "\n".join(lines) + "\n"


def _column(report: dict | None, name: str):
    if report is None:
        return None
    if name == "mean":
        return {"rate": report.get("direction_mean"), "ci95": report.get("direction_pooled_ci95")}
    if name == "move to <object>":
        return report.get("move_to_object")
    return report["per_instruction"].get(name)


def table1(ppo: dict, grpo: dict | None) -> dict:
    """The paper's Table 1 rows (four directions, their mean, move to <object> n/400) for our PPO and
    PPO->GRPO reports beside the paper's, with the change in points of each against the paper."""
    rows = []
    for name in (*DIRECTIONS, "mean", "move to <object>"):
        ours = {"ppo": _column(ppo, name), "ppo->grpo": _column(grpo, name)}
        paper = {
            "ppo": PAPER_MEANS["ppo"] if name == "mean" else PAPER["ppo"].get(name),
            "ppo->grpo": PAPER_MEANS["ppo->grpo"] if name == "mean" else PAPER["ppo->grpo"].get(name),
        }
        row = {"instruction": name, "paper": paper}
        for stage, cell in ours.items():
            if cell is None or cell.get("rate") is None:
                row[stage] = None
                continue
            row[stage] = {k: cell[k] for k in ("rate", "ci95", "successes", "episodes") if k in cell}
            if paper[stage] is not None:
                row[stage]["delta_vs_paper_pp"] = cell["rate"] - paper[stage]
        rows.append(row)
    sources = {
        stage: {k: r.get(k) for k in ("run", "checkpoint", "split", "seed", "init_from", "observation")}
        for stage, r in (("ppo", ppo), ("ppo->grpo", grpo))
        if r is not None
    }
    return {"rows": rows, "sources": sources, "paper_move_to_object": list(PAPER_OBJECT_COUNTS)}


def table1_markdown(table: dict) -> str:
    def cell(x):
        if x is None:
            return "-"
        ci = f" [{x['ci95'][0]:.1f}, {x['ci95'][1]:.1f}]" if x.get("ci95") else ""
        count = f" ({x['successes']}/{x['episodes']})" if "episodes" in x else ""
        return f"{x['rate']:.2f}{ci}{count}"

    def delta(x):
        return "-" if x is None or "delta_vs_paper_pp" not in x else f"{x['delta_vs_paper_pp']:+.2f}"

    def paper(v):
        return "-" if v is None else f"{v:.2f}"

    lines = [
        "| Instruction | ours PPO (%) | paper PPO (%) | Δ (pp) | ours PPO->GRPO (%) | paper PPO->GRPO (%) | Δ (pp) |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in table["rows"]:
        name = {"mean": "**Mean (4 directions)**", "move to <object>": "**Move to <object>**"}.get(
            row["instruction"], row["instruction"].capitalize()
        )
        lines.append(
            f"| {name} | {cell(row['ppo'])} | {paper(row['paper']['ppo'])} | {delta(row['ppo'])} "
            f"| {cell(row['ppo->grpo'])} | {paper(row['paper']['ppo->grpo'])} | {delta(row['ppo->grpo'])} |"
        )
    lines.append("")
    for stage, src in table["sources"].items():
        lines.append(
            f"- {stage}: run `{src.get('run')}`, checkpoint {src.get('checkpoint')}, {src.get('split')} "
            f"scenes, seed {src.get('seed')}"
            + (f", initialised from {src['init_from']}" if src.get("init_from") else "")
            + (f"; observation: {src['observation']}" if src.get("observation") else "")
        )
    lines.append(
        "- Rates: first-passage success on held-out test scenes, [95% Wilson interval]; the mean row's "
        "interval pools the 400 directional episodes. Paper move to <object>: 39/400."
    )
    return "\n".join(lines) + "\n"


def plot_learning_curve(metrics_path, png_path) -> bool:
    from train.metrics_log import read_metrics

    path = pathlib.Path(metrics_path)
    if not path.exists():
        return False
    records = read_metrics(path)
    if not records:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for stage in sorted({r.get("stage", "ppo") for r in records}):
        rows = [r for r in records if r.get("stage", "ppo") == stage]
        steps = [r["env_steps"] for r in rows]
        axes[0].plot(steps, [r["success"] for r in rows], label=f"{stage} train success")
        axes[1].plot(steps, [r["episode_return"] for r in rows], label=f"{stage} episode return")
        evals = [r for r in rows if r.get("val_success") is not None]
        if evals:
            axes[0].plot(
                [r["env_steps"] for r in evals], [r["val_success"] for r in evals], "o--", label=f"{stage} validation"
            )
    for ax, title in zip(axes, ("success rate", "episode return")):
        ax.set_xlabel("env decisions")
        ax.set_title(title)
        ax.legend()
    fig.tight_layout()
    fig.savefig(png_path, dpi=100)
    plt.close(fig)
    return True
