"""mjx-cdpr-train: PPO / GRPO training from YAML configs with dotted overrides.

    mjx-cdpr-train                           # CPU: configs/cpu.yaml (tiny policy, PPO on directions)
                                             # GPU: configs/gpu.yaml PPO, then gpu_grpo.yaml from it
    mjx-cdpr-train cpu ppo.lr=1e-4 env.num_worlds=64
    mjx-cdpr-train gpu_grpo --init-from runs/gpu_ppo
    mjx-cdpr-train cpu --no-resume           # start over instead of resuming <out_dir>

A run directory holds config.json, metrics.jsonl, tensorboard/, checkpoints/{latest,best}/
and eval/. Re-running the same command resumes from the newest loadable checkpoint.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import shutil
import sys
import time

import jax
import numpy as np

from train import checkpoint as ckpt
from train.config import ConfigError, load_config
from train.metrics_log import MetricsLog
from train.sharding import maybe_initialize_distributed, replicate

TIMING_KEYS = ("sps", "wall_time", "update_time")


def init_from_checkpoint(trainer, init_from):
    """Loads LoRA / action head / log-std (everything the new model trains) from a previous stage."""
    path = pathlib.Path(init_from)
    if not path.exists():
        raise FileNotFoundError(f"--init-from {init_from}: no such directory")
    flat, meta = ckpt.load_params(path)
    trainable = ckpt.unflat_params(trainer.trainable, flat)
    want = meta.get("frozen_fingerprint")
    have = ckpt.fingerprint(trainer.frozen)
    if want is not None and not np.isclose(want, have, rtol=1e-5):
        raise ValueError(
            f"--init-from {init_from}: its frozen base (fingerprint {want:.6g}) differs from this run's "
            f"({have:.6g}); use the same policy.name / policy.seed / pretrained weights"
        )
    trainer.set_trainable(trainable, as_reference=True)
    return meta


def run_eval(trainer, cache: dict):
    """Held-out eval (eval seed stream), deterministic actions, episodes_per_instruction each."""
    from train.envs import BatchedEnv
    from train.evaluate import learned_policy, make_episode_runner, run_protocol, summarize

    cfg = trainer.cfg
    n = cfg.eval.episodes_per_instruction
    if "runner" not in cache:
        batch = n * len(trainer.env.instructions)
        env = BatchedEnv(trainer.env_cfg, batch, base_env_factory=trainer.base_env_factory, split="eval")
        cache["runner"] = make_episode_runner(env, learned_policy(trainer.agent, trainer.env_cfg.render))
        cache["batch"] = batch
    table = run_protocol(
        cache["runner"],
        (trainer.trainable, trainer.frozen),
        trainer.env.instructions,
        directions=n,
        per_object=n,
        batch_size=cache["batch"],
        seed=cfg.eval.seed,
    )
    episodes = sum(v["episodes"] for v in table.values())
    overall = sum(v["successes"] for v in table.values()) / episodes
    out = {"eval_success": overall, **{f"eval/{k}": v["rate"] / 100.0 for k, v in table.items()}}
    summary = summarize(table)
    if summary.get("direction_mean") is not None:
        out["eval/direction_mean"] = summary["direction_mean"] / 100.0
    return out


def train(
    cfg,
    *,
    init_from=None,
    resume: bool = True,
    mesh=None,
    base_env_factory=None,
    on_update=None,
    quiet: bool = False,
    trainer=None,
):
    """Runs cfg.num_updates updates (resuming when possible); returns {"run_dir", "records", ...}.

    `trainer`: an already built (and compiled) Trainer for the same config to reuse; its parameters are
    re-initialised or restored from the checkpoint exactly as a fresh one's would be."""
    from train.trainer import Trainer

    if init_from is not None and not pathlib.Path(init_from).exists():
        raise FileNotFoundError(f"--init-from {init_from}: no such directory")
    run_dir = pathlib.Path(cfg.out_dir)
    if not resume and run_dir.exists():
        shutil.rmtree(run_dir)
    if cfg.stage == "grpo" and init_from is None and not (run_dir / "checkpoints" / "latest").exists():
        raise ConfigError("stage grpo continues a PPO run: pass --init-from <ppo run dir>")
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.json").write_text(json.dumps(cfg.to_dict(), indent=2))
    if trainer is None:
        trainer = Trainer(cfg, mesh=mesh, base_env_factory=base_env_factory)
    else:
        trainer.reinitialize()
    start = 0
    restored = ckpt.restore_latest(run_dir / "checkpoints", trainer.trainable, trainer.opt_state) if resume else None
    if restored is not None:
        update, trainable, opt_state, meta = restored
        trainer.set_trainable(trainable, opt_state)
        if cfg.stage == "grpo" and meta.get("reference_from"):
            ref_flat, _ = ckpt.load_params(meta["reference_from"])
            trainer.ref_trainable = replicate(ckpt.unflat_params(trainer.trainable, ref_flat), trainer.mesh)
        start = update + 1
    elif init_from is not None:
        init_from_checkpoint(trainer, init_from)
    log = MetricsLog(run_dir, cfg.log.tensorboard, resume_from_update=start if restored is not None else None)
    saver = ckpt.Checkpointer(run_dir / "checkpoints", keep=cfg.checkpoint.keep)
    meta = {
        "stage": cfg.stage,
        "policy": cfg.policy.name,
        "policy_seed": cfg.policy.seed,
        "frozen_fingerprint": ckpt.fingerprint(trainer.frozen),
        "reference_from": str(pathlib.Path(init_from).absolute()) if init_from else None,
    }
    if restored is not None:
        meta["reference_from"] = restored[3].get("reference_from")
    progress = None
    if cfg.log.progress and not quiet:
        from tqdm import tqdm

        progress = tqdm(total=cfg.num_updates, initial=start, desc=f"{cfg.stage} {run_dir.name}", unit="update")
    records, eval_cache = [], {}
    try:
        for update in range(start, cfg.num_updates):
            began = time.perf_counter()
            metrics = trainer.step(update)
            elapsed = time.perf_counter() - began
            record = {
                "update": update,
                "stage": cfg.stage,
                "env_steps": (update + 1) * trainer.env_steps_per_update,
                **metrics,
                "update_time": elapsed,
                "sps": trainer.env_steps_per_update * cfg.env_config().chunk / elapsed,
            }
            last = update == cfg.num_updates - 1
            if cfg.eval.every and ((update + 1) % cfg.eval.every == 0 or last):
                record.update(run_eval(trainer, eval_cache))
            log.write(record)
            records.append(record)
            if (update + 1) % cfg.checkpoint.every == 0 or last:
                saver.save(
                    update,
                    trainer.trainable,
                    trainer.opt_state,
                    dict(meta, metrics=_jsonable(record)),
                    eval_success=record.get("eval_success"),
                )
            if progress is not None:
                progress.set_postfix(
                    success=f"{record['success']:.2f}",
                    ret=f"{record['episode_return']:.2f}",
                    sps=f"{record['sps']:.0f}",
                )
                progress.update(1)
            if on_update is not None:
                on_update(update)
    finally:
        if progress is not None:
            progress.close()
        saver.close()
        log.close()
    return {"run_dir": str(run_dir), "records": records, "trainer": trainer, "start": start}


