"""mjx-cdpr-train: PPO / GRPO training from YAML configs with dotted overrides.

    mjx-cdpr-train                           # the paper's two stages, PPO then GRPO from its selected checkpoint,
                                             # then Table 1 and Figure 1 of the pair (in the second's eval/):
                                             # CPU: cpu_pixels_objects, then cpu_pixels_objects_grpo
                                             # GPU: gpu, then gpu_grpo
    mjx-cdpr-train cpu ppo.lr=1e-4 num_worlds=64
    mjx-cdpr-train gpu_grpo --init-from runs/gpu_ppo
    mjx-cdpr-train cpu --no-resume           # start over: the old run is moved to <out_dir>.old-<time>

A run directory holds config.json, metrics.jsonl, tensorboard/, checkpoints/{latest,best}/ and
eval/ (test.md, test.json: the selected checkpoint on test scenes). Re-running the same command
resumes from the newest loadable checkpoint. Flags and key=value overrides may come in any order.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import jax

from train.cli.common import OneLineParser, enable_compile_cache
from train.run.backend import check_backend, default_plan
from train.run.config import ConfigError, load_config
from train.run.sharding import maybe_initialize_distributed


def parse_args(argv):
    p = OneLineParser(prog="mjx-cdpr-train", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("items", nargs="*", help="[config name or .yaml] then dotted overrides (key=value)")
    p.add_argument("--stage", choices=("ppo", "grpo"), default=None, help="override the config's stage")
    p.add_argument("--init-from", default=None, help="run dir (or checkpoints dir) of the previous stage (grpo)")
    p.add_argument("--out", default=None, help="run directory (default: the config's out_dir)")
    p.add_argument("--no-resume", action="store_true", help="start over; the old run is moved aside, not deleted")
    p.add_argument("--no-eval", action="store_true", help="skip the final test table")
    p.add_argument("--cpu", action="store_true", help="train on the CPU even when an NVIDIA GPU is present")
    p.add_argument("--debug", action="store_true", help="show tracebacks instead of one-line errors")
    return p.parse_intermixed_args(argv)


def _summary(name: str, records: list) -> str | None:
    if not records:
        return None
    first, last = records[0], records[-1]
    return (
        f"[mjx-cdpr-train] {name}: train success {first['success']:.2f} -> {last['success']:.2f} "
        f"(updates {first['update']}..{last['update']}), "
        f"return {first['episode_return']:.2f} -> {last['episode_return']:.2f}"
    )


def _test_line(report: dict) -> str:
    """'direction mean 62.5%; move to <object> 12.0%, at the end 8.0% (move left 50, ...)' from a test report."""
    rates = ", ".join(f"{k} {v['rate']:.0f}" for k, v in report["per_instruction"].items())
    head = f"direction mean {report['direction_mean']:.1f}%" if report.get("direction_mean") is not None else ""
    objects = ""
    if "move_to_object" in report:
        rates = report["move_to_object"]
        objects = f"; move to <object> {rates['rate']:.1f}%, at the end {rates['final']['rate']:.1f}%"
    return f"{head}{objects} ({rates})"


def run(args) -> int:
    from train.cli.common import path_option

    out = path_option("--out", args.out)
    names = [i for i in args.items if "=" not in i]
    overrides = [i for i in args.items if "=" in i]
    if len(names) > 1:
        raise ConfigError(
            f"give at most one config name, then dotted key=value overrides; got {names} "
            f"({names[1]!r} is neither: overrides look like {names[1]}=VALUE)"
        )
    backend = check_backend(args.cpu)
    maybe_initialize_distributed()
    enable_compile_cache()
    plan = names or default_plan()
    stages = []  # every stage's config first: a mistake in the second is found before the first trains
    for name in plan:
        extra = list(overrides) + ([f"stage={args.stage}"] if args.stage else [])
        cfg = load_config(name, extra)
        if out is not None:  # the path as given, not read as YAML ("exp #2", 123, 2026-12-24)
            cfg = cfg.replace(out_dir=str(out if len(plan) == 1 else out / name))
        stages.append((name, cfg))

    trained = set()

    def train(index: int, final_eval: bool) -> dict:
        """Stage `index` in this process; --no-resume starts a stage over only the first time (a second call, for
        its table, resumes what the first trained)."""
        name, cfg = stages[index]
        init_from = args.init_from if index == 0 else stages[index - 1][1].out_dir
        resume = index in trained or not args.no_resume
        trained.add(index)
        return _train_stage(name, cfg, backend, init_from, resume=resume, final_eval=final_eval)

    pair = [cfg.stage for _, cfg in stages] == ["ppo", "grpo"]
    if not names and pair and backend == "cpu" and not args.no_eval:
        two_stages_beside(train, lambda: _TableBeside(args, stages[0], overrides), _has_table(stages[0][1]))
    else:
        for index in range(len(stages)):
            train(index, final_eval=not args.no_eval)
    if not args.no_eval and pair:
        _write_pair(stages[0][1], stages[1][1])
    return 0


def _train_stage(name, cfg, backend, init_from, *, resume: bool, final_eval: bool) -> dict:
    """One stage (fit), its summary and, when it has one, its test table on stdout."""
    from train.run.loop import fit

    def announce(trainer):  # once fit has checked the inputs, the mesh and the policy
        print(
            f"[mjx-cdpr-train] {name}: stage {cfg.stage}, {cfg.num_worlds} worlds, policy {cfg.policy.name}, "
            f"{cfg.num_updates} updates on {trainer.num_devices} device(s) "
            f"({backend}: {jax.devices()[0].device_kind}) -> {cfg.out_dir}",
            flush=True,
        )

    result = fit(cfg, init_from=init_from, resume=resume, final_eval=final_eval, on_ready=announce)
    summary = _summary(name, result["records"])
    if summary:
        print(summary, flush=True)
    if result["test"] is not None:
        print((pathlib.Path(cfg.out_dir) / "eval" / "test.md").read_text())
        print(f"[mjx-cdpr-train] {name}: test scenes, {result['test']['checkpoint']}: {_test_line(result['test'])}")
    print(
        f"[mjx-cdpr-train] outputs: {pathlib.Path(cfg.out_dir).absolute()} "
        f"(metrics.jsonl, tensorboard/, checkpoints/, eval/)",
        flush=True,
    )
    return result


def _has_table(cfg) -> bool:
    return (pathlib.Path(cfg.out_dir) / "eval" / "test.json").is_file()


def two_stages_beside(train, start_first_table, first_has_table: bool) -> None:
    """The two stages on a CPU, the first stage's test table beside the second's training: MJX-Warp's CPU physics
    runs on one core, so a second process doing physics nearly doubles what two cores get done. `train(index,
    final_eval)` runs stage `index` in this process; `start_first_table()` starts the process that writes the
    first stage's table (the same command, resuming the finished run) and returns it (.wait() -> exit code).
    A table that did not come (that process failed) is made here, before the second stage's own."""
    train(0, final_eval=first_has_table)  # a finished stage's table stands
    beside = None if first_has_table else start_first_table()
    try:
        train(1, final_eval=False)
        if beside is not None:
            code, beside = beside.wait(), None
            if code != 0:
                print(f"[mjx-cdpr-train] the first stage's test table failed beside the second (exit {code}): here")
                train(0, final_eval=True)
        train(1, final_eval=True)  # after the first table, so that it takes over its baselines
    finally:
        if beside is not None:  # stopped early (Ctrl-C, an error): stop the table too; a rerun makes it
            beside.terminate()
            beside.wait()


