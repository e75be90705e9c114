"""What the validator writes: a run's table (markdown + JSON), the paper's Table 1 from two runs, and the
learning curve.

API:
    PAPER                                   the paper's Table 1 (percent) and move-to-object 39/400.
    evaluation_meta(cfg, env_cfg, policy_cfg, *, split, seed, checkpoint, ...) -> dict   the facts a report
                                                    states of the policy, its run and its scenes.
    run_report(evaluation, meta, baselines=None, swap_control=None) -> dict   the JSON of one evaluation
                                                    (eval/<split>.json): validator.evaluation_summary of the
                                                    policy's episodes, the run's facts, the stay-put / random
                                                    baselines' summaries and the swapped-instruction control
                                                    (validator.swap_control_report; key "swap_control").
    run_markdown(report) -> str                     its markdown table, the baselines and the control beside the
                                                    learned rates.
    swap_markdown(control) -> [str]                 the control's block; swap_sentence(control) its sentence
                                                    (Table 1 prints one per run that has it).
    write_report(out_dir, split, report)            <out_dir>/<split>.json and .md.
    table1(ppo_report, grpo_report) -> dict         the paper's rows, our two columns, the paper's, deltas.
    table1_markdown(table) -> str
    plot_learning_curve(records, png_path) -> bool   a run's metrics records (metrics.jsonl) as a PNG.
"""

from __future__ import annotations

import json
import pathlib

from mjx_cdpr.instructions import DIRECTIONS, MOVE_TO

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
    """(what the policy saw, whether that is the paper's setting: the paper's two cameras and the instruction
    only). Only runs in the paper's setting are ever shown beside the paper's numbers."""
    seen = ["instruction"]
    cameras = f"two {env_cfg.camera_size} px RGB cameras" + (
        "" if env_cfg.views == "paper" else f" ({env_cfg.views} views)"
    )
    seen.insert(0, cameras if env_cfg.render else "blank images")
    if policy_cfg.proprio_dim:
        seen.append("proprio + privileged target offset" if env_cfg.privileged_obs else "proprio")
    paper = bool(
        env_cfg.render and env_cfg.views == "paper" and not policy_cfg.proprio_dim and not env_cfg.privileged_obs
    )
    return " + ".join(seen), paper


def setting_differences(cfg, env_cfg, policy_cfg) -> list[str]:
    """Why a learned run is not in the paper's setting (empty when it is): what its policy saw beyond the paper's two
    cameras and the instruction, and the training-time help beyond the paper's RL (supervision from the simulator,
    a critic on simulator state, ours reward and termination). Only runs with none are shown beside the paper."""
    _, seen_as_paper = observation_of(env_cfg, policy_cfg)
    reasons = []
    if not env_cfg.render:
        reasons.append("blank images")
    elif env_cfg.views != "paper":
        reasons.append(f"{env_cfg.views} views, not the paper's cameras")
    if policy_cfg.proprio_dim:
        reasons.append("proprio" + (" with the privileged target offset" if env_cfg.privileged_obs else ""))
    section = cfg.stage_section
    if section.aux_coef > 0 or section.aux_warmup_steps:
        reasons.append(
            "trained with supervision from the simulator (the auxiliary loss regresses the target's offset"
            + (", and a perception warm-up of it" if section.aux_warmup_steps else "")
            + "): no demonstrations, but not RL alone"
        )
    if cfg.stage == "ppo" and cfg.ppo.critic == "privileged":
        reasons.append("a critic that reads simulator state")
    if env_cfg.hold:
        reasons.append("our reward and termination (env.hold: the episode runs past first passage)")
    if not reasons and not seen_as_paper:
        reasons.append("another observation than the paper's")
    return reasons


