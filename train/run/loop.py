"""The training loop as a library: updates, logging, checkpoints, validation and the final test table.

API:
    fit(cfg, *, init_from=None, resume=True, mesh=None, base_env_factory=None, on_update=None,
        quiet=False, trainer=None, final_eval=True, on_ready=None) -> {"run_dir", "records", "trainer", "start",
        "test"}
    init_from_checkpoint(trainer, run_or_checkpoint_dir) -> meta of the loaded checkpoint
    evaluation(trainer, cache) -> Validator for the run's policy (compiled once per run)

Checkpoints are selected on validation scenes (eval.every > 0: `val_success` every eval.every updates
and after the last; the best is kept under checkpoints/best). The final table runs the selected
checkpoint on test scenes (eval/test.json, eval/test.md), with the trainer's model, env and compiled
validator still in memory. `--init-from RUN` starts from RUN's selected checkpoint (best, else latest).
"""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import sys
import time

from mjx_cdpr.instructions import INSTRUCTIONS
from train.run import checkpoint as ckpt
from train.run.config import ConfigError, check_training, saved_config_tree
from train.run.metrics import MetricsLog, read_metrics
from train.run.rundir import RunLock, check_run_dir, claim_run_dir, discard_run
from train.run.sharding import replicate


def init_from_checkpoint(trainer, init_from):
    """Loads LoRA / action head / log-std (everything the new model trains) from a previous stage."""
    import numpy as np

    flat, meta = ckpt.load_params(pathlib.Path(init_from), prefer="best")
    _refuse_dropped_weights(init_from, flat, ckpt.flat_params(trainer.trainable))
    # An auxiliary head the previous stage did not have starts fresh (it only shapes training).
    trainable = ckpt.unflat_params(trainer.trainable, flat, allow_missing=("aux_head",))
    want = meta.get("frozen_fingerprint")
    have = ckpt.fingerprint(trainer.frozen)
    if want is not None and not np.isclose(want, have, rtol=1e-5):
        raise ValueError(
            f"--init-from {init_from}: its frozen base (fingerprint {want:.6g}) differs from this run's "
            f"({have:.6g}); use the same policy.name / policy.seed / pretrained weights"
        )
    trainer.set_trainable(trainable, as_reference=True)
    return meta


# Weights of the --init-from run this run's model may leave out: what only trains (PPO's value head, for a GRPO
# stage; an auxiliary head a GRPO stage does not keep). Any other weight it lacks would be dropped unseen.
DROPPABLE = ("value_head", "aux_head")

# The setting that gives a model each group of weights (the first part of their dotted name).
WEIGHT_SETTINGS = {"proprio_projector": "policy.overrides.proprio_dim"}


def _refuse_dropped_weights(init_from, saved: dict, model: dict) -> None:
    """Refuses (ConfigError, one line) an --init-from run holding weights this run's model has no place for, but
    DROPPABLE, naming them and the setting that makes them."""
    dropped = sorted(name for name in set(saved) - set(model) if name.split(".")[0] not in DROPPABLE)
    if not dropped:
        return
    groups = sorted({name.split(".")[0] for name in dropped})
    settings = ", ".join(sorted({WEIGHT_SETTINGS.get(g, "policy.name / policy.overrides") for g in groups}))
    raise ConfigError(
        f"--init-from {init_from}: this run's model has no place for {len(dropped)} of its trained weights "
        f"({', '.join(dropped)}): set {settings} as that run did"
    )


def evaluation(trainer, cache: dict):
    """The run's Validator: all twelve instructions when the run trains on them or evaluates objects."""
    from train.eval.validator import Validator, learned_policy

    if "validator" not in cache:
        cfg = trainer.cfg
        env_cfg = trainer.env_cfg.replace(instructions="all")
        n = cfg.eval.episodes_per_instruction
        batch = min(cfg.eval.batch_size, n * len(env_cfg_instructions(env_cfg)))
        cache["validator"] = Validator(env_cfg, learned_policy(trainer.agent), batch, trainer.base_env_factory)
    return cache["validator"]


def env_cfg_instructions(env_cfg):
    from mjx_cdpr.tasks import instruction_set

    return instruction_set(env_cfg.instructions)


def _per_object(trainer) -> int:
    """Validation covers what the run trains on (checkpoints are selected on it)."""
    return trainer.cfg.eval.episodes_per_object if trainer.env_cfg.instructions == "all" else 0


