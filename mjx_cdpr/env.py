"""The CDPR task environment (brax Env) and the batched, auto-resetting training env.

API (docs/design.md, Contract 1):
    CDPREnv(config, num_worlds=1, split="train", render_devices=None)   unbatched brax Env
        .reset(rng) / .reset_with(rng, instruction) / .step(state, action)
        .instructions (tuple of str), .action_size (chunk * 5), .observation_size
    make_env(config, num_worlds, split="train") -> batched env: vmap + EpisodeWrapper +
        AutoResetWrapper (fresh scene per episode, keys carried in state.info["reset_rng"]);
        .reset(keys (N, 2)), .reset_with(keys, instruction ids (N,)), .step(state, (N, chunk, 5)).
    batch(env)   the same stack around an existing CDPREnv.
    EnvState   the pipeline state (physics data, controller/target state, scene, task).

One step = one decision = config.chunk sub-actions, each held config.ctrl_dt with the PID run
every physics substep. Success ends the episode (done = 1); truncation at
config.episode_decisions is the EpisodeWrapper's job. Rendering (config.render) needs
impl="warp" (see rendering.py); `split` picks the train or eval seed stream for scenes.
"""

from __future__ import annotations

from mjx_cdpr.rendering import CAMERAS, BatchRenderer  # first: it quiets Warp before MJX loads it

# isort: split

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from brax.envs.base import Env, State, Wrapper  # noqa: E402
from brax.envs.wrappers.training import EpisodeWrapper, VmapWrapper  # noqa: E402
from flax import struct  # noqa: E402
from mujoco import mjx  # noqa: E402

from mjx_cdpr import actions as cdpr_actions  # noqa: E402
from mjx_cdpr import controller as cdpr_controller  # noqa: E402
from mjx_cdpr import rewards, robot, scenes, tasks  # noqa: E402
from mjx_cdpr.config import ACTION_DIM, EnvConfig  # noqa: E402
from mjx_cdpr.worlds import select_where  # noqa: E402

SPLITS = ("train", "eval")


@struct.dataclass
class EnvState:
    data: mjx.Data
    controller: cdpr_controller.ControllerState
    target: cdpr_actions.TargetState
    scene: scenes.Scene
    instruction: jax.Array  # int32
    start_pos: jax.Array  # (3,) EE position at reset
    distance: jax.Array  # distance to the target after the last sub-action


