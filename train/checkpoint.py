"""Orbax checkpoints of the trainable state: last k plus the best, atomic, resumable.

Layout under <run>/checkpoints/:
    latest/<step>/   the last `keep` saves      best/<step>/   the best by eval success
Each save holds `params` (trainable leaves by dotted path), `opt_state` (leaves in
tree order), `update` and a JSON `meta` (config, policy fingerprint, metrics). Orbax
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
                best_fn=lambda m: m["eval_success"],
                best_mode="max",
                keep_checkpoints_without_metrics=False,
                **options,
            ),
        )

    def save(self, update: int, trainable, opt_state, meta: dict, eval_success: float | None = None):
        items = self._items(update, trainable, opt_state)
        args = ocp.args.Composite(state=ocp.args.StandardSave(items), meta=ocp.args.JsonSave(meta))
        self.latest.save(update, args=args)
        if eval_success is not None:
            self.best.save(
                update,
                args=ocp.args.Composite(state=ocp.args.StandardSave(items), meta=ocp.args.JsonSave(meta)),
                metrics={"eval_success": float(eval_success)},
            )

    @staticmethod
    def _items(update, trainable, opt_state):
        return {
            "params": flat_params(trainable),
            "opt_state": list(jax.tree.leaves(opt_state)),
            "update": np.asarray(update, np.int64),
        }

    def close(self):
        self.latest.close()
        self.best.close()


def _warn_half_written(root: pathlib.Path):
    for tmp in sorted(root.glob("*.orbax-checkpoint-tmp*")):
        warnings.warn(f"skipping half-written checkpoint {tmp} (an interrupted save)", RuntimeWarning, stacklevel=3)


def restore_latest(directory, trainable_like, opt_state_like):
    """(update, trainable, opt_state, meta) from the newest loadable save, or None if there is none."""
    root = pathlib.Path(directory).absolute() / "latest"
    if not root.exists():
        return None
    _warn_half_written(root)
    manager = ocp.CheckpointManager(root, options=ocp.CheckpointManagerOptions(read_only=True))
    try:
        for step in sorted(manager.all_steps(), reverse=True):
            target = Checkpointer._items(step, trainable_like, opt_state_like)
            abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, target)
            try:
                restored = manager.restore(
                    step, args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract), meta=ocp.args.JsonRestore())
                )
            except Exception as err:  # noqa: BLE001 - any unreadable save is skipped, newest first
                warnings.warn(
                    f"skipping unreadable checkpoint {root / str(step)}: {type(err).__name__}: {err}",
                    RuntimeWarning,
                    stacklevel=2,
                )
                continue
            state = restored["state"]
            trainable = unflat_params(trainable_like, state["params"])
            opt_state = jax.tree.unflatten(jax.tree.structure(opt_state_like), state["opt_state"])
            return int(state["update"]), trainable, opt_state, restored["meta"]
    finally:
        manager.close()
    return None


def load_params(directory, *, prefer: str = "latest"):
    """(flat params dict, meta) of a run's newest loadable save (for --init-from), no target needed."""
    base = pathlib.Path(directory).absolute()
    if not base.exists():
        raise FileNotFoundError(f"--init-from {directory}: no such directory")
    root = base / prefer if (base / prefer).exists() else base / "checkpoints" / prefer
    if not root.exists():
        raise FileNotFoundError(
            f"--init-from {directory}: no checkpoints found (looked for {prefer}/ and checkpoints/{prefer}/)"
        )
    _warn_half_written(root)
    manager = ocp.CheckpointManager(root, options=ocp.CheckpointManagerOptions(read_only=True))
    try:
        for step in sorted(manager.all_steps(), reverse=True):
            try:
                restored = manager.restore(
                    step, args=ocp.args.Composite(state=ocp.args.StandardRestore(), meta=ocp.args.JsonRestore())
                )
            except Exception as err:  # noqa: BLE001
                warnings.warn(
                    f"skipping unreadable checkpoint {root / str(step)}: {type(err).__name__}: {err}",
                    RuntimeWarning,
                    stacklevel=2,
                )
                continue
            return dict(restored["state"]["params"]), restored["meta"]
    finally:
        manager.close()
    raise FileNotFoundError(f"--init-from {directory}: no loadable checkpoint in {root}")
