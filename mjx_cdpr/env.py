"""The CDPR task environment: one world as a brax Env (docs/design.md, Contract 1).

API:
    CDPREnv(config, num_worlds=1, build_renderer=True, render_devices=None)   unbatched brax Env
        .reset(rng, stream=None, observe=True) / .reset_with(rng, instruction, stream=None, observe=True)
        .relabel(state, instruction)   a fresh episode told another instruction in the same scene
        .step(state, action) = .observe(.advance(state, action))
        .advance(state, action)   physics, reward and success of one decision; pixels not re-rendered
        .observe(state)           renders the cameras into state.obs (no-op without rendering)
        .instructions (tuple of str), .action_size (chunk * 5), .observation_size, .data_template
    EnvState   the pipeline state (physics data, controller/target state, scene, task).

One step = one decision = config.chunk sub-actions, each held config.ctrl_dt with the PID run
every physics substep. Success ends the episode (done = 1), unless config.hold (then only the episode limit
does); the episode limit, auto-reset and batching are mjx_cdpr.batched.BatchedEnv's.
info["subaction_distance"] (chunk,): the distance to the target after each sub-action of the decision (in info:
brax's wrappers sum every metric over an episode and take them for scalars).
Rendering (config.render) needs impl="warp" (see rendering.py) and renders a batch of exactly `num_worlds`
worlds (call observe under vmap).
`stream` is the scene seed stream folded into the key (EnvConfig.stream_of(split); default train).
"""

from __future__ import annotations

from mjx_cdpr.rendering import CAMERAS, BatchRenderer  # first: it quiets Warp before MJX loads it

# isort: split

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from brax.envs.base import Env, State  # noqa: E402
from flax import struct  # noqa: E402
from mujoco import mjx  # noqa: E402

