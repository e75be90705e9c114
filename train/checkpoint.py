"""Orbax checkpoints of the trainable state: last k plus the best, atomic, resumable.

Layout under <run>/checkpoints/:
    latest/<step>/   the last `keep` saves      best/<step>/   the best by validation success
Each save holds `params` (trainable leaves by dotted path), `train_state` (optimiser leaves in
tree order, `update`) and a JSON `meta` (policy fingerprint, metrics, update, what it started from);
`params` alone is what evaluation and export read. Orbax
writes into a temporary directory and renames it on completion, so a killed save
leaves a `*.orbax-checkpoint-tmp*` folder, which restore skips with a warning; a
finished folder that fails to load is skipped the same way and the previous one used.

What is NOT saved, by design: the frozen base (re-derived from policy name + seed or
the pretrained weights; the fingerprint in `meta` checks it) and env/RNG state: every
update's keys are fold_in(seed, update) and every rollout starts from a fresh reset
from those keys, so resuming at update u re-derives exactly what the uninterrupted
run would have used.
"""

from __future__ import annotations

import datetime
import os
import pathlib
import warnings

import jax
import numpy as np
import orbax.checkpoint as ocp
from flax import nnx

from train.agent import path_string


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
        """Saves update `update`; a save orbax drops (a step at or below one on disk) is an error."""
        saved = self.latest.save(update, args=self._args(update, trainable, opt_state, meta))
        if not saved or update not in self.latest.all_steps():
            raise CheckpointError(
                f"checkpoint of update {update} was not written to {self.directory / 'latest'} (it holds steps "
                f"{sorted(self.latest.all_steps())}): move that run aside or resume it"
            )
        if val_success is not None:
            self.best.save(
                update,
                args=self._args(update, trainable, opt_state, meta),
                metrics={"val_success": float(val_success)},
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


def restore_latest(directory, trainable_like, opt_state_like):
    """(update, trainable, opt_state, meta) from the newest loadable save, or None if there is none.

    A save that cannot be restored (corrupt, or of another shape: e.g. a PPO checkpoint in a GRPO run)
    is moved to checkpoints/unreadable/, with a warning, so it cannot block later saves of its step."""
    root = pathlib.Path(directory).absolute() / "latest"
    if not root.exists():
        return None
    _warn_half_written(root)
    manager = ocp.CheckpointManager(root, options=ocp.CheckpointManagerOptions(read_only=True))
    unreadable, found = [], None
    try:
        for step in sorted(manager.all_steps(), reverse=True):
            params, train_state = Checkpointer._items(step, trainable_like, opt_state_like)
            abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, (params, train_state))
            try:
                restored = manager.restore(
                    step,
                    args=ocp.args.Composite(
                        params=ocp.args.StandardRestore(abstract[0]),
                        train_state=ocp.args.StandardRestore(abstract[1]),
                        meta=ocp.args.JsonRestore(),
                    ),
                )
            except Exception as err:  # noqa: BLE001 - any unreadable save is set aside, newest first
                warnings.warn(
                    f"skipping unreadable checkpoint {root / str(step)}: {type(err).__name__}: {str(err)[:300]}",
                    RuntimeWarning,
                    stacklevel=2,
                )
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
        aside = root.parent / "unreadable" / f"latest-{step}-{datetime.datetime.now():%Y%m%d-%H%M%S}"
        aside.parent.mkdir(parents=True, exist_ok=True)
        os.replace(root / str(step), aside)
        warnings.warn(f"moved the unreadable checkpoint {root / str(step)} to {aside}", RuntimeWarning, stacklevel=2)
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
        manager = ocp.CheckpointManager(root, options=ocp.CheckpointManagerOptions(read_only=True))
        try:
            for step in sorted(manager.all_steps(), reverse=True):
                if steps is not None and step not in steps:
                    continue
                try:
                    restored = manager.restore(
                        step, args=ocp.args.Composite(params=ocp.args.StandardRestore(), meta=ocp.args.JsonRestore())
                    )
                except Exception as err:  # noqa: BLE001
                    warnings.warn(
                        f"skipping unreadable checkpoint {root / str(step)}: {type(err).__name__}: {err}",
                        RuntimeWarning,
                        stacklevel=2,
                    )
                    continue
                return dict(restored["params"]), dict(restored["meta"], update=step, selected=root.name)
        finally:
            manager.close()
    what = f"step {prefer}" if steps is not None else f"{prefer} checkpoint"
    raise FileNotFoundError(f"{directory}: no loadable {what} (looked in {checkpoints})")