def training_help(cfg) -> str:
    """What the run used in training only (never a policy input): the critic's inputs, the auxiliary target and
    its warm-up, the training stream's instruction mix."""
    section = cfg.stage_section
    env = cfg.env
    parts = []
    if cfg.stage == "ppo":
        parts.append(
            "critic on the policy's features + simulator state (target offset, tool position)"
            if cfg.ppo.critic == "privileged"
            else "critic on the policy's features"
        )
    if section.aux_coef > 0:
        w = section.aux_direction_weight
        label = f"axes at {section.aux_direction_axis_m:g} m" if section.aux_direction_axis_m > 0 else "goal points"
        on = f", the directions' {label} too at weight {w:g}" if w > 0 else ""
        parts.append(f"auxiliary target-offset loss (weight {section.aux_coef:g}{on})")
    if section.aux_warmup_steps:
        every = ", each present object a target" if section.aux_warmup_targets == "every_object" else ""
        parts.append(
            f"a perception warm-up first ({section.aux_warmup_steps} supervised steps of that loss on "
            f"{section.aux_warmup_scenes} reset scenes{every})"
        )
    if env.instructions == "all":
        parts.append(
            "instructions uniform over the valid ones"
            if env.object_share < 0
            else f"{100 * env.object_share:.0f}% move-to-<object> training episodes"
        )
    return "; ".join(parts) or "nothing beyond the reward"


# What a scripted policy sees (mjx-cdpr-eval --policy): the oracle reads privileged state.
SCRIPTED_SEES = {"oracle": "privileged state", "random": "nothing", "stay": "nothing"}


def evaluation_meta(
    cfg, env_cfg, policy_cfg, *, split, seed, checkpoint, policy_kind="learned", sample=False, init_from=None
) -> dict:
    """The facts a report states beside its rates: the policy (a run's learned one, with `policy_cfg`, or a
    scripted one), what it saw, its run and checkpoint, the scenes (split, seed) and what it started from."""
    learned = policy_kind == "learned"
    if learned:
        observation, _ = observation_of(env_cfg, policy_cfg)
        differences = setting_differences(cfg, env_cfg, policy_cfg)
    else:
        observation = f"{SCRIPTED_SEES[policy_kind]} (scripted {policy_kind} policy)"
        differences = [f"a scripted {policy_kind} policy"]
    return {
        "label": f"{cfg.stage.upper()} {cfg.policy.name} ({policy_kind}{', sampled actions' if sample else ''})",
        "run": str(pathlib.Path(cfg.out_dir)),
        "policy": policy_kind,
        "actions": ("sampled" if sample else "deterministic") if learned else "scripted",
        "stage": cfg.stage,
        "split": split,
        "seed": seed,
        "checkpoint": checkpoint,
        "observation": observation,
        "trained_with": training_help(cfg) if learned else None,
        "paper_setting": not differences,
        "not_paper_because": differences,
        "init_from": init_from,
    }


def run_report(evaluation: dict, meta: dict, baselines: dict | None = None, swap_control: dict | None = None) -> dict:
    return {**meta, **evaluation, "baselines": baselines, "swap_control": swap_control, "paper": PAPER}


def write_report(out_dir, split: str, report: dict) -> None:
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / f"{split}.json").write_text(json.dumps(report, indent=2))
    (out_dir / f"{split}.md").write_text(run_markdown(report))


def _headline(report: dict) -> dict:
    """The numbers every policy is read by: success per family, and for the objects how far the tool ended
    from the target relative to where it started and how often the object nearest it is the instructed one."""
    objects = report.get("move_to_object") or {}
    distances = report.get("families", {})
    return {
        "direction_mean": report.get("direction_mean"),
        "direction_final_m": distances.get("directions", {}).get("final_distance_median_m"),
        "objects": objects.get("rate"),
        "objects_final_over_start": distances.get("objects", {}).get("final_over_start"),
        "objects_nearest": (objects.get("nearest_is_target") or {}).get("rate"),
    }


HEADLINE_ROWS = (
    ("direction_mean", "Four directions: success (%)", "{:.1f}"),
    ("direction_final_m", "Four directions: final distance to the goal (m, median)", "{:.3f}"),
    ("objects", "Move to <object>: success (%)", "{:.1f}"),
    ("objects_final_over_start", "Move to <object>: median final / median start distance", "{:.2f}"),
    ("objects_nearest", "Move to <object>: the object nearest the tool at the end is the instructed one (%)", "{:.1f}"),
)