def rate_scalars(prefix: str, table: dict, summary: dict) -> dict:
    """<prefix>/<instruction>, <prefix>/direction_mean and <prefix>/move_to_object as fractions, from a
    per-instruction table and its summary (validator.summarize, or a report holding both)."""
    out = {f"{prefix}/{name}": row["rate"] / 100.0 for name, row in table.items()}
    if summary.get("direction_mean") is not None:
        out[f"{prefix}/direction_mean"] = summary["direction_mean"] / 100.0
    if "move_to_object" in summary:
        out[f"{prefix}/move_to_object"] = summary["move_to_object"]["rate"] / 100.0
    return out


def validate(trainer, cache: dict) -> dict:
    """val_success (the mean over episodes) and val/<instruction> rates, on the validation stream."""
    from train.eval.validator import summarize, summarize_episodes

    cfg = trainer.cfg
    validator = evaluation(trainer, cache)
    episodes = validator.run(
        (trainer.trainable, trainer.frozen),
        "val",
        directions=cfg.eval.episodes_per_instruction,
        per_object=_per_object(trainer),
        seed=cfg.eval.seed,
    )
    table = summarize_episodes(episodes, validator.instructions)
    return {"val_success": float(episodes.fields["success"].mean()), **rate_scalars("val", table, summarize(table))}


def test_table(trainer, cache: dict, checkpoint: str, log=None) -> dict:
    """The paper's protocol on test scenes for the trainer's current parameters, beside the stay-put and random
    baselines -> eval/test.{json,md} (evaluate.write_evaluation, the writer mjx-cdpr-eval uses too)."""
    from train.eval.evaluate import write_evaluation
    from train.eval.report import evaluation_meta

    cfg = trainer.cfg
    meta = evaluation_meta(
        cfg,
        trainer.env_cfg,
        trainer.policy_cfg,
        split="test",
        seed=cfg.eval.seed,
        checkpoint=checkpoint,
        init_from=trainer.init_from,
    )
    result = write_evaluation(
        pathlib.Path(cfg.out_dir) / "eval",
        "test",
        evaluation(trainer, cache),
        (trainer.trainable, trainer.frozen),
        meta,
        directions=cfg.eval.test_directions,
        per_object=cfg.eval.test_per_object,
        seed=cfg.eval.seed,
        baselines=cfg.eval.baselines,
        base_env_factory=trainer.base_env_factory,
        progress=progress_bars(cfg),
        records=read_metrics(cfg.out_dir),
        baselines_from=_init_run_report(trainer.init_from),
    )
    if log is not None:
        scalars = rate_scalars("test", result["per_instruction"], result)
        log.scalars(scalars, step=trainer.env_steps_per_update * cfg.num_updates)
    return result