class _TableBeside:
    """The first stage's test table in a child process (its output to <run>/eval/test.log, shown when it ends)."""

    def __init__(self, args, stage, overrides):
        import subprocess
        import time

        name, cfg = stage
        self.name, self.log = name, pathlib.Path(cfg.out_dir) / "eval" / "test.log"
        self.log.parent.mkdir(parents=True, exist_ok=True)
        command = [sys.executable, "-m", "train.cli.train", name, *overrides, "--out", str(cfg.out_dir)]
        command += [f"--{flag}" for flag in ("cpu", "debug") if getattr(args, flag)]
        command += ["--stage", args.stage] if args.stage else []
        command += ["--init-from", args.init_from] if args.init_from else []
        self.started = time.perf_counter()
        with open(self.log, "w") as log:
            self.process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT)
        print(f"[mjx-cdpr-train] {name}: its test table runs beside the next stage (log: {self.log})", flush=True)

    def wait(self) -> int:
        import time

        code = self.process.wait()
        print(self.log.read_text(), end="", flush=True)
        seconds = time.perf_counter() - self.started
        print(f"[mjx-cdpr-train] {self.name}: test table beside the next stage, exit {code}, {seconds:.0f} s")
        return code

    def terminate(self) -> None:
        self.process.terminate()


def _write_pair(ppo_cfg, grpo_cfg) -> None:
    """The paper's Table 1 of the two stages and Figure 1 of the second -> <second stage>/eval/."""
    from train.eval.evaluate import one_world_policy, write_table1
    from train.eval.figure import object_figure
    from train.run.checkpoint import load_selected
    from train.run.trainer import restore_policy

    out = pathlib.Path(grpo_cfg.out_dir) / "eval"
    write_table1(ppo_cfg.out_dir, grpo_cfg.out_dir, out)
    print((out / "table1.md").read_text())
    flat, _ = load_selected(pathlib.Path(grpo_cfg.out_dir), "best")
    agent, params, _ = restore_policy(grpo_cfg, flat)
    env_cfg = grpo_cfg.env.replace(instructions="all")
    object_figure(out / "figure1.png", env_cfg, one_world_policy(agent, params, env_cfg.render), grpo_cfg.eval.seed)
    print(f"[mjx-cdpr-train] Table 1 and Figure 1: {out / 'table1.md'}, {out / 'figure1.png'}", flush=True)


def main(argv=None):
    from train.cli.common import run_cli
    from train.run.checkpoint import CheckpointError
    from train.run.loop import NonFiniteError

    args = parse_args(sys.argv[1:] if argv is None else argv)
    return run_cli(run, args, (ConfigError, OSError, ValueError, CheckpointError, NonFiniteError))


if __name__ == "__main__":
    sys.exit(main())