def baseline_markdown(report: dict) -> list[str]:
    """The learned policy beside the stay-put and random policies on the same scenes."""
    baselines = report.get("baselines") or {}
    columns = {"learned": _headline(report), **{name: _headline(b) for name, b in baselines.items()}}
    names = {"learned": "this policy", "stay": "stay-put (zero action)", "random": "random (uniform actions)"}
    lines = [
        "",
        "Against baselines on the same scenes"
        + (f" (their episodes ran for {report['baselines_from']}'s table):" if report.get("baselines_from") else ":"),
        "",
        "| | " + " | ".join(names.get(c, c) for c in columns) + " |",
        "|---|" + "---|" * len(columns),
    ]
    for key, title, fmt in HEADLINE_ROWS:
        cells = [columns[c][key] for c in columns]
        if all(v is None for v in cells):
            continue
        lines.append(f"| {title} | " + " | ".join("-" if v is None else fmt.format(v) for v in cells) + " |")
    return lines


def swap_sentence(control: dict) -> str:
    """The swapped-instruction control (validator.swap_control_report) in a sentence."""
    head = "told another object present in the scene"
    if not control.get("episodes"):
        return f"{head}: no scene had a second object ({control.get('excluded', 0)} excluded)"
    told, true = control["told"], control["true_target"]
    excluded = f", {control['excluded']} one-object scenes excluded" if control.get("excluded") else ""

    def pct(row):
        lo, hi = row["ci95"]
        return f"{row['rate']:.1f}% [{lo:.1f}, {hi:.1f}]"

    return (
        f"{head} ({control['episodes']} episodes{excluded}): reached the told object {pct(told)}, reached the "
        f"scene's true target {pct(true)}; at the end {told['final']['rate']:.1f}%/{true['final']['rate']:.1f}%"
    )


def swap_markdown(control: dict) -> list[str]:
    """The swapped-instruction control in one short block, after the baselines."""
    return [
        "",
        f"Instruction control, the same policy on the same move-to-<object> scenes {swap_sentence(control)}. A "
        "policy that follows the instruction reaches the object it is told; one that sweeps reaches both; one that "
        "ignores the instruction reaches the true target about as often as when told it.",
    ]


def _ci(row) -> str:
    lo, hi = row["ci95"]
    return f"{row['rate']:.1f} [{lo:.1f}, {hi:.1f}]"


def _because(report: dict) -> str:
    reasons = report.get("not_paper_because")
    return f" ({'; '.join(reasons)})" if reasons else ""