def fit(
    cfg,
    *,
    init_from=None,
    resume: bool = True,
    mesh=None,
    base_env_factory=None,
    on_update=None,
    quiet: bool = False,
    trainer=None,
    final_eval: bool = True,
    on_ready=None,
):
    """Runs cfg.num_updates updates (resuming when possible), then the test table of the selected
    checkpoint. `trainer`: an already built (and compiled) Trainer for the same config to reuse; its
    parameters are re-initialised or restored exactly as a fresh one's would be. `on_ready(trainer)`: called
    once the inputs are checked and the model is built (the mesh and the policy's sizes checked by Trainer),
    before anything in out_dir is moved or written. A new run whose first update fails (e.g. non-finite values)
    leaves out_dir as it was (_undo_new_run). The run folder is locked while fit runs (rundir.RunLock): a second
    trainer on it is refused."""
    lock, interrupts = RunLock(), _Interrupts()
    try:
        with interrupts:
            return _fit(
                cfg,
                lock,
                interrupts,
                init_from=init_from,
                resume=resume,
                mesh=mesh,
                base_env_factory=base_env_factory,
                on_update=on_update,
                quiet=quiet,
                trainer=trainer,
                final_eval=final_eval,
                on_ready=on_ready,
            )
    except KeyboardInterrupt as err:  # every file of the run is closed (_fit's finally): say where it stands
        raise Interrupted(_interrupted_line(cfg)) from err
    finally:
        lock.release()


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) stopped fit: the run keeps its checkpoints, as a kill (SIGTERM) leaves them; the message says
    which update the same command resumes after."""


def _interrupted_line(cfg) -> str:
    run_dir = pathlib.Path(cfg.out_dir)
    root = run_dir / "checkpoints" / "latest"
    steps = sorted(int(p.name) for p in root.iterdir() if p.name.isdigit()) if root.is_dir() else []
    if not steps:
        return f"interrupted (Ctrl-C): {run_dir} has no checkpoint yet; the same command starts it again"
    return (
        f"interrupted (Ctrl-C): {run_dir} keeps its checkpoint of update {steps[-1] + 1}/{cfg.num_updates}; "
        "the same command resumes after it"
    )


class _Interrupts:
    """While fit runs (in the main thread), Ctrl-C raises KeyboardInterrupt as usual (but inside deferred(): at its
    end) and is also remembered, so that one a library swallows still stops the run at the next update (check)."""

    def __init__(self):
        self.hit, self.previous, self.holding = False, None, False

    def _handler(self, signum, frame):
        self.hit = True
        if not self.holding:
            raise KeyboardInterrupt

    def check(self) -> None:
        if self.hit:
            raise KeyboardInterrupt

    @contextlib.contextmanager
    def deferred(self):
        """A Ctrl-C inside is raised at its end (check), once what it writes is written."""
        self.holding = True
        try:
            yield
        finally:
            self.holding = False
        self.check()

    def __enter__(self):
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            self.previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc):
        import signal

        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)
        return False


def _fit(
    cfg, lock, interrupts, *, init_from, resume, mesh, base_env_factory, on_update, quiet, trainer, final_eval, on_ready
):
    from train.run.trainer import Trainer

    # Every check comes before anything in out_dir is moved, created or written (config.json included):
    # paths, the stage, the run folder's lock, the mesh, the model (Trainer), then the checkpoint to resume.
    run_dir, newest = _check_run_inputs(cfg, init_from, resume)
    lock.hold(run_dir)
    if trainer is None:  # Trainer checks that the mesh divides the worlds and that the policy fits the env
        trainer = Trainer(cfg, mesh=mesh, base_env_factory=base_env_factory)
    else:
        trainer.reinitialize()
    if on_ready is not None:
        on_ready(trainer)
    if newest is not None:  # the frozen base, before restore_latest moves anything
        _check_resumable(cfg, trainer, newest, run_dir)
    start, restored = _restore_or_init(cfg, trainer, run_dir, init_from, resume)
    aside = None
    if resume:  # best saves of the updates this run redoes are not its history
        ckpt.set_aside_best_after(run_dir / "checkpoints", start - 1)
    else:
        aside = discard_run(run_dir, init_from)
    existed = run_dir.exists()
    fresh = not existed or not any(run_dir.iterdir())  # this call makes the run: undone if its first update fails
    claim_run_dir(run_dir, init_from)
    lock.hold(run_dir)  # a new folder's marker, or the one that replaced a run --no-resume moved aside
    (run_dir / "config.json").write_text(json.dumps(cfg.to_dict(), indent=2))
    log = MetricsLog(run_dir, cfg.log.tensorboard, resume_from_update=start if restored is not None else None)
    saver = ckpt.Checkpointer(run_dir / "checkpoints", keep=cfg.checkpoint.keep)
    meta = _checkpoint_meta(cfg, trainer, init_from, restored)
    progress = None
    if progress_bars(cfg) and not quiet:
        from tqdm import tqdm

        progress = tqdm(total=cfg.num_updates, initial=start, desc=f"{cfg.stage} {run_dir.name}", unit="update")
    records, eval_cache, test, finished = [], {}, None, False
    began_run = time.perf_counter()
    try:
        if cfg.stage_section.aux_warmup_steps and restored is None:  # a fresh run, or one from --init-from
            curve = trainer.aux_warm_up(log=(lambda line: None) if quiet else (lambda line: print(line, flush=True)))
            (run_dir / "aux_warmup.json").write_text(json.dumps({"curve": curve}, indent=1) + "\n")
        pace = Pace(start)
        for update in range(start, cfg.num_updates):
            interrupts.check()  # a Ctrl-C swallowed in the warm-up or the last update stops the run here
            began = time.perf_counter()
            metrics = sampled(trainer.step(update))
            elapsed = time.perf_counter() - began
            _stop_if_not_finite(update, metrics, trainer.trainable)
            record = {
                "update": update,
                "stage": cfg.stage,
                "env_steps": (update + 1) * trainer.env_steps_per_update,
                **metrics,
                "update_time": elapsed,
                "sps": trainer.env_steps_per_update * trainer.env_cfg.chunk / elapsed,
                "wall_time": time.perf_counter() - began_run,
            }
            out_of_time = cfg.max_minutes > 0 and time.perf_counter() - began_run > 60 * cfg.max_minutes
            last = update == cfg.num_updates - 1 or out_of_time
            if out_of_time and not quiet:
                print(
                    f"[{cfg.stage} {run_dir.name}] max_minutes={cfg.max_minutes} reached after update {update + 1}; "
                    "stopping (re-run with a larger max_minutes to continue)",
                    flush=True,
                )
            if cfg.eval.every and ((update + 1) % cfg.eval.every == 0 or last):
                record.update(validate(trainer, eval_cache))
            with interrupts.deferred():  # a finished update's line and its checkpoint are written both, or neither
                log.write(record)
                records.append(record)
                if (update + 1) % cfg.checkpoint.every == 0 or last:
                    saver.save(
                        update,
                        trainer.trainable,
                        trainer.opt_state,
                        dict(meta, update=update, metrics=_jsonable(record)),
                        val_success=record.get("val_success"),
                    )
            if progress is not None:
                progress.set_postfix(
                    success=f"{record['success']:.2f}",
                    ret=f"{record['episode_return']:.2f}",
                    sps=f"{record['sps']:.0f}",
                )
                progress.update(1)
            elif not quiet:  # a log file instead of a terminal: one line per update
                left = pace.left(update, cfg.num_updates, time.perf_counter())
                print(_update_line(cfg, run_dir, record, elapsed, left), flush=True)
            if on_update is not None:
                on_update(update)
            if out_of_time:
                break
        interrupts.check()
        done_before = start >= cfg.num_updates and (run_dir / "eval" / "test.json").exists()
        if final_eval and done_before:  # a finished run resumed: its table stands
            from policies.weights import read_json

            test = read_json(run_dir / "eval" / "test.json")
        elif final_eval:
            test = _final_test(trainer, cfg, run_dir, eval_cache, log)
        finished = True
    finally:
        if progress is not None:
            progress.close()
        saver.close()
        log.close()
        if fresh and not records and not finished:  # e.g. non-finite values at its first update
            _undo_new_run(run_dir, existed, aside)
    return {"run_dir": str(run_dir), "records": records, "trainer": trainer, "start": start, "test": test}


def _undo_new_run(run_dir: pathlib.Path, keep_folder: bool, aside) -> None:
    """A run this call made that stopped at its first update: what it wrote goes (the folder too, unless it was
    there, empty, before) and the run --no-resume moved aside comes back, so the folder is as it was."""
    import shutil

    for entry in list(run_dir.iterdir()):
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry)
        else:
            entry.unlink()
    if not keep_folder:
        run_dir.rmdir()
    if aside is not None:
        os.replace(aside, run_dir)


def _check_run_inputs(cfg, init_from, resume: bool):
    """(run folder, meta of its newest save or None) after the checks that need no model: the --init-from
    path, the settings (check_training, the policy's config and tokenizer), the run folder, its metrics, the stage,
    the newest save's settings. Nothing is moved or written."""
    from train.run.trainer import policy_config, policy_tokenizer

    if init_from is not None and not pathlib.Path(init_from).exists():
        raise FileNotFoundError(f"--init-from {init_from}: no such directory")
    if init_from is not None and not pathlib.Path(init_from).is_dir():
        raise ConfigError(
            f"--init-from {init_from} is a file, not a folder: give the previous stage's run folder "
            "(or its checkpoints/ folder)"
        )
    check_training(cfg)
    pcfg = policy_config(cfg, cfg.env, value_head=cfg.stage == "ppo")  # the policy's settings, before it is built
    if not cfg.policy.pretrained:
        policy_tokenizer(cfg, pcfg)
    run_dir = pathlib.Path(cfg.out_dir)
    check_run_dir(run_dir, init_from)
    if resume and (run_dir / "metrics.jsonl").exists():
        read_metrics(run_dir)  # a line that is not a record is refused before anything is written
    resumable = resume and (run_dir / "checkpoints" / "latest").exists()
    if cfg.stage == "grpo" and init_from is None and not resumable:
        raise ConfigError("stage grpo continues a PPO run: pass --init-from <ppo run dir>")
    newest = _newest_meta(run_dir) if resume else None
    if newest is not None:  # the settings, before the model is built and before restore_latest moves anything
        _check_resumable(cfg, None, newest, run_dir)
    return run_dir, newest


def _restore_or_init(cfg, trainer, run_dir, init_from, resume: bool):
    """(first update to run, restore_latest's result or None): the trainer's parameters from the run's newest
    loadable save (resume), else from the --init-from run's selected checkpoint, else as initialised."""
    restored = ckpt.restore_latest(run_dir / "checkpoints", trainer.trainable, trainer.opt_state) if resume else None
    if cfg.stage == "grpo" and init_from is None and restored is None:
        raise ConfigError(
            f"stage grpo continues a PPO run: {run_dir} has no loadable GRPO checkpoint; pass --init-from <ppo run dir>"
        )
    if restored is not None:
        update, trainable, opt_state, meta = restored
        _check_resumable(cfg, trainer, meta, run_dir)
        trainer.set_trainable(trainable, opt_state)
        if cfg.stage == "grpo" and meta.get("reference_from"):
            ref_flat, _ = ckpt.load_params(meta["reference_from"], prefer="best")
            trainer.ref_trainable = replicate(ckpt.unflat_params(trainer.trainable, ref_flat), trainer.mesh)
        trainer.init_from = meta.get("init_from_checkpoint")
        return update + 1, restored
    if init_from is not None:
        init_meta = init_from_checkpoint(trainer, init_from)
        trainer.init_from = f"{pathlib.Path(init_from)} update {init_meta.get('update')}"  # as given: tables travel
    return 0, None


def _checkpoint_meta(cfg, trainer, init_from, restored) -> dict:
    """The JSON meta every save of this run carries (the update and its metrics are added per save)."""
    meta = {
        **_run_settings(cfg),
        "instruction_list": list(INSTRUCTIONS),  # what the saved instruction ids index (checkpoint.check_instructions)
        "frozen_fingerprint": ckpt.fingerprint(trainer.frozen),
        "reference_from": str(pathlib.Path(init_from).absolute()) if init_from else None,
        "init_from_checkpoint": trainer.init_from,
        "config": json.loads(json.dumps(cfg.to_dict())),  # every setting, for _changed_settings
    }
    if restored is not None:
        meta["reference_from"] = restored[3].get("reference_from")
    return meta


def sampled(metrics: dict) -> dict:
    """An update's metrics without those measured on no samples (left out, not written as 0): a family's episode
    means without its episodes, an auxiliary error without its samples (whose counts are not kept)."""
    from train.algos.ppo import AUX_SAMPLES
    from train.algos.rollout import FAMILIES

    empty = {key for key, count in AUX_SAMPLES.items() if metrics.get(count) == 0}
    for family in FAMILIES:
        if metrics.get(f"{family}/episodes") == 0:
            empty |= {key for key in metrics if key.startswith(f"{family}/") and key != f"{family}/episodes"}
    return {k: v for k, v in metrics.items() if k not in empty and k not in AUX_SAMPLES.values()}


class Pace:
    """A stage's time left, from the updates this process ran: the first one compiles, so once there are others the
    pace is read from them (validation and saves included)."""

    def __init__(self, start: int):
        self.start, self.first_done = start, None

    def left(self, update: int, num_updates: int, now: float) -> float | None:
        """Seconds left after `update` (0-based) has finished at time `now`; None after the first one (its time is
        the compile's, and a fresh run's warm-up's)."""
        if self.first_done is None:
            self.first_done = now
            return None if update + 1 < num_updates else 0.0
        return (now - self.first_done) / (update - self.start) * (num_updates - update - 1)


def _update_line(cfg, run_dir, record: dict, elapsed: float, left_s: float | None) -> str:
    """One update's line in a log file (no terminal: no progress bar); `left_s`: the stage's time left, at the pace
    of its updates so far (validation and saves included)."""
    val = f" val_success {record['val_success']:.3f}" if "val_success" in record else ""
    families = "".join(
        f" {family} {record[family + '/success']:.2f}/{record[family + '/net_progress']:+.3f} m"
        for family in ("dir", "obj")
        if record.get(family + "/episodes")
    )
    aux = f" aux_error {record['aux_error_m']:.3f} m" if "aux_error_m" in record else ""
    return (
        f"[{cfg.stage} {run_dir.name}] update {record['update'] + 1}/{cfg.num_updates}: success "
        f"{record['success']:.3f} return {record['episode_return']:.3f}{families}{aux} "
        f"sps {record['sps']:.0f} ({elapsed:.2f} s){val}, "
        + ("time left from the next update" if left_s is None else f"{left_s / 60:.1f} min left")
    )


def progress_bars(cfg, stream=None) -> bool:
    """tqdm bars (log.progress) only on a terminal: in a log file (make train > log) they are thousands of
    carriage-returned lines; there each update prints one line instead."""
    stream = sys.stderr if stream is None else stream
    return bool(cfg.log.progress) and hasattr(stream, "isatty") and stream.isatty()


def _init_run_report(init_from: str | None) -> dict | None:
    """The test report of the run a stage started from (trainer.init_from: "<run or checkpoints dir> update N"),
    whose baselines a second stage on the same scenes takes over; None when there is none to read."""
    from policies.weights import read_json

    if not init_from:
        return None
    path = pathlib.Path(init_from.rsplit(" update ", 1)[0])
    for run in (path, path.parent, path.parent.parent):
        if (run / "config.json").is_file():
            try:
                return read_json(run / "eval" / "test.json")
            except (OSError, ValueError):
                return None
    return None


def _final_test(trainer, cfg, run_dir, cache, log) -> dict:
    """Test table of the checkpoint selected on validation scenes (the latest when nothing was validated)."""
    flat, meta = ckpt.load_params(run_dir / "checkpoints", prefer="best")
    if meta["selected"] == "best":
        trainer.set_trainable(ckpt.unflat_params(trainer.trainable, flat), trainer.opt_state)
    return test_table(trainer, cache, ckpt.checkpoint_label(meta), log)


class NonFiniteError(RuntimeError):
    """An update produced NaN/Inf: the run stops before anything of it is checkpointed."""


def _stop_if_not_finite(update: int, metrics: dict, trainable) -> None:
    import math

    import jax
    import jax.numpy as jnp

    bad = [
        k for k in ("loss", "grad_norm", "policy_loss", "value_loss") if k in metrics and not math.isfinite(metrics[k])
    ]
    leaves = ckpt.flat_params(trainable)
    finite = jax.device_get({name: jnp.all(jnp.isfinite(value)) for name, value in leaves.items()})
    first = next((name for name in leaves if not bool(finite[name])), None)
    if bad or first is not None:
        what = ", ".join(f"{k}={metrics[k]}" for k in bad) or "loss finite"
        where = f"; first non-finite parameter: {first}" if first else ""
        raise NonFiniteError(
            f"update {update}: non-finite values ({what}{where}); nothing of this update was checkpointed, "
            "the run resumes from its last checkpoint (lower ppo.lr / grpo.lr, or check the env's nan_actions)"
        )


# What a checkpoint must share with the config that resumes it: every setting that changes a parameter's shape
# or what the weights mean (the frozen base; what the policy sees: pixels, proprio, the prompts' tokens; what it
# outputs; the task it is validated and selected on). Checkpoint meta key -> the config key it holds (a dotted
# path into the TrainConfig); a key an older checkpoint lacks is not compared (restore_latest still refuses other
# shapes).
RUN_SETTINGS = {
    "stage": "stage",  # PPO has a value head, GRPO none
    "policy": "policy.name",
    "policy_seed": "policy.seed",
    "policy_overrides": "policy.overrides",
    "pretrained": "policy.pretrained",
    "tokenizer": "policy.tokenizer",
    "random_weights": "policy.random_weights",
    "max_prompt_len": "policy.max_prompt_len",
    "chunk": "env.chunk",
    "camera_size": "env.camera_size",
    "views": "env.views",  # the cameras the weights learned to read
    "render": "env.render",
    "privileged_obs": "env.privileged_obs",  # the proprio vector's size
    "instructions": "env.instructions",
    "critic": "ppo.critic",  # the value head's inputs
}


# The settings a resume may change (a dotted key, or a section: every key under it): how long the run goes on,
# where and how it is written, logged and laid out on the devices, and the final test's protocol; none changes what
# an update computes. Any other setting of the checkpoint's recorded config must be the same (_changed_settings),
# so that a run's config.json holds the settings of every update it made.
RESUME_MAY_CHANGE = (
    "num_updates",
    "max_minutes",
    "out_dir",
    "log",
    "checkpoint",
    "mesh",
    "eval.every",
    "eval.test_directions",
    "eval.test_per_object",
    "eval.batch_size",
    "eval.baselines",
)


def _flat(tree: dict, prefix: str = "") -> dict:
    """A nested mapping as dotted key -> value."""
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict) and value:
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = value
    return out


