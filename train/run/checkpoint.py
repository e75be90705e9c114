"""Orbax checkpoints of the trainable state: last k plus the best, atomic, resumable.

Layout under <run>/checkpoints/:
    latest/<step>/   the last `keep` saves      best/<step>/   the best by validation success
    unreadable/      saves that failed to load  superseded/    best saves of updates a resumed run redid
Each save holds `params` (trainable leaves by dotted path), `train_state` (optimiser leaves in
tree order, `update`) and a JSON `meta` (policy fingerprint, metrics, update, what it started from);
`params` alone is what evaluation and export read. Orbax
writes into a temporary directory and renames it on completion, so a killed save
leaves a `*.orbax-checkpoint-tmp*` folder, which restore skips with a warning; a
finished folder that fails to load is skipped the same way and the previous one used; one whose
parameters have other names or shapes than the model's belongs to another configuration and is refused.

What is NOT saved, by design: the frozen base (re-derived from policy name + seed or
the pretrained weights; the fingerprint in `meta` checks it) and env/RNG state: every
update's keys are fold_in(seed, update) and every rollout starts from a fresh reset
from those keys, so resuming at update u re-derives exactly what the uninterrupted
run would have used.
"""

from __future__ import annotations

import contextlib
import datetime
import gc
import logging
import os
import pathlib
import sys
import warnings

import jax
import numpy as np
import orbax.checkpoint as ocp
from flax import nnx

from train.algos.agent import path_string
from train.run.config import ConfigError

RESUME_HINT = "resume with the settings it was saved with, or start over with --no-resume (the old run is moved aside)"


class _ReadOnlyNotices(logging.Filter):
    """orbax's absl notices that a manager opened to read is read-only: said on every read, and not news."""

    def filter(self, record):
        return not record.getMessage().startswith(
            (
                "Given directory is read only",
                "Metadata file does not exist",
                "Failed to get item metadata",  # a damaged save: its own one-line warning says so
            )
        )


logging.getLogger("absl").addFilter(_ReadOnlyNotices())


def _orbax_leftover(unraisable) -> bool:
    """An error Python could not raise that a failed orbax read leaves behind: its pending array reads (coroutines
    with each array's whole TensorStore spec in their message), and their callbacks into its closed event loop."""
    code = getattr(unraisable.object, "cr_code", None)
    return "orbax" in getattr(code, "co_filename", "") or "Event loop is closed" in str(unraisable.exc_value)


@contextlib.contextmanager
def _quiet_read():
    """Around one restore: what orbax prints of a damaged save (its absl errors, and a traceback per array its
    aborted reads leave: thousands of lines for a model) is dropped; the caller's one-line warning says it."""
    absl, hook = logging.getLogger("absl"), sys.unraisablehook
    level = absl.level

    def drop_leftovers(unraisable):
        if not _orbax_leftover(unraisable):
            hook(unraisable)

    absl.setLevel(logging.CRITICAL)
    sys.unraisablehook = drop_leftovers
    failed = False
    try:
        yield
    except BaseException:
        failed = True
        gc.collect()  # the aborted reads' coroutines go now, while their tracebacks are dropped
        raise
    finally:
        sys.unraisablehook = hook
        absl.setLevel(level)
        if failed:
            _drop_leftovers_from_now_on()


def _drop_leftovers_from_now_on(leftover=_orbax_leftover) -> None:
    """Some aborted reads outlive the restore (orbax's threads hold them; Python collects them later, at exit at the
    latest, and prints each with its TensorStore spec): once a read has failed, the process drops them wherever
    they surface. Any other unraisable error still goes to the hook there was before."""
    previous = sys.unraisablehook
    if getattr(previous, "drops_orbax_leftovers", False):
        return

    def hook(unraisable, previous=previous, leftover=leftover):
        try:
            dropped = leftover(unraisable)
        except Exception:  # noqa: BLE001 - at interpreter exit the check's globals may be gone: keep the report
            dropped = False
        if not dropped:
            previous(unraisable)

    hook.drops_orbax_leftovers = True
    sys.unraisablehook = hook