class CDPREnv(Env):
    def __init__(self, config: EnvConfig, num_worlds: int = 1, split: str = "train", render_devices=None):
        config.validate()
        if split not in SPLITS:
            raise ValueError(f"split={split!r} must be one of {SPLITS}")
        if not isinstance(num_worlds, int) or num_worlds < 1:
            raise ValueError(f"num_worlds={num_worlds!r} must be an int >= 1")
        self.config = config
        self.num_worlds = num_worlds
        self.instructions = tasks.instruction_set(config.instructions)
        self._stream = config.train_stream if split == "train" else config.eval_stream
        self.mj_model, self.index = robot.build_model(config)
        self.mx = mjx.put_model(self.mj_model, impl=config.impl)
        if config.impl == "warp":
            self.mx = _quiet_linesearch(self.mx)
            self._data_template = mjx.make_data(
                self.mj_model,
                impl="warp",
                naconmax=num_worlds * config.warp_contacts_per_world,
                njmax=config.warp_constraints_per_world,
            )
        else:
            self._data_template = mjx.make_data(self.mj_model, impl="jax")
        self.n_substeps = self.index.n_substeps(config.ctrl_dt)
        self.controller_params = cdpr_controller.DEFAULT_PARAMS
        self.bounds = cdpr_actions.workspace_bounds(self.index)
        self.layout = scenes.layout_from_model(self.mj_model, self.index)
        self.renderer = (
            BatchRenderer(self.mj_model, num_worlds, config.image_size, CAMERAS, render_devices)
            if config.render
            else None
        )

    # --- brax Env interface -------------------------------------------------------------
    @property
    def action_size(self) -> int:
        return self.config.chunk * ACTION_DIM

    @property
    def observation_size(self):
        sizes = {"proprio": (5,), "instruction": ()}
        if self.config.render:
            size = self.config.image_size
            sizes.update({f"pixels/{name}": (size, size, 3) for name in CAMERAS})
        return sizes

    @property
    def backend(self) -> str:
        return f"mjx-{self.config.impl}"

    def reset(self, rng: jax.Array) -> State:
        key_scene, key_instruction = jax.random.split(scenes.scene_key(rng, self._stream))
        scene = scenes.sample_scene(key_scene, self.config, self.layout)
        instruction = tasks.sample_instruction(key_instruction, len(self.instructions), scene.present)
        return self.reset_to(scene, instruction)

    def instruction_index(self, instruction):
        """A str or int instruction as its checked id in this env's set (a traced id passes through)."""
        if isinstance(instruction, str):
            return tasks.instruction_id(instruction, self.instructions)
        if isinstance(instruction, (int, np.integer)) and not 0 <= int(instruction) < len(self.instructions):
            raise ValueError(f"instruction id {int(instruction)} out of range [0, {len(self.instructions)})")
        return instruction

    def reset_with(self, rng: jax.Array, instruction) -> State:
        """Like reset, with a given instruction (str or int id, may be traced); same key => same state."""
        instruction = jnp.asarray(self.instruction_index(instruction), jnp.int32)
        key_scene, _ = jax.random.split(scenes.scene_key(rng, self._stream))
        scene = scenes.sample_scene(key_scene, self.config, self.layout, tasks.instruction_object(instruction))
        return self.reset_to(scene, instruction)

    def step(self, state: State, action: jax.Array) -> State:
        action = self._chunk_of(action)
        clean, nan_count = cdpr_actions.sanitize(action)
        model = self._model_for(state.pipeline_state.scene)

        def sub_action(carry, sub):
            ps, succeeded = carry
            target = cdpr_actions.apply_subaction(ps.target, sub, self.bounds)
            data, ctrl = cdpr_controller.hold(
                model,
                ps.data,
                ps.controller,
                target.pos,
                target.yaw,
                target.gripper,
                self.n_substeps,
                self.controller_params,
                self.index,
            )
            ps = ps.replace(data=data, controller=ctrl, target=target)
            distance, ok, tight = self._measure(ps)
            live = 1.0 - succeeded  # no reward after success: the episode is over
            terms = rewards.reward_terms(ps.distance, distance, ok, sub, self.config)
            terms = {name: value * live for name, value in terms.items()}
            ps = ps.replace(distance=distance)
            return (ps, jnp.maximum(succeeded, ok)), (terms, tight)

        (ps, succeeded), (terms, tight) = jax.lax.scan(sub_action, (state.pipeline_state, jnp.zeros(())), clean)
        terms = {name: jnp.sum(value) for name, value in terms.items()}
        reward = rewards.total_reward(terms)
        obs, ps = self._observe(ps, model)
        privileged = self._privileged(ps)
        metrics = dict(
            terms,
            success=succeeded,
            distance=ps.distance,
            nan_actions=nan_count.astype(jnp.float32),
            success_tight=jnp.max(tight),
        )
        # Keeps later renderer calls (e.g. a reset after this step) ordered after this one.
        obs, reward, succeeded, metrics = jax.lax.optimization_barrier((obs, reward, succeeded, metrics))
        info = dict(state.info, success=succeeded, privileged=privileged)
        return state.replace(pipeline_state=ps, obs=obs, reward=reward, done=succeeded, metrics=metrics, info=info)

    # --- internals ----------------------------------------------------------------------
    def _chunk_of(self, action: jax.Array) -> jax.Array:
        chunk = self.config.chunk
        action = jnp.asarray(action, jnp.float32)
        if action.shape == (chunk * ACTION_DIM,):
            action = action.reshape(chunk, ACTION_DIM)
        if action.shape != (chunk, ACTION_DIM):
            raise ValueError(
                f"action shape {action.shape} is wrong: CDPREnv.step takes one world's chunk of "
                f"shape ({chunk}, {ACTION_DIM}) or ({chunk * ACTION_DIM},) (batched envs add a "
                f"leading world axis)"
            )
        return action

    def _model_for(self, scene: scenes.Scene) -> mjx.Model:
        """The scene's model: its active objects under gravity (parked ones held), its visuals."""
        mx = self.mx.replace(body_gravcomp=robot.object_gravcomp(self.index, self.mx.body_gravcomp, scene.present))
        return scenes.apply_visuals(mx, scene.visuals) if self.config.render else mx

    def _ee_pos(self, data: mjx.Data) -> jax.Array:
        return data.xpos[self.index.ee_body_id]

    def _tool_pos(self, data: mjx.Data, instruction: jax.Array) -> jax.Array:
        """The point a task measures: the gripper centre for "move to", the EE base for directions."""
        gripper = data.site_xpos[self.index.gripper_site_id]
        return jnp.where(tasks.is_object_instruction(instruction), gripper, self._ee_pos(data))

    def _object_pos(self, data: mjx.Data) -> jax.Array:
        return data.xpos[jnp.asarray(self.index.object_body_ids)]

    def _target_pos(self, ps: EnvState) -> jax.Array:
        return tasks.target_position(
            ps.instruction, ps.start_pos, self._object_pos(ps.data), self.config.direction_goal_distance
        )

    def _measure(self, ps: EnvState) -> tuple[jax.Array, jax.Array, jax.Array]:
        """(distance to target, success, tight success) of the current physics state."""
        tool = self._tool_pos(ps.data, ps.instruction)
        target_pos = self._target_pos(ps)
        distance = tasks.distance_to_target(ps.instruction, tool, target_pos)
        ok, tight = tasks.success(ps.instruction, tool, ps.start_pos, target_pos, self.config)
        return distance, ok, tight

    def reset_to(self, scene: scenes.Scene, instruction: jax.Array) -> State:
        """Reset to a given scene (e.g. an edited sample) and instruction id."""
        qpos, ctrl = robot.reset_qpos(self.index, scene.ee_start, 0.0, scene.object_pos)
        data = self._data_template.replace(qpos=qpos, ctrl=ctrl)
        model = self._model_for(scene)
        data = mjx.forward(model, data)
        ee = self._ee_pos(data)
        ps = EnvState(
            data=data,
            controller=cdpr_controller.init_controller_state(self.controller_params, self.index, scene.ee_start, data),
            target=cdpr_actions.init_target(scene.ee_start),
            scene=scene,
            instruction=jnp.asarray(instruction, jnp.int32),
            start_pos=ee,
            distance=jnp.zeros(()),
        )
        ps = ps.replace(distance=self._measure(ps)[0])
        obs, ps = self._observe(ps, model)
        zero = jnp.zeros(())
        metrics = {name: zero for name in rewards.TERM_NAMES}
        metrics.update(success=zero, distance=ps.distance, nan_actions=zero, success_tight=zero)
        info = {"success": zero, "privileged": self._privileged(ps)}
        return State(pipeline_state=ps, obs=obs, reward=zero, done=zero, metrics=metrics, info=info)

    def _observe(self, ps: EnvState, model: mjx.Model) -> tuple[dict, EnvState]:
        yaw = robot.ee_yaw(self.index, ps.data.qpos)
        gripper = ps.data.qpos[self.index.gripper_qpos_adr[0]]
        proprio = jnp.concatenate([self._ee_pos(ps.data), jnp.stack([yaw, gripper])]).astype(jnp.float32)
        obs = {"proprio": proprio, "instruction": ps.instruction}
        if self.renderer is not None:
            images, data = self.renderer.render(model, ps.data)
            obs.update({f"pixels/{name}": image for name, image in images.items()})
            ps = ps.replace(data=data)
        return obs, ps

    def _privileged(self, ps: EnvState) -> dict:
        slots = jnp.clip(ps.scene.object_ids, 0)
        object_pos = jnp.where((ps.scene.object_ids >= 0)[:, None], self._object_pos(ps.data)[slots], 0.0)
        return {
            "ee_pos": self._ee_pos(ps.data),
            "start_pos": ps.start_pos,
            "target_pos": self._target_pos(ps),
            "object_pos": object_pos,
            "object_ids": ps.scene.object_ids,
            "instruction": ps.instruction,
        }