def run_markdown(report: dict) -> str:
    """One row per instruction: first-passage success with its 95% interval, the tight and final-state
    rates, distances, pushing; then the four-direction mean and move-to-<object>."""
    label = report.get("label", "")
    paper = report.get("paper_setting", False)
    baselines = report.get("baselines") or {}
    base_names = [name for name in ("stay", "random") if name in baselines]
    header = "| pushed > 2 cm |" + "".join(f" {name} (%) |" for name in base_names)
    header += " paper PPO | paper PPO->GRPO |" if paper else ""
    lines = [
        f"Policy: {label}. Split: {report.get('split')} scenes (seed {report.get('seed')}); checkpoint: "
        f"{report.get('checkpoint', 'in memory')}. Success = first passage (spec); rates in %, [95% Wilson].",
        f"The policy saw: {report.get('observation', 'see the run config')}."
        + ("" if paper else f" Not the paper's setting{_because(report)}, so the paper's numbers are not shown."),
        *([f"Trained with (training only): {report['trained_with']}."] if report.get("trained_with") else []),
        "",
        "| Instruction | first passage (%) | n | at the end, 5 cm (%) | at the end, 0.02 m (%) | 0.02 m, first passage "
        "(%) | closest (m, median) | final (m, median) " + header,
        "|---|---|---|---|---|---|---|---|---|" + "---|" * len(base_names) + ("---|---|" if paper else ""),
    ]

    def base_cells(name):
        return "".join(
            f" {baselines[b]['per_instruction'][name]['rate']:.1f} |"
            if name in baselines[b]["per_instruction"]
            else " |"
            for b in base_names
        )

    def base_pooled(key):
        return "".join(f" {v:.1f} |" if (v := _headline(baselines[b])[key]) is not None else " |" for b in base_names)

    def paper_cells(ppo, grpo):
        return f" {ppo} | {grpo} |" if paper else ""

    for name, row in report["per_instruction"].items():
        ppo, grpo = PAPER["ppo"].get(name, ""), PAPER["ppo->grpo"].get(name, "")
        lines.append(
            f"| {name.capitalize()} | {_ci(row)} | {row['successes']}/{row['episodes']} | {row['final']['rate']:.1f} "
            f"| {row['final_tight']['rate']:.1f} | {row['tight']['rate']:.1f} | {row['closest_median_m']:.3f} "
            f"| {row['final_distance_median_m']:.3f} "
            f"| {row['pushed_over_2cm']} |" + base_cells(name) + paper_cells(ppo, grpo)
        )
    if report.get("direction_mean") is not None:
        lines.append(
            f"| **Four-direction mean** | {report['direction_mean']:.2f} | | | | | | | |"
            + base_pooled("direction_mean")
            + paper_cells(PAPER_MEANS["ppo"], PAPER_MEANS["ppo->grpo"])
        )
    if "move_to_object" in report:
        m = report["move_to_object"]
        lines.append(
            f"| **Move to <object>** | {_ci(m)} | {m['successes']}/{m['episodes']} | {_ci(m['final'])} "
            f"| {m['final_tight']['rate']:.1f} | {m['tight']['rate']:.1f} | | | |"
            + base_pooled("objects")
            + paper_cells("", PAPER["ppo->grpo"][OBJECT_ROW])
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
    if baselines:
        lines += baseline_markdown(report)
    if report.get("swap_control"):
        lines += swap_markdown(report["swap_control"])
    return "\n".join(lines) + "\n"


def _column(report: dict | None, name: str):
    if report is None:
        return None
    if name == "mean":
        return {"rate": report.get("direction_mean"), "ci95": report.get("direction_pooled_ci95")}
    if name == OBJECT_ROW:
        return report.get("move_to_object")
    return report["per_instruction"].get(name)


def _baseline_rates(report: dict | None, name: str) -> dict:
    """{baseline: rate (%)} of one Table 1 row, from a report's stay-put / random columns (same scenes)."""
    out = {}
    for baseline, summary in ((report or {}).get("baselines") or {}).items():
        cell = _column(summary, name)
        if cell is not None and cell.get("rate") is not None:
            out[baseline] = cell["rate"]
    return out


PAPER_PROTOCOL = (100, 50)  # test episodes per direction, per object (4 x 100, 8 x 50 = 400)


def protocol_episodes(report: dict) -> dict:
    """A report's test episodes: {"per_direction": [...], "per_object": [...], "objects": pooled} (the distinct
    counts of its rows), and "paper": whether they are the paper's PAPER_PROTOCOL (its 400 object episodes too)."""
    rows = report.get("per_instruction") or {}
    directions = sorted({(rows.get(name) or {}).get("episodes", 0) for name in DIRECTIONS})
    objects = sorted(
        {row.get("episodes", 0) for name, row in rows.items() if name.startswith(MOVE_TO) and name != OBJECT_ROW}
    )
    pooled = (report.get("move_to_object") or {}).get("episodes", 0)
    paper = directions == [PAPER_PROTOCOL[0]] and objects in ([], [PAPER_PROTOCOL[1]])
    paper = paper and pooled == PAPER_OBJECT_COUNTS[1]
    return {"per_direction": directions, "per_object": objects, "objects": pooled, "paper": paper}


def _protocol_line(table: dict) -> list[str]:
    """Table 1's line when a column's episodes are not the paper's protocol (none when both are)."""
    counts = table.get("protocol") or {}
    if all(c["paper"] for c in counts.values()):
        return []

    def said(values):
        return " or ".join(str(v) for v in values) or "0"

    told = "; ".join(
        f"{stage}: {said(c['per_direction'])} per direction, {said(c['per_object'])} per object ({c['objects']} in all)"
        for stage, c in counts.items()
        if not c["paper"]
    )
    return [
        f"Not the paper's protocol ({PAPER_PROTOCOL[0]} test episodes per direction, {PAPER_PROTOCOL[1]} per object, "
        f"{PAPER_OBJECT_COUNTS[1]} in all): {told}.",
        "",
    ]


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
        row = {"instruction": name, "paper": paper, "baselines": _baseline_rates(grpo or ppo, name)}
        for stage, cell in ours.items():
            if cell is None or cell.get("rate") is None:
                row[stage] = None
                continue
            row[stage] = {k: cell[k] for k in ("rate", "ci95", "successes", "episodes") if k in cell}
            for within in ("tight", "final"):  # within 0.02 m at some point; within the radius at the end
                if isinstance(cell.get(within), dict):
                    row[stage][within] = cell[within]["rate"]
            if paper[stage] is not None:
                row[stage]["delta_vs_paper_pp"] = cell["rate"] - paper[stage]
        if row["ppo"] is not None and row["ppo->grpo"] is not None:
            row["grpo_minus_ppo_pp"] = row["ppo->grpo"]["rate"] - row["ppo"]["rate"]
            low = (row["ppo"].get("ci95") or [row["ppo"]["rate"]])[0]
            row["grpo_below_ppo_interval"] = row["ppo->grpo"]["rate"] < low
        rows.append(row)
    sources = {
        stage: {
            k: r.get(k) for k in ("run", "checkpoint", "split", "seed", "init_from", "observation", "not_paper_because")
        }
        for stage, r in (("ppo", ppo), ("ppo->grpo", grpo))
        if r is not None
    }
    controls = {
        stage: r["swap_control"] for stage, r in (("ppo", ppo), ("ppo->grpo", grpo)) if r and r.get("swap_control")
    }
    protocol = {stage: protocol_episodes(r) for stage, r in (("ppo", ppo), ("ppo->grpo", grpo)) if r is not None}
    return {
        "rows": rows,
        "sources": sources,
        "protocol": protocol,
        "swap_control": controls,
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
    baselines = [b for b in ("stay", "random") if any(b in row.get("baselines", {}) for row in table["rows"])]
    base_header = "".join(f" {b} (%) |" for b in baselines)
    lines = _protocol_line(table)
    if comparable:
        lines += [
            "| Instruction | ours PPO (%) | paper PPO (%) | Δ (pp) | ours PPO->GRPO (%) | paper PPO->GRPO (%) "
            "| Δ (pp) |" + base_header,
            "|---|---|---|---|---|---|---|" + "---|" * len(baselines),
        ]
    else:
        why = "; ".join(
            f"{stage}: {', '.join(src['not_paper_because'])}"
            for stage, src in table.get("sources", {}).items()
            if src.get("not_paper_because")
        )
        lines += [
            f"Not the paper's setting ({why or 'the policies did not see only the paper cameras and the instruction'})"
            ": the paper's columns are left out.",
            "",
            "| Instruction | ours PPO (%) | ours PPO->GRPO (%) |" + base_header,
            "|---|---|---|" + "---|" * len(baselines),
        ]
    for row in table["rows"]:
        name = {"mean": f"**Mean ({len(DIRECTIONS)} directions)**", OBJECT_ROW: "**Move to <object>**"}.get(
            row["instruction"], row["instruction"].capitalize()
        )
        rates = row.get("baselines", {})
        base_cells = "".join(f" {paper(rates.get(b))} |" for b in baselines)
        if comparable:
            lines.append(
                f"| {name} | {cell(row['ppo'])} | {paper(row['paper']['ppo'])} | {delta(row['ppo'])} "
                f"| {cell(row['ppo->grpo'])} | {paper(row['paper']['ppo->grpo'])} | {delta(row['ppo->grpo'])} |"
                + base_cells
            )
        else:
            lines.append(f"| {name} | {cell(row['ppo'])} | {cell(row['ppo->grpo'])} |" + base_cells)
    lines += _stage_two_lines(table["rows"])
    lines.append("")
    for stage, src in table["sources"].items():
        lines.append(
            f"- {stage}: run `{src.get('run')}`, checkpoint {src.get('checkpoint')}, {src.get('split')} "
            f"scenes, seed {src.get('seed')}"
            + (f", initialised from {src['init_from']}" if src.get("init_from") else "")
            + (f"; observation: {src['observation']}" if src.get("observation") else "")
        )
    for stage, control in table.get("swap_control", {}).items():
        lines.append(f"- {stage}, instruction control (the same move-to-<object> scenes): {swap_sentence(control)}")
    lines.append(
        "- Rates: first-passage success on held-out test scenes, [95% Wilson interval]; the mean row's "
        "interval pools the directional episodes."
        + (
            " Baselines on the same scenes: stay = the zero action (the tool holds its start), random = uniform "
            "actions."
            if baselines
            else ""
        )
        + (f" Paper move to <object>: {PAPER_OBJECT_COUNTS[0]}/{PAPER_OBJECT_COUNTS[1]}." if comparable else "")
    )
    return "\n".join(lines) + "\n"


def _stage_two_lines(rows: list[dict]) -> list[str]:
    """GRPO against the PPO it started from, per row: the change in first passage, whether it fell below PPO's
    interval, and how often each stays: within 0.02 m at some point, within the radius at the end."""
    if not any("grpo_minus_ppo_pp" in row for row in rows):
        return []

    def pct(x, key):
        return "-" if x is None or x.get(key) is None else f"{x[key]:.1f}"

    lines = [
        "",
        "| Instruction | GRPO - PPO (pp) | below PPO's interval | PPO within 0.02 m / at the end (%) "
        "| PPO->GRPO within 0.02 m / at the end (%) |",
        "|---|---|---|---|---|",
    ]
    for row in rows:
        if "grpo_minus_ppo_pp" not in row:
            continue
        name = {"mean": f"Mean ({len(DIRECTIONS)} directions)", OBJECT_ROW: "Move to <object>"}.get(
            row["instruction"], row["instruction"].capitalize()
        )
        ppo, grpo = row["ppo"], row["ppo->grpo"]
        lines.append(
            f"| {name} | {row['grpo_minus_ppo_pp']:+.2f} | {'**yes**' if row['grpo_below_ppo_interval'] else 'no'} "
            f"| {pct(ppo, 'tight')} / {pct(ppo, 'final')} | {pct(grpo, 'tight')} / {pct(grpo, 'final')} |"
        )
    return lines


def plot_learning_curve(records, png_path) -> bool:
    """The run's training curves (pooled, or per family when it logged families) and its validation points;
    False (nothing drawn) when there are no records."""
    if not records:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    families = [f for f in ("dir", "obj") if any(r.get(f"{f}/episodes") for r in records)]
    panels = [("success", "success rate"), ("episode_return", "episode return")]
    if families:
        panels += [("net_progress", "net progress per episode (m)"), ("closest", "closest approach (m)")]
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 4))
    labels = {"dir": "directions", "obj": "move to <object>"}
    for stage in sorted({r.get("stage", "ppo") for r in records}):
        rows = [r for r in records if r.get("stage", "ppo") == stage]
        steps = [r["env_steps"] for r in rows]
        for ax, (key, _) in zip(axes, panels):
            pooled = {"success": "success", "episode_return": "episode_return"}.get(key)
            if pooled and not families:
                ax.plot(steps, [r[pooled] for r in rows], label=f"{stage} train")
            family_key = {"episode_return": "return"}.get(key, key)
            for family in families:
                ax.plot(
                    steps,
                    [r.get(f"{family}/{family_key}", float("nan")) for r in rows],
                    label=f"{stage} train, {labels[family]}",
                )
        evals = [r for r in rows if r.get("val_success") is not None]
        if evals:
            val_steps = [r["env_steps"] for r in evals]
            axes[0].plot(val_steps, [r["val_success"] for r in evals], "o--", label=f"{stage} validation")
            for key, name in (("val/direction_mean", "directions"), ("val/move_to_object", "move to <object>")):
                if any(key in r for r in evals):
                    axes[0].plot(
                        val_steps, [r.get(key, float("nan")) for r in evals], "s:", label=f"{stage} validation, {name}"
                    )
    for ax, (_, title) in zip(axes, panels):
        ax.set_xlabel("env decisions")
        ax.set_title(title)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(png_path, dpi=100)
    plt.close(fig)
    return True