from mjx_cdpr import actions as cdpr_actions  # noqa: E402
from mjx_cdpr import controller as cdpr_controller  # noqa: E402
from mjx_cdpr import rewards, robot, scenes, tasks  # noqa: E402
from mjx_cdpr.config import ACTION_DIM, CRITIC_OBS_DIM, EnvConfig  # noqa: E402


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
    def __init__(self, config: EnvConfig, num_worlds: int = 1, build_renderer: bool = True, render_devices=None):
        """`build_renderer=False`: an env that is stepped but never observed (e.g. GRPO's candidate batch),
        so no render context is allocated for it."""
        config.validate()
        if not isinstance(num_worlds, int) or num_worlds < 1:
            raise ValueError(f"num_worlds={num_worlds!r} must be an int >= 1")
        self.config = config
        self.num_worlds = num_worlds
        self.instructions = tasks.instruction_set(config.instructions)
        self.mj_model, self.index = robot.build_model(config)
        self.mx = mjx.put_model(self.mj_model, impl=config.impl)
        if config.impl == "warp":
            self.mx = _quiet_linesearch(self.mx)
            self.data_template = mjx.make_data(
                self.mj_model,
                impl="warp",
                naconmax=num_worlds * config.warp_contacts_per_world,
                njmax=config.warp_constraints_per_world,
            )
        else:
            self.data_template = mjx.make_data(self.mj_model, impl="jax")
        self.n_substeps = self.index.n_substeps(config.ctrl_dt)
        self.controller_params = cdpr_controller.DEFAULT_PARAMS
        self.bounds = cdpr_actions.workspace_bounds(self.index)
        self.layout = scenes.layout_from_model(self.mj_model, self.index)
        self.renderer = (
            BatchRenderer(self.mj_model, num_worlds, config.camera_size, CAMERAS, render_devices)
            if config.render and build_renderer
            else None
        )

    # --- brax Env interface -------------------------------------------------------------
    @property
    def action_size(self) -> int:
        return self.config.chunk * ACTION_DIM

    @property
    def observation_size(self):
        sizes = {
            "proprio": (self.config.proprio_size,),
            "instruction": (),
            "state": (self.state_size,),
            "critic": (CRITIC_OBS_DIM,),
        }
        if self.config.render:
            size = self.config.camera_size
            sizes.update({f"pixels/{name}": (size, size, 3) for name in CAMERAS})
        return sizes

    @property
    def state_size(self) -> int:
        """Length of obs["state"]: proprio then the instruction one-hot (the vector brax's agents read)."""
        return self.config.proprio_size + len(self.instructions)

    @property
    def backend(self) -> str:
        return f"mjx-{self.config.impl}"

    def _stream(self, stream):
        return self.config.train_stream if stream is None else stream

    def reset(self, rng: jax.Array, stream=None, observe: bool = True) -> State:
        key_scene, key_instruction = jax.random.split(scenes.scene_key(rng, self._stream(stream)))
        scene = scenes.sample_scene(key_scene, self.config, self.layout)
        instruction = tasks.sample_instruction(
            key_instruction, len(self.instructions), scene.present, self.config.object_share
        )
        return self.reset_to(scene, instruction, observe=observe)

    def instruction_index(self, instruction):
        """A str or int instruction as its checked id in this env's set (a traced id passes through)."""
        if isinstance(instruction, str):
            return tasks.instruction_id(instruction, self.instructions)
        if isinstance(instruction, (int, np.integer)) and not 0 <= int(instruction) < len(self.instructions):
            raise ValueError(f"instruction id {int(instruction)} out of range [0, {len(self.instructions)})")
        return instruction

    def reset_with(self, rng: jax.Array, instruction, stream=None, observe: bool = True) -> State:
        """Like reset, with a given instruction (str or int id, may be traced); same key => same state."""
        instruction = jnp.asarray(self.instruction_index(instruction), jnp.int32)
        key_scene, _ = jax.random.split(scenes.scene_key(rng, self._stream(stream)))
        scene = scenes.sample_scene(key_scene, self.config, self.layout, tasks.instruction_object(instruction))
        return self.reset_to(scene, instruction, observe=observe)

    def relabel(self, state: State, instruction) -> State:
        """A freshly reset episode (before its first decision) told another instruction in the same scene: the
        target, distance, reward and success and the observation's instruction (obs["instruction"], the one-hot in
        obs["state"], the privileged offset) follow `instruction`; the scene, the physics and the rendered images
        stay. The validator's swapped-instruction control (train/eval/validator.py) runs on it."""
        instruction = jnp.asarray(self.instruction_index(instruction), jnp.int32)
        ps = state.pipeline_state.replace(instruction=instruction)
        ps = ps.replace(distance=self._measure(ps)[0])
        obs = dict(state.obs, **self._state_obs(ps))
        metrics = dict(state.metrics, distance=ps.distance, closest_distance=ps.distance)
        info = dict(state.info, privileged=self._privileged(ps), subaction_distance=self._unmoved(ps))
        return state.replace(pipeline_state=ps, obs=obs, metrics=metrics, info=info)

    def step(self, state: State, action: jax.Array) -> State:
        return self.observe(self.advance(state, action))

    def advance(self, state: State, action: jax.Array) -> State:
        """One decision's physics, reward terms and success; obs gets the new proprio (pixels: call observe)."""
        action = self._chunk_of(action)
        clean, nan_count = cdpr_actions.sanitize(action)
        model = self._physics_model(state.pipeline_state.scene)

        def sub_action(carry, sub):
            ps, succeeded, closest = carry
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
            live = 1.0 if self.config.hold else 1.0 - succeeded  # no reward after success: the episode is over
            terms = rewards.reward_terms(ps.distance, distance, ok, sub, self.config.reward)
            terms = {name: value * live for name, value in terms.items()}
            ps = ps.replace(distance=distance)
            return (ps, jnp.maximum(succeeded, ok), jnp.minimum(closest, distance)), (terms, tight, distance)

        start = (state.pipeline_state, jnp.zeros(()), state.pipeline_state.distance)
        (ps, succeeded, closest), (terms, tight, distances) = jax.lax.scan(sub_action, start, clean)
        terms = {name: jnp.sum(value) for name, value in terms.items()}
        reward = rewards.total_reward(terms)
        metrics = dict(  # entries a wrapper added to the incoming metrics (e.g. brax's EvalWrapper) are kept
            state.metrics,
            **terms,
            success=succeeded,
            distance=ps.distance,
            closest_distance=closest,
            nan_actions=nan_count.astype(jnp.float32),
            success_tight=jnp.max(tight),
        )
        obs = dict(state.obs, **self._state_obs(ps))
        info = dict(state.info, success=succeeded, privileged=self._privileged(ps), subaction_distance=distances)
        done = jnp.zeros_like(succeeded) if self.config.hold else succeeded  # hold: the episode limit ends it
        return state.replace(pipeline_state=ps, obs=obs, reward=reward, done=done, metrics=metrics, info=info)

    def observe(self, state: State) -> State:
        """state with both camera images rendered from its physics (call under vmap over num_worlds)."""
        if not self.config.render:
            return state
        if self.renderer is None:
            raise ValueError("this CDPREnv was built with build_renderer=False: it cannot render observations")
        ps = state.pipeline_state
        images, data = self.renderer.render(self._render_model(ps.scene), ps.data)
        obs = dict(state.obs, **{f"pixels/{name}": image for name, image in images.items()})
        return state.replace(pipeline_state=ps.replace(data=data), obs=obs)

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

    def _physics_model(self, scene: scenes.Scene) -> mjx.Model:
        """The scene's model for physics: its active objects under gravity, the parked ones held."""
        return self.mx.replace(body_gravcomp=robot.object_gravcomp(self.index, self.mx.body_gravcomp, scene.present))

    def _render_model(self, scene: scenes.Scene) -> mjx.Model:
        """The scene's model for the renderer: its per-world visuals (domain randomisation)."""
        return scenes.apply_visuals(self.mx, scene.visuals)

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

    def reset_to(self, scene: scenes.Scene, instruction: jax.Array, observe: bool = True) -> State:
        """Reset to a given scene (e.g. an edited sample) and instruction id. `observe=False` leaves the
        images blank (a batched env renders once after choosing which worlds reset)."""
        qpos, ctrl = robot.reset_qpos(self.index, scene.ee_start, 0.0, scene.object_pos)
        data = self.data_template.replace(qpos=qpos, ctrl=ctrl)
        data = mjx.forward(self._physics_model(scene), data)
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
        obs = self._state_obs(ps)
        if self.config.render:
            size = self.config.camera_size
            obs.update({f"pixels/{name}": jnp.zeros((size, size, 3), jnp.uint8) for name in CAMERAS})
        zero = jnp.zeros(())
        metrics = {name: zero for name in rewards.TERM_NAMES}
        metrics.update(
            success=zero, distance=ps.distance, closest_distance=ps.distance, nan_actions=zero, success_tight=zero
        )
        info = {"success": zero, "privileged": self._privileged(ps), "subaction_distance": self._unmoved(ps)}
        state = State(pipeline_state=ps, obs=obs, reward=zero, done=zero, metrics=metrics, info=info)
        return self.observe(state) if observe else state

    def _unmoved(self, ps: EnvState) -> jax.Array:
        """info["subaction_distance"] before any sub-action: the current distance, chunk times."""
        return jnp.full(self.config.chunk, ps.distance)

    def _state_obs(self, ps: EnvState) -> dict:
        """The non-image observations: proprio (EE pose, gripper; + target offset when privileged_obs),
        the instruction id, `state` (proprio + instruction one-hot) for state-based agents, and `critic`
        (target - tool, tool position: simulator state for an asymmetric critic or an auxiliary target in
        training, never a policy input)."""
        yaw = robot.ee_yaw(self.index, ps.data.qpos)
        gripper = ps.data.qpos[self.index.gripper_qpos_adr[0]]
        tool = self._tool_pos(ps.data, ps.instruction)
        offset = self._target_pos(ps) - tool
        parts = [self._ee_pos(ps.data), jnp.stack([yaw, gripper])]
        if self.config.privileged_obs:
            parts.append(offset)
        proprio = jnp.concatenate(parts).astype(jnp.float32)
        one_hot = jax.nn.one_hot(ps.instruction, len(self.instructions), dtype=jnp.float32)
        return {
            "proprio": proprio,
            "instruction": ps.instruction,
            "state": jnp.concatenate([proprio, one_hot]),
            "critic": jnp.concatenate([offset, tool]).astype(jnp.float32),
        }

    def _privileged(self, ps: EnvState) -> dict:
        present = ps.scene.object_ids >= 0
        slots = jnp.clip(ps.scene.object_ids, 0)
        object_pos = jnp.where(present[:, None], self._object_pos(ps.data)[slots], 0.0)
        object_start = jnp.where(present[:, None], ps.scene.object_pos[slots], 0.0)
        return {
            "ee_pos": self._ee_pos(ps.data),
            "tool_pos": self._tool_pos(ps.data, ps.instruction),
            "start_pos": ps.start_pos,
            "target_pos": self._target_pos(ps),
            "object_pos": object_pos,
            "object_start_pos": object_start,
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