def _warn_unreadable(step_dir: pathlib.Path, err: Exception) -> None:
    """One line per damaged save: the error's first sentence (TensorStore appends its whole JSON spec)."""
    text = " ".join(str(err).split("[tensorstore_spec=")[0].split())
    text = text if len(text) <= 240 else text[:237] + "..."
    warnings.warn(
        f"skipping unreadable checkpoint {step_dir}: {type(err).__name__}: {text}", RuntimeWarning, stacklevel=3
    )


def _reader(root) -> ocp.CheckpointManager:
    """A read-only manager of a checkpoint folder (the options orbax would otherwise reset with a warning each)."""
    return ocp.CheckpointManager(
        root, options=ocp.CheckpointManagerOptions(read_only=True, create=False, save_interval_steps=0)
    )


def flat_params(state) -> dict:
    """nnx.State -> {"a.b.kernel": array}."""
    leaves = jax.tree_util.tree_flatten_with_path(state, is_leaf=lambda x: isinstance(x, nnx.Variable))[0]
    out = {}
    for path, leaf in leaves:
        value = leaf[...] if isinstance(leaf, nnx.Variable) else leaf
        out[path_string(path).replace("/", ".")] = value
    return out


def unflat_params(like, flat: dict, *, allow_missing=()):
    """An nnx.State shaped like `like` with values from a flat dict; error on any missing or misshaped
    entry (except paths starting with one of `allow_missing`, which keep `like`'s values)."""

    def fill(path, leaf):
        name = path_string(path).replace("/", ".")
        current = leaf[...] if isinstance(leaf, nnx.Variable) else leaf
        if name not in flat:
            if any(name.startswith(prefix) for prefix in allow_missing):
                return leaf
            raise KeyError(f"checkpoint has no parameter {name!r}")
        value = flat[name]
        if tuple(np.shape(value)) != tuple(current.shape):
            raise ValueError(
                f"checkpoint parameter {name!r} has shape {tuple(np.shape(value))}, model wants {tuple(current.shape)}"
            )
        value = jax.numpy.asarray(value, current.dtype)
        return leaf.replace(value) if isinstance(leaf, nnx.Variable) else value

    return jax.tree_util.tree_map_with_path(fill, like, is_leaf=lambda x: isinstance(x, nnx.Variable))


