"""The batched env every caller uses: CDPREnv over N worlds, episode limits, auto-reset, one render per decision.

API:
    BatchedEnv(config, num_worlds, split="train", base_env_factory=None)   (make_env is this class)
        .reset(keys (N, 2)) / .reset_with(keys, instruction ids (N,), stream=None) -> State, observed
        .step(state, actions (N, chunk, 5), reset_keys=None) -> State
            = observe(reset_done(advance(state, actions), reset_keys))
        .advance(state, actions)    every world's decision: physics, reward, success, episode counters
        .relabel(state, instructions)  fresh episodes told other instruction ids in the same scenes (the
                                    base env's relabel: the validator's swapped-instruction control)
        .reset_done(state, keys)    worlds whose episode ended start a fresh one (not yet rendered);
                                    keys default to ones split off state.info["reset_rng"]
        .observe(state)             renders both cameras once for all N worlds
        .branch(state, G) -> G * N worlds / .pick(state, G, choice (N,)) -> N worlds   (GRPO step groups)
        .instructions, .num_worlds, .episode_length, .action_size, .base (the N-world CDPREnv)
    select_where(mask (N,), on_true, on_false)   per-world select over batched pytrees

State.info: success, truncation (ended by the episode limit), steps (decisions into the episode),
start_distance (the episode's distance to its target at reset), privileged (ee/tool/target/object
positions), reset_rng. After a step with auto-reset the worlds that
ended hold the next episode's start in pipeline_state, obs, info["privileged"] and info["steps"], while
reward, done, metrics, info["success"] and info["truncation"] still describe the step just taken (as
brax's AutoResetWrapper, but with a fresh scene per episode and its own keys).

MJX-Warp keeps contact/constraint scratch buffers shared by all worlds, sized for the world count;
select_where keeps them from the stepped state, and branch/pick swap them for the buffers of the new
count. A base env is anything with CDPREnv's reset / reset_with / reset_to-free protocol:
reset(rng, stream=None, observe=True), reset_with(rng, instruction, stream=None, observe=True),
advance(state, action), observe(state), instructions, and optionally data_template.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from brax.envs.base import State

from mjx_cdpr.config import ACTION_DIM, EnvConfig


def select_where(mask, on_true, on_false):
    """Per-world select over two batched pytrees of the same structure.

    Leaves without a leading world axis (MJX-Warp's scratch buffers shared by all worlds, e.g.
    contacts, recomputed every step) keep `on_false`.
    """

    def pick(a, b):
        if a.ndim == 0 or a.shape[0] != mask.shape[0]:
            return b
        m = jnp.reshape(mask > 0, mask.shape + (1,) * (a.ndim - mask.ndim))
        return jnp.where(m, a, b)

    return jax.tree.map(pick, on_true, on_false)


def branch_leaf(x, group_size: int):
    """(B, ...) -> (B * G, ...): G adjacent copies of every world's row."""
    return jnp.repeat(x, group_size, axis=0)