def _jsonable(record):
    return {k: v for k, v in record.items() if isinstance(v, (int, float, str))}


def _eval_line(report: dict) -> str:
    """'direction mean 62.5% (left 50, right 75, ...)' from an evaluate_run report."""
    rates = ", ".join(f"{k} {v['rate']:.0f}" for k, v in report["per_instruction"].items())
    mean = report.get("direction_mean")
    head = f"direction mean {mean:.1f}%" if mean is not None else "success"
    return f"{head} ({rates})"


def enable_compile_cache():
    """Persistent XLA cache, so re-running a command (e.g. to resume) skips the multi-minute CPU compile."""
    import os

    if not jax.config.jax_compilation_cache_dir:
        jax.config.update("jax_compilation_cache_dir", os.path.expanduser("~/.cache/mjx_cdpr_jax"))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 2.0)


def default_plan():
    """(config name, stage list) for a bare `mjx-cdpr-train`: GPU recipe or the CPU demo."""
    on_gpu = any(d.platform == "gpu" for d in jax.devices())
    return ["gpu", "gpu_grpo"] if on_gpu else ["cpu"]


def parse_args(argv):
    p = argparse.ArgumentParser(
        prog="mjx-cdpr-train", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("items", nargs="*", help="[config name or .yaml] then dotted overrides (key=value)")
    p.add_argument("--stage", choices=("ppo", "grpo"), default=None, help="override the config's stage")
    p.add_argument("--init-from", default=None, help="checkpoint/run dir of the previous stage (grpo)")
    p.add_argument("--out", default=None, help="run directory (default: the config's out_dir)")
    p.add_argument("--no-resume", action="store_true", help="delete the run directory and start over")
    p.add_argument("--no-eval", action="store_true", help="skip the final validator")
    return p.parse_args(argv)


def main(argv=None):
    args = parse_args(sys.argv[1:] if argv is None else argv)
    names = [i for i in args.items if "=" not in i]
    overrides = [i for i in args.items if "=" in i]
    if len(names) > 1:
        raise SystemExit(f"give at most one config name, got {names}")
    if args.init_from is not None and not pathlib.Path(args.init_from).exists():
        raise SystemExit(f"error: --init-from {args.init_from}: no such directory")
    maybe_initialize_distributed()
    enable_compile_cache()
    plan = names or default_plan()
    init_from = args.init_from
    try:
        for name in plan:
            extra = list(overrides)
            if args.stage:
                extra.append(f"stage={args.stage}")
            if args.out:
                extra.append(f"out_dir={args.out}" if len(plan) == 1 else f"out_dir={args.out}/{name}")
            cfg = load_config(name, extra)
            print(
                f"[mjx-cdpr-train] {name}: stage {cfg.stage}, {cfg.num_worlds} worlds, policy {cfg.policy.name}, "
                f"{cfg.num_updates} updates, devices {cfg.mesh.devices or jax.device_count()} "
                f"({jax.default_backend()}) "
                f"-> {cfg.out_dir}",
                flush=True,
            )
            result = train(cfg, init_from=init_from, resume=not args.no_resume)
            records = result["records"]
            summary = None
            if records:
                first, last = records[0], records[-1]
                summary = (
                    f"[mjx-cdpr-train] {name}: train success {first['success']:.2f} -> {last['success']:.2f} "
                    f"(updates {first['update']}..{last['update']}), "
                    f"return {first['episode_return']:.2f} -> {last['episode_return']:.2f}"
                )
                print(summary, flush=True)
            if not args.no_eval:
                from train.evaluate import evaluate_run

                flat, _ = ckpt.load_params(pathlib.Path(cfg.out_dir) / "checkpoints")
                n = cfg.eval.episodes_per_instruction
                report = evaluate_run(
                    cfg,
                    flat,
                    pathlib.Path(cfg.out_dir) / "eval",
                    directions=n,
                    per_object=n if cfg.env_config().instructions == "all" else 0,
                    videos=0,
                    metrics_path=pathlib.Path(cfg.out_dir) / "metrics.jsonl",
                )
                print((pathlib.Path(cfg.out_dir) / "eval" / "eval.md").read_text())
                if summary is not None:
                    print(f"{summary}; held-out eval {_eval_line(report)}")
            print(
                f"[mjx-cdpr-train] outputs: {pathlib.Path(cfg.out_dir).absolute()} "
                f"(metrics.jsonl, tensorboard/, checkpoints/, eval/)"
            )
            init_from = cfg.out_dir
    except (ConfigError, FileNotFoundError) as err:
        raise SystemExit(f"error: {err}") from None


if __name__ == "__main__":
    main()