def _under(key: str, sections) -> bool:
    return any(key == s or key.startswith(s + ".") for s in sections)


def _changed_settings(saved_config, cfg) -> list[str]:
    """'<key>: checkpoint <old>, config <new>' for each setting of the checkpoint's config (its meta's "config"; an
    older checkpoint has none) that differs in `cfg`, but for RESUME_MAY_CHANGE, RUN_SETTINGS (compared by name in
    _check_resumable) and the section of the stage this run does not train."""
    if not isinstance(saved_config, dict):
        return []
    before = _flat(saved_config_tree(saved_config))
    after = _flat(json.loads(json.dumps(cfg.to_dict())))
    skip = (*RESUME_MAY_CHANGE, *RUN_SETTINGS.values(), "grpo" if cfg.stage == "ppo" else "ppo")
    unset = "<unset>"
    return [
        f"{key}: checkpoint {before.get(key, unset)!r}, config {after.get(key, unset)!r}"
        for key in sorted(before.keys() | after.keys())
        if not _under(key, skip) and before.get(key, unset) != after.get(key, unset)
    ]


# RUN_SETTINGS keys older checkpoints wrote under another name: old -> new.
RENAMED_SETTINGS = {"image_size": "camera_size"}


def _saved_settings(meta: dict) -> dict:
    """A checkpoint's meta in today's names: RENAMED_SETTINGS, and the old PolicyConfig field names in its
    policy_overrides (as in an old run's config.json: config.saved_config_tree)."""
    meta = {RENAMED_SETTINGS.get(key, key): value for key, value in meta.items()}
    if isinstance(meta.get("policy_overrides"), dict):
        tree = saved_config_tree({"policy": {"overrides": meta["policy_overrides"]}})
        meta["policy_overrides"] = tree["policy"]["overrides"]
    return meta