def pick_leaf(x, group_size: int, choice):
    """(B * G, ...) -> (B, ...) keeping row choice[b] of world b's G candidates."""
    grouped = x.reshape((x.shape[0] // group_size, group_size) + x.shape[1:])
    return grouped[jnp.arange(grouped.shape[0]), choice]


class BatchedEnv:
    def __init__(self, config: EnvConfig, num_worlds: int, split: str = "train", base_env_factory=None):
        """`split` picks the default scene stream (EnvConfig.stream_of). `base_env_factory(config, num_worlds,
        observed)`: the per-world env instead of CDPREnv (tests inject small envs)."""
        if not isinstance(num_worlds, int) or num_worlds < 1:
            raise ValueError(f"num_worlds={num_worlds!r} must be an int >= 1")
        self.config = config
        self.num_worlds = num_worlds
        self.stream = config.stream_of(split)
        self.episode_length = config.episode_decisions
        self._factory = base_env_factory or _cdpr_env
        self._bases = {}
        self.base = self._base_for(num_worlds, observed=True)

    def _base_for(self, batch: int, observed: bool = False):
        """The per-world env for a batch of `batch` worlds. MJX-Warp's buffers and the batch renderer are
        sized for a world count, so another count (GRPO's G candidates per world) needs its own env; only
        the observed count gets a renderer."""
        if batch not in self._bases:
            # Often first asked for while a step is traced: build it eagerly, its arrays must not be tracers.
            with jax.ensure_compile_time_eval():
                self._bases[batch] = self._factory(self.config, batch, observed)
        return self._bases[batch]

    @property
    def instructions(self) -> tuple[str, ...]:
        return tuple(self.base.instructions)

    @property
    def action_size(self) -> int:
        return self.config.chunk * ACTION_DIM

    # --- episodes -------------------------------------------------------------------------
    def reset(self, keys) -> State:
        self._check_count(keys.shape[0])
        state = jax.vmap(functools.partial(self.base.reset, stream=self.stream, observe=False))(keys)
        return self.observe(self._start_episodes(state, keys))

    def reset_with(self, keys, instructions, stream=None) -> State:
        """Fresh episodes with given instruction ids; `stream` (may be traced) overrides the split's."""
        self._check_count(keys.shape[0])
        stream = self.stream if stream is None else stream
        reset = functools.partial(self.base.reset_with, stream=stream, observe=False)
        state = jax.vmap(reset)(keys, jnp.asarray(instructions, jnp.int32))
        return self.observe(self._start_episodes(state, keys))

    def relabel(self, state: State, instructions) -> State:
        """Freshly reset episodes (no decision taken yet) told other instruction ids (N,) in the same scenes:
        target, distance, reward, success and the observation's instruction follow `instructions`; scenes,
        physics and images stay. Needs a base env with relabel (CDPREnv)."""
        self._check_count(state.reward.shape[0])
        told = jax.vmap(self.base.relabel)(state, jnp.asarray(instructions, jnp.int32))
        return told.replace(info=dict(told.info, start_distance=told.metrics["distance"]))

    def step(self, state: State, actions, reset_keys=None) -> State:
        return self.observe(self.reset_done(self.advance(state, actions), reset_keys))

    def advance(self, state: State, actions) -> State:
        base = self._base_for(actions.shape[0])
        stepped = jax.vmap(base.advance)(state, actions)
        steps = jnp.where(state.done > 0, 0.0, state.info["steps"]) + 1.0
        at_limit = steps >= self.episode_length
        truncation = jnp.where(at_limit, 1.0 - stepped.done, 0.0)
        info = dict(stepped.info, steps=steps, truncation=truncation)
        return stepped.replace(done=jnp.where(at_limit, 1.0, stepped.done), info=info)

    def reset_done(self, state: State, keys=None) -> State:
        """Worlds whose episode ended start a fresh scene (images rendered by the next observe)."""
        if keys is None:
            split = jax.vmap(jax.random.split)(state.info["reset_rng"])
            keys, state = split[:, 0], state.replace(info=dict(state.info, reset_rng=split[:, 1]))
        done = state.done > 0

        def unchanged():
            info = state.info
            return state.pipeline_state, state.obs, info["privileged"], info["steps"], info["start_distance"]

        def with_resets():
            reset = functools.partial(self.base.reset, stream=self.stream, observe=False)
            fresh = jax.vmap(reset)(keys)
            zeros = jnp.zeros_like(state.info["steps"])
            started = (fresh.pipeline_state, fresh.obs, fresh.info["privileged"], zeros, fresh.metrics["distance"])
            return select_where(done, started, unchanged())

        pipeline_state, obs, privileged, steps, start = jax.lax.cond(jnp.any(done), with_resets, unchanged)
        info = dict(state.info, privileged=privileged, steps=steps, start_distance=start)
        return state.replace(pipeline_state=pipeline_state, obs=obs, info=info)

    def observe(self, state: State) -> State:
        self._check_count(state.reward.shape[0])
        return jax.vmap(self.base.observe)(state)

    def _start_episodes(self, state: State, keys) -> State:
        zeros = jnp.zeros(keys.shape[:-1])
        reset_rng = jax.vmap(lambda k: jax.random.fold_in(k, 1))(keys)
        info = dict(state.info, steps=zeros, truncation=zeros, start_distance=state.metrics["distance"])
        return state.replace(info=dict(info, reset_rng=reset_rng))

    def _check_count(self, batch: int):
        if batch != self.num_worlds:
            raise ValueError(f"batch of {batch} worlds: this BatchedEnv resets and renders {self.num_worlds}")

    # --- step groups ----------------------------------------------------------------------
    def branch(self, state: State, group_size: int) -> State:
        """(B, ...) -> (B * G, ...): G adjacent copies of every world (GRPO step groups)."""
        batch = state.reward.shape[0]
        return self._resize(state, batch * group_size, lambda x: branch_leaf(x, group_size))

    def pick(self, state: State, group_size: int, choice) -> State:
        """(B * G, ...) -> (B, ...) keeping candidate choice[b] of world b."""
        batch = state.reward.shape[0]
        return self._resize(state, batch // group_size, lambda x: pick_leaf(x, group_size, choice))

    def _resize(self, state: State, batch: int, per_world) -> State:
        """Applies `per_world` to every per-world leaf; leaves shared by all worlds (MJX-Warp scratch
        buffers: the shape of the unbatched template) become those sized for `batch` worlds."""
        old = getattr(self._base_for(state.reward.shape[0]), "data_template", None)
        new = getattr(self._base_for(batch), "data_template", None)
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


def _cdpr_env(config: EnvConfig, num_worlds: int, observed: bool):
    from mjx_cdpr.env import CDPREnv

    return CDPREnv(config, num_worlds=num_worlds, build_renderer=observed)


make_env = BatchedEnv
