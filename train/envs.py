"""The batched training env: CDPREnv + brax EpisodeWrapper + vmap, reset by the trainer.

The trainer does its own auto-reset (see rollout.auto_reset) instead of brax's
AutoResetWrapper, for two reasons: brax's wrapper replays each world's *first*
scene forever, and it overwrites the final observation that a truncated step must
bootstrap from. Reset keys come from the trainer's RNG stream, so each episode
gets a fresh scene.
"""

from __future__ import annotations

import jax
from brax.envs.base import Wrapper
from brax.envs.wrappers.training import EpisodeWrapper, VmapWrapper

from train.grpo import branch_leaf, pick_leaf


class _ResetWith(Wrapper):
    """Makes batched `reset(keys)` mean `reset_with(keys, instructions)` so EpisodeWrapper adds its fields."""

    def __init__(self, env, instructions):
        super().__init__(env)
        self._instructions = instructions

    def reset(self, rng):
        return jax.vmap(self.env.reset_with)(rng, self._instructions)


class BatchedEnv:
    """reset(keys (N, 2)), reset_with(keys, instructions (N,)), step(state, actions (N, chunk, 5))."""

    def __init__(self, env_cfg, num_worlds: int, base_env_factory=None, split: str = "train"):
        """`base_env_factory(env_cfg, num_worlds)`: the base env instead of CDPREnv (tests inject simple envs;
        such an env serves every world count itself)."""
        self._resizable = base_env_factory is None
        if base_env_factory is None:
            from mjx_cdpr import CDPREnv

            base_env = CDPREnv(env_cfg, num_worlds=num_worlds, split=split)
        else:
            base_env = base_env_factory(env_cfg, num_worlds)
        self.cfg = env_cfg
        self.num_worlds = num_worlds
        self.base = base_env
        self.split = split
        self.episode_length = env_cfg.episode_decisions
        self._bases = {num_worlds: base_env}

    def _base_for(self, batch: int):
        """The base env for a batch of `batch` worlds. MJX-Warp's data buffers and the batch renderer are
        sized for a world count, so stepping another count (GRPO's G candidates per world) needs its own."""
        if batch not in self._bases:
            if not self._resizable or (not self.cfg.render and self.cfg.impl == "jax"):
                self._bases[batch] = self.base
            else:
                from mjx_cdpr import CDPREnv

                self._bases[batch] = CDPREnv(self.cfg, num_worlds=batch, split=self.split)
        return self._bases[batch]

    def _episodes(self, batch: int):
        # vmap innermost: the batch renderer must see the whole world batch, not one world inside a scan.
        return EpisodeWrapper(VmapWrapper(self._base_for(batch)), self.episode_length, 1)

    @property
    def instructions(self) -> tuple[str, ...]:
        return tuple(self.base.instructions)

    def reset(self, keys):
        return self._episodes(keys.shape[0]).reset(keys)

    def reset_with(self, keys, instructions):
        base = self._base_for(keys.shape[0])
        return EpisodeWrapper(_ResetWith(base, instructions), self.episode_length, 1).reset(keys)

    def step(self, state, actions):
        return self._episodes(actions.shape[0]).step(state, actions)

    def _resize_shared(self, state, batch: int, per_world):
        """Applies `per_world` to every per-world leaf; leaves shared by all worlds (MJX-Warp scratch
        buffers: same shape as in the unbatched template) are replaced by those sized for `batch` worlds."""
        old = getattr(self._base_for(state.reward.shape[0]), "_data_template", None)
        new = getattr(self._base_for(batch), "_data_template", None)
        if old is None or new is None:  # no MJX data (e.g. a test env): every leaf is per world
            return jax.tree.map(per_world, state)
        ps = state.pipeline_state

        # The templates' pytree metadata records the buffer sizes, so the result takes `new`'s structure.
        new_leaves, new_def = jax.tree.flatten(new)
        leaves = [
            t_new if x.shape == t_old.shape else per_world(x)
            for x, t_old, t_new in zip(jax.tree.leaves(ps.data), jax.tree.leaves(old), new_leaves)
        ]
        data = jax.tree.unflatten(new_def, leaves)
        rest = jax.tree.map(per_world, state.replace(pipeline_state=ps.replace(data=None)))
        return rest.replace(pipeline_state=rest.pipeline_state.replace(data=data))

    def branch(self, state, group_size: int):
        """(B, ...) -> (B * G, ...): G adjacent copies of every world (GRPO step groups)."""
        return self._resize_shared(state, state.reward.shape[0] * group_size, lambda x: branch_leaf(x, group_size))

    def pick_branch(self, state, group_size: int, choice):
        """(B * G, ...) -> (B, ...) keeping candidate choice[b] of world b."""
        return self._resize_shared(
            state, state.reward.shape[0] // group_size, lambda x: pick_leaf(x, group_size, choice)
        )