def fingerprint(frozen) -> float:
    """A cheap checksum of the frozen base (sum of |w| over a few leaves)."""
    leaves = jax.tree.leaves(frozen)
    picked = leaves[:: max(1, len(leaves) // 8)][:8]
    return float(sum(np.abs(np.asarray(x, np.float64)).sum() for x in picked if np.size(x)))


class CheckpointError(RuntimeError):
    """A save that did not reach the disk."""


class Checkpointer:
    def __init__(self, directory, keep: int = 3):
        self.directory = pathlib.Path(directory).absolute()
        options = dict(create=True, enable_async_checkpointing=False)
        self.latest = ocp.CheckpointManager(
            self.directory / "latest", options=ocp.CheckpointManagerOptions(max_to_keep=keep, **options)
        )
        self.best = ocp.CheckpointManager(
            self.directory / "best",
            options=ocp.CheckpointManagerOptions(
                max_to_keep=1,
                best_fn=lambda m: m["val_success"],
                best_mode="max",
                keep_checkpoints_without_metrics=False,
                **options,
            ),
        )

    def save(self, update: int, trainable, opt_state, meta: dict, val_success: float | None = None):
        """Saves update `update` (validated: to best/ first, so a kill between the two leaves a best that resuming
        sets aside, never a latest whose best is missing); a save orbax drops (a step at or below one on disk) is
        an error. A best save that ranks below the kept one is written, then dropped by orbax: that is no error."""
        try:
            if val_success is not None:
                saved = self.best.save(
                    update,
                    args=self._args(update, trainable, opt_state, meta),
                    metrics={"val_success": float(val_success)},
                )
                self._check_saved(self.best, update, saved, kept=True)
            saved = self.latest.save(update, args=self._args(update, trainable, opt_state, meta))
        except OSError as err:  # e.g. a full disk (orbax raises OSError(ENOSPC), naming no file)
            raise CheckpointError(
                f"checkpoint of update {update} could not be written to {self.directory}: "
                f"{err.strerror or err}; its half-written folder is skipped on resume: free space, then resume"
            ) from None
        self._check_saved(self.latest, update, saved, kept=update in self.latest.all_steps())

    @staticmethod
    def _check_saved(manager, update: int, saved: bool, kept: bool):
        if not saved or not kept:
            raise CheckpointError(
                f"checkpoint of update {update} was not written to {manager.directory} (it holds steps "
                f"{sorted(manager.all_steps())}): move that run aside or resume it"
            )

    @staticmethod
    def _items(update, trainable, opt_state):
        """`params` apart from the optimiser state, so evaluation and export read the weights alone."""
        return flat_params(trainable), {
            "opt_state": list(jax.tree.leaves(opt_state)),
            "update": np.asarray(update, np.int64),
        }

    @classmethod
    def _args(cls, update, trainable, opt_state, meta):
        params, train_state = cls._items(update, trainable, opt_state)
        return ocp.args.Composite(
            params=ocp.args.StandardSave(params),
            train_state=ocp.args.StandardSave(train_state),
            meta=ocp.args.JsonSave(dict(meta, update=int(update))),
        )

    def close(self):
        self.latest.close()
        self.best.close()


def _warn_half_written(root: pathlib.Path):
    for tmp in sorted(root.glob("*.orbax-checkpoint-tmp*")):
        warnings.warn(f"skipping half-written checkpoint {tmp} (an interrupted save)", RuntimeWarning, stacklevel=3)


def _set_aside(root: pathlib.Path, step: int, folder: str, why: str):
    """Moves <root>/<step> to checkpoints/<folder>/<root name>-<step>-<time> (never deletes it), with a warning."""
    aside = root.parent / folder / f"{root.name}-{step}-{datetime.datetime.now():%Y%m%d-%H%M%S}"
    aside.parent.mkdir(parents=True, exist_ok=True)
    os.replace(root / str(step), aside)
    warnings.warn(f"moved the {why} checkpoint {root / str(step)} to {aside}", RuntimeWarning, stacklevel=3)


def set_aside_best_after(directory, update: int):
    """Moves best/<step> of every step after `update` to checkpoints/superseded/: a run resumed from `update`
    redoes those updates (or, restarted from scratch (update -1), all of them), so they are not its history and
    orbax would refuse the new saves of their steps."""
    root = pathlib.Path(directory).absolute() / "best"
    for step in sorted(int(p.name) for p in root.iterdir() if p.name.isdigit()) if root.is_dir() else []:
        if step > update:
            _set_aside(root, step, "superseded", f"superseded (after update {update}) best")


def _other_shapes(step_dir: pathlib.Path, params: dict) -> str | None:
    """How a save's parameters differ in name or shape from `params` (None: they agree, or its metadata is
    unreadable: then it is a damaged save, not one of another configuration)."""
    try:
        with _quiet_read(), ocp.StandardCheckpointer() as reader:
            saved = {name: tuple(m.shape) for name, m in reader.metadata(step_dir / "params").item_metadata.items()}
    except Exception:  # noqa: BLE001 - unreadable metadata: the caller treats the save as unreadable
        return None
    want = {name: tuple(np.shape(v)) for name, v in params.items()}
    for name in sorted(set(saved) | set(want)):
        if name not in want:
            return f"its parameter {name!r} is not in this config's model"
        if name not in saved:
            return f"it has no parameter {name!r}"
        if saved[name] != want[name]:
            return f"its parameter {name!r} has shape {saved[name]}, this config's {want[name]}"
    return None


def restore_latest(directory, trainable_like, opt_state_like):
    """(update, trainable, opt_state, meta) from the newest loadable save, or None if there is none.

    A save that cannot be restored (damaged) is moved to checkpoints/unreadable/, with a warning, so it cannot
    block later saves of its step; one whose parameters have other names or shapes (another configuration's:
    e.g. another env.chunk, or a PPO checkpoint in a GRPO run) is refused (ConfigError), nothing moved."""
    root = pathlib.Path(directory).absolute() / "latest"
    if not root.exists():
        return None
    _warn_half_written(root)
    manager = _reader(root)
    unreadable, found = [], None
    try:
        for step in sorted(manager.all_steps(), reverse=True):
            params, train_state = Checkpointer._items(step, trainable_like, opt_state_like)
            other = _other_shapes(root / str(step), params)  # before orbax tries (and logs its failure at length)
            if other:
                raise ConfigError(f"{root / str(step)} belongs to another configuration ({other}): {RESUME_HINT}")
            abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, (params, train_state))
            try:
                with _quiet_read():
                    restored = manager.restore(
                        step,
                        args=ocp.args.Composite(
                            params=ocp.args.StandardRestore(abstract[0]),
                            train_state=ocp.args.StandardRestore(abstract[1]),
                            meta=ocp.args.JsonRestore(),
                        ),
                    )
            except Exception as err:  # noqa: BLE001 - any unreadable save is set aside, newest first
                _warn_unreadable(root / str(step), err)
                unreadable.append(step)
                continue
            state = restored["train_state"]
            trainable = unflat_params(trainable_like, restored["params"])
            opt_state = jax.tree.unflatten(jax.tree.structure(opt_state_like), state["opt_state"])
            found = int(state["update"]), trainable, opt_state, restored["meta"]
            break
    finally:
        manager.close()
    for step in unreadable:
        _set_aside(root, step, "unreadable", "unreadable")
    return found


def load_params(directory, *, prefer: str = "latest"):
    """(flat params dict, meta) of a run's checkpoint, no target needed. `directory`: a run folder or its
    checkpoints/ folder; `prefer`: "latest" (the newest loadable save), "best" (selected on validation
    scenes; the latest when the run validated nothing) or a step number. meta["update"] is the step,
    meta["selected"] the folder it came from (best or latest)."""
    base = pathlib.Path(directory).absolute()
    if not base.exists():
        raise FileNotFoundError(f"{directory}: no such directory")
    checkpoints = base if (base / "latest").exists() or (base / "best").exists() else base / "checkpoints"
    prefer = str(prefer)
    if prefer.isdigit():
        roots, steps = [checkpoints / "latest", checkpoints / "best"], [int(prefer)]
    elif prefer in ("latest", "best"):
        roots = [checkpoints / "best", checkpoints / "latest"] if prefer == "best" else [checkpoints / "latest"]
        steps = None
    else:
        raise ValueError(f"checkpoint {prefer!r} must be best, latest or a step number")
    for root in roots:
        if not root.exists():
            continue
        _warn_half_written(root)
        manager = _reader(root)
        try:
            for step in sorted(manager.all_steps(), reverse=True):
                if steps is not None and step not in steps:
                    continue
                try:
                    with _quiet_read():
                        restored = manager.restore(
                            step,
                            args=ocp.args.Composite(params=ocp.args.StandardRestore(), meta=ocp.args.JsonRestore()),
                        )
                except Exception as err:  # noqa: BLE001
                    _warn_unreadable(root / str(step), err)
                    continue
                meta = dict(restored["meta"], update=step, selected=root.name)
                check_instructions(meta, root / str(step))
                return dict(restored["params"]), meta
        finally:
            manager.close()
    what = f"step {prefer}" if steps is not None else f"{prefer} checkpoint"
    raise FileNotFoundError(f"{directory}: no loadable {what} (looked in {checkpoints})")


# Saves made before checkpoints recorded their instruction set were all made with these twelve.
UNRECORDED_INSTRUCTIONS = (
    "move left",
    "move right",
    "move forward",
    "move backward",
    "move to apple",
    "move to baseball",
    "move to bowl",
    "move to cup",
    "move to mug",
    "move to peach",
    "move to pear",
    "move to plate",
)


def check_instructions(meta: dict, where) -> None:
    """Refuses (ConfigError, one line) a save whose recorded instruction set (meta["instruction_list"]) is not
    this code's mjx_cdpr.instructions.INSTRUCTIONS: its instruction ids, prompts and word tokens would be read
    renumbered. `where`: the save or run, for the message."""
    from mjx_cdpr.instructions import INSTRUCTIONS

    saved = tuple(meta.get("instruction_list") or UNRECORDED_INSTRUCTIONS)
    if saved == INSTRUCTIONS:
        return
    what = []
    if [t for t in INSTRUCTIONS if t not in saved]:
        what.append("new here: " + ", ".join(repr(t) for t in INSTRUCTIONS if t not in saved))
    if [t for t in saved if t not in INSTRUCTIONS]:
        what.append("gone here: " + ", ".join(repr(t) for t in saved if t not in INSTRUCTIONS))
    if not what:
        k = next(i for i, (a, b) in enumerate(zip(saved, INSTRUCTIONS)) if a != b)
        what.append(f"id {k} is {saved[k]!r} in the checkpoint, {INSTRUCTIONS[k]!r} here")
    raise ConfigError(
        f"{where}: saved with another instruction set ({len(saved)} instructions; {'; '.join(what)}): its "
        "instruction ids would be read renumbered; use it with the code it was trained with, or train anew"
    )


def checkpoint_label(meta: dict) -> str:
    """What a loaded save is called in reports: the folder it came from (best or latest), its update and, for a
    best save, the validation success it was selected on. `meta`: as load_params returns it."""
    which = meta["selected"]
    val_success = meta.get("metrics", {}).get("val_success") if which == "best" else None
    score = "" if val_success is None else f", val_success {val_success:.3f}"
    return f"{which} (update {meta.get('update')}{score})"


def saved_steps(run_dir) -> list[str]:
    """The step folders under a run's checkpoints/latest and best (finished saves only)."""
    steps = {p.name for kind in ("latest", "best") for p in (pathlib.Path(run_dir) / "checkpoints" / kind).glob("*")}
    return sorted((s for s in steps if s.isdigit()), key=int)


def load_selected(run_dir, checkpoint: str):
    """(flat params, meta) of the save `checkpoint` names in a run (best, latest or a step), with one-line
    errors that name the saved steps; `run_dir` is a mjx-cdpr-train run folder."""
    run_dir = pathlib.Path(run_dir)
    if not (checkpoint in ("best", "latest") or checkpoint.isdigit()):
        raise ValueError(f"--checkpoint {checkpoint!r} is invalid: must be best, latest or a step number")
    if not (run_dir / "checkpoints").is_dir():
        raise FileNotFoundError(
            f"--run {run_dir}: no checkpoints/ (the run saved nothing yet): train it first, "
            "or pass --policy oracle|random|stay to evaluate a scripted policy"
        )
    try:
        return load_params(run_dir / "checkpoints", prefer=checkpoint)
    except FileNotFoundError as err:
        raise FileNotFoundError(
            f"--run {run_dir} --checkpoint {checkpoint}: {err}; valid: best, latest or a saved step "
            f"({', '.join(saved_steps(run_dir)) or 'none saved'})"
        ) from None