def _quiet_linesearch(mx: mjx.Model) -> mjx.Model:
    """MJX-Warp prints a line per step when the solver's line search uses all its iterations (here:
    now and then in a few worlds of thousands, each step still improves the solution), burying the
    trainer's progress. Buffer-overflow warnings stay on: those mean dropped contacts/constraints."""
    from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType

    impl = mx.opt._impl
    quiet = impl.replace(warn_overflow=int(impl.warn_overflow) & ~int(OverflowType.LS_ITERATIONS))
    return mx.replace(opt=mx.opt.replace(_impl=quiet))


class AutoResetWrapper(Wrapper):
    """Auto-reset with a fresh scene per episode (brax's replays each world's first scene).

    Keys for the next episode live in state.info["reset_rng"]. Worlds that are done after a
    step get the pipeline state, obs and info["privileged"] of a fresh reset (what the next
    action acts on); reward, done, metrics and info["success"] / ["truncation"] still describe
    the step just taken, as in brax.
    """

    def reset(self, rng: jax.Array) -> State:
        keys = jax.vmap(jax.random.split)(rng)
        state = self.env.reset(keys[:, 0])
        state.info["reset_rng"] = keys[:, 1]
        return state

    def reset_with(self, rng: jax.Array, instructions: jax.Array) -> State:
        """Batched reset with given instruction ids (N,); later auto-resets draw instructions."""
        keys = jax.vmap(jax.random.split)(rng)
        state = jax.vmap(self.unwrapped.reset_with)(keys[:, 0], jnp.asarray(instructions, jnp.int32))
        # The fields brax's EpisodeWrapper.reset adds, so EpisodeWrapper.step works on this state.
        zeros = jnp.zeros(rng.shape[:-1])
        episode_metrics = {"sum_reward": zeros, "length": zeros, **{name: zeros for name in state.metrics}}
        state.info.update(
            steps=zeros, truncation=zeros, episode_done=zeros, episode_metrics=episode_metrics, reset_rng=keys[:, 1]
        )
        return state

    def step(self, state: State, action: jax.Array) -> State:
        steps = jnp.where(state.done > 0, 0.0, state.info["steps"])
        state.info.update(steps=steps)
        state = state.replace(done=jnp.zeros_like(state.done))
        state = self.env.step(state, action)
        # The barrier makes the reset (and its renderer calls) wait for this step's observation.
        reset_rng, _ = jax.lax.optimization_barrier((state.info["reset_rng"], state.obs))
        keys = jax.vmap(jax.random.split)(reset_rng)
        done = state.done > 0

        def with_resets():
            fresh = self.env.reset(keys[:, 0])
            return select_where(
                done,
                (fresh.pipeline_state, fresh.obs, fresh.info["privileged"]),
                (state.pipeline_state, state.obs, state.info["privileged"]),
            )

        pipeline_state, obs, privileged = jax.lax.cond(
            jnp.any(done), with_resets, lambda: (state.pipeline_state, state.obs, state.info["privileged"])
        )
        info = dict(state.info, reset_rng=keys[:, 1], privileged=privileged)
        return state.replace(pipeline_state=pipeline_state, obs=obs, info=info)


def batch(env: CDPREnv) -> AutoResetWrapper:
    """vmap over env.num_worlds worlds + brax EpisodeWrapper (truncation) + fresh-scene auto-reset."""
    return AutoResetWrapper(EpisodeWrapper(VmapWrapper(env), env.config.episode_decisions, 1))


def make_env(config: EnvConfig, num_worlds: int, split: str = "train", render_devices=None) -> AutoResetWrapper:
    """Batched env: reset(keys (N, 2)), reset_with(keys, ids (N,)), step(state, actions (N, chunk, 5))."""
    return batch(CDPREnv(config, num_worlds=num_worlds, split=split, render_devices=render_devices))
