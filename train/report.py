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

from mjx_cdpr.tasks import DIRECTIONS, MOVE_TO

OBJECT_ROW = f"{MOVE_TO}<object>"  # the pooled row of every move-to-<object> instruction
PAPER_OBJECT_COUNTS = (39, 400)
PAPER = {  # spec cdpr.md section 7 (percent), in DIRECTIONS order: left, right, forward, backward
    "ppo": dict(zip(DIRECTIONS, (17.0, 43.0, 62.0, 15.0))),
    "ppo->grpo": {
        **dict(zip(DIRECTIONS, (52.0, 52.0, 62.0, 48.0))),
        OBJECT_ROW: 100.0 * PAPER_OBJECT_COUNTS[0] / PAPER_OBJECT_COUNTS[1],
    },
}
PAPER_MEANS = {"ppo": 34.25, "ppo->grpo": 53.50}


def observation_of(env_cfg, policy_cfg) -> tuple[str, bool]:
    """(what the policy saw, whether that is the paper's setting: the two cameras and the instruction only).
    Only runs in the paper's setting are ever shown beside the paper's numbers."""
    seen = ["instruction"]
    seen.insert(0, f"two {env_cfg.image_size} px RGB cameras" if env_cfg.render else "blank images")
    if policy_cfg.proprio_dim:
        seen.append("proprio + privileged target offset" if env_cfg.privileged_obs else "proprio")
    paper = bool(env_cfg.render and not policy_cfg.proprio_dim and not env_cfg.privileged_obs)
    return " + ".join(seen), paper


def run_report(table: dict, summary: dict, meta: dict) -> dict:
    return {**meta, "per_instruction": table, **summary, "paper": PAPER}


def _ci(row) -> str:
    lo, hi = row["ci95"]
    return f"{row['rate']:.1f} [{lo:.1f}, {hi:.1f}]"


def run_markdown(report: dict) -> str:
    """One row per instruction: first-passage success with its 95% interval, the tight and final-state
    rates, distances, pushing; then the four-direction mean and move-to-<object>."""
    label = report.get("label", "")
    paper = report.get("paper_setting", False)
    header = "| pushed > 2 cm | paper PPO | paper PPO->GRPO |" if paper else "| pushed > 2 cm |"
    lines = [
        f"Policy: {label}. Split: {report.get('split')} scenes (seed {report.get('seed')}); checkpoint: "
        f"{report.get('checkpoint', 'in memory')}. Success = first passage (spec); rates in %, [95% Wilson].",
        f"The policy saw: {report.get('observation', 'see the run config')}."
        + ("" if paper else " Not the paper's setting, so the paper's numbers are not shown beside these."),
        "",
        "| Instruction | success (%) | n | tight 0.02 m (%) | at end (%) | closest (m, median) | final (m, median) "
        + header,
        "|---|---|---|---|---|---|---|---|" + ("---|---|" if paper else ""),
    ]

    def paper_cells(ppo, grpo):
        return f" {ppo} | {grpo} |" if paper else ""

    for name, row in report["per_instruction"].items():
        ppo, grpo = PAPER["ppo"].get(name, ""), PAPER["ppo->grpo"].get(name, "")
        lines.append(
            f"| {name.capitalize()} | {_ci(row)} | {row['successes']}/{row['episodes']} | {row['tight']['rate']:.1f} "
            f"| {row['final']['rate']:.1f} | {row['closest_median_m']:.3f} | {row['final_distance_median_m']:.3f} "
            f"| {row['pushed_over_2cm']} |" + paper_cells(ppo, grpo)
        )
    if report.get("direction_mean") is not None:
        lines.append(
            f"| **Four-direction mean** | {report['direction_mean']:.2f} | | | | | | |"
            + paper_cells(PAPER_MEANS["ppo"], PAPER_MEANS["ppo->grpo"])
        )
    if "move_to_object" in report:
        m = report["move_to_object"]
        lines.append(
            f"| **Move to <object>** | {_ci(m)} | {m['successes']}/{m['episodes']} | {m['tight']['rate']:.1f} "
            f"| {m['final']['rate']:.1f} | | | |" + paper_cells("", PAPER["ppo->grpo"][OBJECT_ROW])
        )
        confusion = [
            f"| {name.removeprefix(MOVE_TO)} | " + " | ".join(str(v) for v in row["nearest_object"].values()) + " |"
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
    if name == OBJECT_ROW:
        return report.get("move_to_object")
    return report["per_instruction"].get(name)


def table1(ppo: dict, grpo: dict | None) -> dict:
    """The paper's Table 1 rows (four directions, their mean, move to <object> n/400) for our PPO and
    PPO->GRPO reports beside the paper's, with the change in points of each against the paper. The paper's
    columns are left out unless both runs are in the paper's setting (two cameras + instruction only)."""
    comparable = all(r.get("paper_setting", False) for r in (ppo, grpo) if r is not None)
    rows = []
    for name in (*DIRECTIONS, "mean", OBJECT_ROW):
        ours = {"ppo": _column(ppo, name), "ppo->grpo": _column(grpo, name)}
        paper = {
            "ppo": PAPER_MEANS["ppo"] if name == "mean" else PAPER["ppo"].get(name),
            "ppo->grpo": PAPER_MEANS["ppo->grpo"] if name == "mean" else PAPER["ppo->grpo"].get(name),
        }
        if not comparable:
            paper = {"ppo": None, "ppo->grpo": None}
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
    return {
        "rows": rows,
        "sources": sources,
        "paper_setting": comparable,
        "paper_move_to_object": list(PAPER_OBJECT_COUNTS) if comparable else None,
    }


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

    comparable = table.get("paper_setting", True)
    if comparable:
        lines = [
            "| Instruction | ours PPO (%) | paper PPO (%) | Δ (pp) | ours PPO->GRPO (%) | paper PPO->GRPO (%) "
            "| Δ (pp) |",
            "|---|---|---|---|---|---|---|",
        ]
    else:
        lines = [
            "Not the paper's setting (the policies did not see only the two cameras and the instruction): the "
            "paper's columns are left out.",
            "",
            "| Instruction | ours PPO (%) | ours PPO->GRPO (%) |",
            "|---|---|---|",
        ]
    for row in table["rows"]:
        name = {"mean": "**Mean (4 directions)**", OBJECT_ROW: "**Move to <object>**"}.get(
            row["instruction"], row["instruction"].capitalize()
        )
        if comparable:
            lines.append(
                f"| {name} | {cell(row['ppo'])} | {paper(row['paper']['ppo'])} | {delta(row['ppo'])} "
                f"| {cell(row['ppo->grpo'])} | {paper(row['paper']['ppo->grpo'])} | {delta(row['ppo->grpo'])} |"
            )
        else:
            lines.append(f"| {name} | {cell(row['ppo'])} | {cell(row['ppo->grpo'])} |")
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
        "interval pools the directional episodes."
        + (f" Paper move to <object>: {PAPER_OBJECT_COUNTS[0]}/{PAPER_OBJECT_COUNTS[1]}." if comparable else "")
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