def _run_settings(cfg) -> dict:
    def value(key):
        owner = cfg
        for name in key.split("."):
            owner = getattr(owner, name)
        return owner

    return {meta_key: json.loads(json.dumps(value(key))) for meta_key, key in RUN_SETTINGS.items()}


def _check_resumable(cfg, trainer, meta: dict, run_dir) -> None:
    """Refuses a checkpoint of another instruction set, of other RUN_SETTINGS, of other settings than a resume may
    change (_changed_settings) or (given the trainer) of another frozen base, naming them."""
    import numpy as np

    ckpt.check_instructions(meta, run_dir)
    meta = _saved_settings(meta)
    want = _run_settings(cfg)
    differ = [
        f"{RUN_SETTINGS[k]}: checkpoint {meta[k]!r}, config {v!r}"
        for k, v in want.items()
        if k in meta and meta[k] != v
    ]
    differ += _changed_settings(meta.get("config"), cfg)
    saved = meta.get("frozen_fingerprint")
    if trainer is not None and saved is not None:
        have = ckpt.fingerprint(trainer.frozen)
        if not np.isclose(saved, have, rtol=1e-5):
            differ.append(f"frozen base fingerprint: checkpoint {saved:.6g}, config {have:.6g}")
    if differ:
        raise ConfigError(
            f"{run_dir}: its checkpoint belongs to another configuration ({'; '.join(differ)}): {ckpt.RESUME_HINT}"
        )


def _newest_meta(run_dir) -> dict | None:
    """The JSON meta of the newest save in checkpoints/latest (None: none), read without restoring anything."""
    root = pathlib.Path(run_dir) / "checkpoints" / "latest"
    steps = sorted((int(p.name) for p in root.iterdir() if p.name.isdigit()), reverse=True) if root.is_dir() else []
    for step in steps:
        try:
            meta = json.loads((root / str(step) / "meta" / "metadata").read_text())
        except (OSError, ValueError):
            continue
        if isinstance(meta, dict):
            return meta
    return None


def _jsonable(record):
    return {k: v for k, v in record.items() if isinstance(v, (int, float, str))}
