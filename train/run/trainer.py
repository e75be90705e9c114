"""One training run: builds env, policy, optimiser and mesh from a TrainConfig, and the jitted update.

`Trainer.step(update)` is one end-to-end jitted update (purejaxrl style): fresh reset
-> rollout (shard_map over worlds) -> advantages -> epochs x minibatches of SGD.
All randomness of update u comes from fold_in(seed, u) (see checkpoint.py on resume).
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx
from jax.sharding import PartitionSpec as P

from mjx_cdpr.batched import BatchedEnv
from train.algos import grpo as grpo_lib
from train.algos import ppo as ppo_lib
from train.algos.agent import build_agent
from train.algos.rollout import episode_stats, rollout, world_keys
from train.algos.update import make_optimizer, sgd_epochs
from train.run import sharding
from train.run.checkpoint import flat_params, unflat_params
from train.run.config import ConfigError

AXIS = sharding.AXIS


WARMUP_OBJECTS_PER_DIRECTION = 8  # the warm-up's object scenes per direction scene, in the pool and in a step
AUX_WARMUP_SALT = 0x5EED  # the warm-up's scene keys: apart from the updates' (fold_in of the update number)


def policy_config(cfg, env_cfg, value_head: bool):
    """The run's PolicyConfig: the named config with policy.overrides, sized to the env (chunk, proprio, the
    cameras' resolution as the towers' input: camera_size = tower_size = env.camera_size) and to the training
    options (stage, critic, auxiliary head). An override of a size the run sets that says otherwise is refused
    by name, as is every bad policy setting (ConfigError naming policy.overrides.<key>)."""
    from mjx_cdpr.config import CRITIC_OBS_DIM, TARGET_OFFSET_DIM
    from policies import get_config

    given = cfg.policy.overrides
    overrides = dict(given)
    stage, section = ("grpo", cfg.grpo) if cfg.stage == "grpo" else ("ppo", cfg.ppo)

    def run_sets(key, value, by: str):
        if key in given and given[key] != value:
            raise ConfigError(
                f"config policy.overrides.{key}={given[key]!r} is invalid: must be {value!r} or left out ({by})"
            )
        overrides[key] = value

    run_sets("chunk", env_cfg.chunk, "env.chunk sets it")
    if env_cfg.render:  # the towers see the camera's pixels as rendered: no resize in the graph
        tower = overrides.get("tower_size", env_cfg.camera_size)
        if tower != env_cfg.camera_size:
            raise ConfigError(
                f"config policy.overrides.tower_size={tower!r} differs from env.camera_size={env_cfg.camera_size}: "
                "the towers take the camera's resolution as it is (set both to the same size)"
            )
        patch = overrides.get("patch_size", _named_policy(cfg.policy.name).patch_size)
        if isinstance(patch, int) and patch > 0 and env_cfg.camera_size % patch:
            raise ConfigError(
                f"config env.camera_size={env_cfg.camera_size} is invalid: must be a multiple of the policy's "
                f"patch_size {patch} (its towers read the camera's pixels as they are)"
            )
        run_sets("camera_size", env_cfg.camera_size, "env.camera_size sets it")
        overrides["tower_size"] = env_cfg.camera_size
    if given.get("proprio_dim", 1) != 0:  # 0: no proprio token; else the token reads the env's whole proprio vector
        by = f"the env's proprio size at env.privileged_obs={env_cfg.privileged_obs}; 0: no proprio token"
        run_sets("proprio_dim", env_cfg.proprio_size, by)
    run_sets(
        "value_head", value_head, f"stage={stage!r} sets it: {'PPO has' if value_head else 'GRPO has no'} value head"
    )
    privileged = value_head and cfg.ppo.critic == "privileged"
    run_sets("critic_dim", CRITIC_OBS_DIM if privileged else 0, f"ppo.critic={cfg.ppo.critic!r} sets it")
    if section.aux_coef > 0:
        run_sets("aux_dim", TARGET_OFFSET_DIM, f"{stage}.aux_coef > 0 sets it: the target's offset")
    else:
        _check_untrained_aux_head(given, stage)
    try:
        return get_config(cfg.policy.name, **overrides)
    except (ValueError, TypeError) as err:
        raise ConfigError(_policy_error(str(err))) from None


def _named_policy(name):
    from policies import get_config

    try:
        return get_config(name)
    except ValueError as err:
        raise ConfigError(f"config policy.name={name!r} is invalid: {err}") from None


def _check_untrained_aux_head(given: dict, stage: str) -> None:
    """With {stage}.aux_coef 0 no loss trains an auxiliary head: in a PPO stage it would stay as initialised (the
    warm-up too needs ppo.aux_coef > 0), so neither a head nor the action head reading it is taken; a GRPO stage
    may keep (aux_dim) and read the head its PPO stage trained (--init-from)."""
    from mjx_cdpr.config import TARGET_OFFSET_DIM

    aux_dim = given.get("aux_dim", 0)
    if stage == "ppo" and given.get("aux_to_action", False) is True:
        raise ConfigError(
            "config policy.overrides.aux_to_action=True is invalid: must be false unless ppo.aux_coef > 0 (the "
            "action head would read an auxiliary head that is never trained)"
        )
    if stage == "ppo" and aux_dim != 0:
        raise ConfigError(
            f"config policy.overrides.aux_dim={aux_dim!r} is invalid: must be 0 or left out unless ppo.aux_coef > 0 "
            "(no loss would train the head)"
        )
    if aux_dim not in (0, TARGET_OFFSET_DIM):
        raise ConfigError(
            f"config policy.overrides.aux_dim={aux_dim!r} is invalid: must be 0 or {TARGET_OFFSET_DIM} (the "
            "target's offset)"
        )
    if given.get("aux_to_action", False) is True and not aux_dim:
        raise ConfigError(
            f"config policy.overrides.aux_to_action=True is invalid: needs an auxiliary head: {stage}.aux_coef > 0, "
            f"or policy.overrides.aux_dim={TARGET_OFFSET_DIM} to keep the one the --init-from run trained"
        )


def _policy_error(text: str) -> str:
    """A PolicyConfig error ("PolicyConfig.<field>...", "llm.<field>...", "unknown ...") as the dotted setting."""
    if text.startswith("PolicyConfig."):
        return "config policy.overrides." + text.removeprefix("PolicyConfig.")
    if text.startswith(("dino", "siglip", "llm")):
        return "config policy.overrides." + text
    return f"config policy.overrides: {text}"


def policy_tokenizer(cfg, pcfg):
    """The tokenizer for a randomly initialised policy: policy.tokenizer's folder, else the built-in one
    (with policy.random_weights, the built-in word-level tokenizer whatever the config's vocabulary). Its ids
    must be rows of the policy's token table: an override that breaks that is refused by name."""
    from policies import build_word_tokenizer, tokenizer_for
    from policies.tokenizer import load_tokenizer

    if cfg.policy.tokenizer or cfg.policy.random_weights:
        tokenizer = load_tokenizer(cfg.policy.tokenizer) if cfg.policy.tokenizer else build_word_tokenizer()
        if len(tokenizer) > pcfg.llm.vocab_size:
            raise ConfigError(
                f"config policy.overrides.llm.vocab_size={pcfg.llm.vocab_size} is invalid: must be at least "
                f"{len(tokenizer)}, the tokenizer's vocabulary"
            )
        return tokenizer
    try:
        return tokenizer_for(pcfg)
    except ValueError:
        pass
    named = _named_policy(cfg.policy.name)
    try:
        tokenizer_for(named)
    except ValueError:
        raise ConfigError(
            f"policy.name={cfg.policy.name!r} has no built-in tokenizer: set policy.pretrained=<local "
            "snapshot folder> (weights and tokenizer), or policy.tokenizer=<local tokenizer folder>, or "
            "policy.random_weights=true (random weights and the word-level tokenizer: for measurement only)"
        ) from None
    # the named config fits the built-in tokenizer: one of its overrides does not
    key, want, have = next(
        (key, want, have)
        for key, want, have in (
            ("llm.vocab_size", named.llm.vocab_size, pcfg.llm.vocab_size),
            ("bos_id", named.bos_id, pcfg.bos_id),
            ("eos_id", named.eos_id, pcfg.eos_id),
            ("pad_id", named.pad_id, pcfg.pad_id),
        )
        if want != have
    )
    raise ConfigError(
        f"config policy.overrides.{key}={have!r} is invalid: must be {want!r} with the built-in word-level "
        "tokenizer (or give policy.tokenizer=<local tokenizer folder>)"
    )


def build_policy(cfg, env_cfg, value_head: bool = True, make_model=None, tokenizer=None):
    """(agent, trainable, frozen, policy config) for the run's policy. Its token table covers every
    instruction (mjx_cdpr.instructions.INSTRUCTIONS; the directions come first in every instruction set, so
    the ids of a directions-only env index it too).

    The model is policy.pretrained's snapshot (parts it lacks, e.g. the value head, freshly initialised) or a
    random init: with policy.random_weights the fast one (policies.init.random_init: no per-initialiser
    graphs), announced in the log. `make_model(policy_config)`: builds the model instead of the random init (the
    benchmark's fast init); `tokenizer`: used instead of the config's."""
    from mjx_cdpr import tasks
    from policies import OpenVLAOFT, distribution, prompts, random_init
    from policies.weights import load_pretrained

    pcfg = policy_config(cfg, env_cfg, value_head)
    if cfg.policy.pretrained:
        loaded = load_pretrained(cfg.policy.pretrained, pcfg, seed=cfg.policy.seed)
        model, tokenizer = loaded.model, tokenizer or loaded.tokenizer
    else:
        tokenizer = tokenizer or policy_tokenizer(cfg, pcfg)
        if make_model:
            model = make_model(pcfg)
        elif cfg.policy.random_weights:
            words = "a tokenizer from " + cfg.policy.tokenizer if cfg.policy.tokenizer else "the word-level tokenizer"
            print(
                f"[mjx-cdpr-train] WARNING: policy {pcfg.name!r} runs on RANDOM weights with {words} "
                "(policy.random_weights=true): for measurement only (speed, memory), not for results; "
                "pass policy.pretrained=<local snapshot folder> to train the real policy",
                flush=True,
            )
            model = random_init(pcfg, cfg.policy.seed)
        else:
            model = OpenVLAOFT(pcfg, rngs=nnx.Rngs(cfg.policy.seed))
    agent, trainable, frozen = build_agent(
        model,
        tasks.INSTRUCTIONS,
        lambda ins: prompts.tokenize_instructions(tokenizer, ins, cfg.policy.max_prompt_len),
        distribution,
        pcfg.num_images,
        pcfg.camera_size,
    )
    return agent, trainable, frozen, pcfg


def restore_policy(cfg, flat: dict):
    """(agent, params, policy config) of the run's policy with a checkpoint's trainable params (`flat`, as
    checkpoint.load_params reads them) over the frozen base rebuilt from the config."""
    agent, trainable, frozen, pcfg = build_policy(cfg, cfg.env, value_head=cfg.stage == "ppo")
    return agent, (unflat_params(trainable, flat), frozen), pcfg


def restore_run(run_dir, checkpoint: str = "best"):
    """(TrainConfig, agent, params, checkpoint meta) of a mjx-cdpr-train run folder's save `checkpoint` (best,
    latest or a step number), with checkpoint.load_selected's one-line errors."""
    from train.run.checkpoint import load_selected
    from train.run.rundir import run_config

    cfg = run_config(run_dir)
    flat, meta = load_selected(run_dir, checkpoint)
    agent, params, _ = restore_policy(cfg, flat)
    return cfg, agent, params, meta


class Trainer:
    def __init__(self, cfg, *, mesh=None, base_env_factory=None):
        self.cfg = cfg
        self.env_cfg = cfg.env
        self.mesh = mesh if mesh is not None else sharding.make_mesh(cfg.mesh.devices)
        self.num_devices = self.mesh.devices.size
        sharding.check_divisible(cfg.num_worlds, self.mesh)
        local_worlds = cfg.num_worlds // self.num_devices
        self.base_env_factory = base_env_factory
        self.env = BatchedEnv(self.env_cfg, local_worlds, base_env_factory=base_env_factory)
        self.is_grpo = cfg.stage == "grpo"
        if self.is_grpo and cfg.grpo.mode == "episode":
            groups = cfg.num_worlds // cfg.grpo.group_size
            if groups % self.num_devices:
                raise ValueError(
                    f"grpo episode mode: num_worlds / grpo.group_size = {groups} groups must be a "
                    f"multiple of the device count ({self.num_devices})"
                )
        self.agent, trainable, frozen, self.policy_cfg = build_policy(cfg, self.env_cfg, value_head=not self.is_grpo)
        self._initial_trainable = jax.device_get(trainable)
        section = cfg.stage_section
        self.section = section
        self.optimizer = make_optimizer(section.lr, section.max_grad_norm, None if self.is_grpo else cfg.ppo.value_lr)
        self.trainable, self.frozen = sharding.place_params(trainable, frozen, self.mesh, cfg.mesh.fsdp)
        # The frozen starting policy for GRPO's optional KL (a copy: the live params are donated).
        self.ref_trainable = jax.tree.map(jnp.copy, self.trainable) if self.is_grpo else None
        self.opt_state = sharding.replicate(self.optimizer.init(self.trainable), self.mesh)
        self.base_key = jax.random.PRNGKey(cfg.seed)
        self.init_from = None  # what the run started from (a previous stage's checkpoint), for the tables
        replicated = sharding.replicated(self.mesh)
        self._step = jax.jit(
            self._grpo_step if self.is_grpo else self._ppo_step,
            donate_argnums=(0, 1),
            out_shardings=(replicated, replicated, replicated),
        )

    def reinitialize(self):
        """Back to the freshly initialised trainable params and optimiser state (as after __init__)."""
        self.set_trainable(self._initial_trainable, as_reference=True)

    def set_trainable(self, trainable, opt_state=None, *, as_reference: bool = False):
        self.trainable = sharding.replicate(trainable, self.mesh)
        self.opt_state = sharding.replicate(
            self.optimizer.init(self.trainable) if opt_state is None else opt_state, self.mesh
        )
        if as_reference and self.is_grpo:
            self.ref_trainable = jax.tree.map(jnp.copy, self.trainable)

    @property
    def decisions_per_update(self) -> int:
        if self.is_grpo and self.cfg.grpo.mode == "episode":
            return self.env_cfg.episode_decisions
        return self.cfg.decisions_per_update

    @property
    def env_steps_per_update(self) -> int:
        """Env decisions actually simulated per update (GRPO step mode runs G candidates per decision)."""
        factor = self.cfg.grpo.group_size if self.is_grpo and self.cfg.grpo.mode == "step" else 1
        return self.cfg.num_worlds * self.decisions_per_update * factor

    def update_key(self, update):
        stream = jax.random.fold_in(self.base_key, self.env_cfg.train_stream)
        return jax.random.fold_in(stream, update)

    def aux_warm_up(self, log=print) -> list[dict]:
        """<stage>.aux_warmup_steps supervised steps of the auxiliary loss on freshly reset "move to <object>" scenes of
        the training stream, held out as many validation-stream scenes as one batch, before the first update; with
        <stage>.aux_direction_weight > 0 also on direction scenes (an eighth as many, beside a step's object scenes).
        The optimiser's state is started afresh afterwards. Returns the error curve."""
        from train.algos.aux_warmup import collect_scenes, every_object_a_target, warm_up

        section = self.section
        reset_batch = min(section.aux_warmup_scenes, 256)
        started = time.perf_counter()
        key = jax.random.fold_in(self.base_key, AUX_WARMUP_SALT)

        every_object = section.aux_warmup_targets == "every_object"

        def pools(object_share: float, scenes: int, salt: int, privileged: bool = False):
            """(training-stream scenes, validation-stream scenes) at this instruction mix."""
            env_cfg = self.env_cfg.replace(object_share=object_share)
            count = -(-scenes // reset_batch) * reset_batch
            out = []
            for split, n, k in (("train", count, salt), ("val", reset_batch, salt + 1)):
                reset = jax.jit(BatchedEnv(env_cfg, reset_batch, split, self.base_env_factory).reset)
                keys = jax.random.split(jax.random.fold_in(key, k), n)
                out.append(collect_scenes(reset, keys, reset_batch, privileged and split == "train"))
            return out

        scenes, held_out = pools(1.0, section.aux_warmup_scenes, 0, privileged=every_object)
        targets = every_object_a_target(scenes) if every_object else None
        extra = None
        if section.aux_direction_weight > 0:
            per = WARMUP_OBJECTS_PER_DIRECTION
            directions, held_out_directions = pools(0.0, max(section.aux_warmup_scenes // per, 1), 2)
            held_out = jax.tree.map(lambda a, b: np.concatenate([a, b]), held_out, held_out_directions)
            extra = (directions, max(section.aux_warmup_batch // per, 1))
        count = len(scenes["instruction"]) + (len(extra[0]["instruction"]) if extra else 0)
        held = len(held_out["instruction"])
        rows = f" ({len(targets['scene'])} object targets)" if every_object else ""
        log(f"[aux warm-up] {count} training{rows} + {held} held-out scenes in {time.perf_counter() - started:.0f} s")
        trainable, curve = warm_up(
            self.agent,
            jax.device_get(self.trainable),
            self.frozen,
            scenes,
            held_out,
            section.aux_warmup_steps,
            section.aux_warmup_batch,
            section.aux_warmup_lr,
            self.cfg.seed,
            direction_weight=section.aux_direction_weight,
            direction_axis_m=section.aux_direction_axis_m,
            extra=extra,
            log=log,
            targets=targets,
        )
        self.set_trainable(trainable)
        return curve

    def step(self, update: int):
        """Runs update number `update` (0-based) in place; returns its metrics as floats."""
        # The key is an argument, not a constant of the program: every seed runs the same compiled update.
        self.trainable, self.opt_state, metrics = self._step(
            self.trainable, self.opt_state, self.frozen, self.ref_trainable, self.update_key(update), jnp.int32(update)
        )
        return {k: float(v) for k, v in jax.device_get(metrics).items()}

    def _sgd(self, loss_fn, trainable, opt_state, batch, key):
        return sgd_epochs(
            loss_fn,
            self.optimizer,
            trainable,
            opt_state,
            batch,
            key,
            epochs=self.section.epochs,
            minibatches=self.section.minibatches,
            accum=self.section.grad_accum,
            batch_constraint=sharding.constrain_batch(self.mesh),
        )

    def ppo_rollout(self, params, init_key, sample_key, reset_key):
        """The PPO step's rollout, sharded over worlds: fresh resets, then the update's decisions.
        Returns (Transition (T, N), last_value (N,))."""
        env, agent = self.env, self.agent
        n, t = self.cfg.num_worlds, self.decisions_per_update

        def local(params, init_keys, sample_keys, reset_keys):
            _, transitions, last_value = rollout(
                env, agent, params, env.reset(init_keys), sample_keys, reset_keys, self.cfg.ppo.bootstrap_truncation
            )
            return transitions, last_value

        sharded = sharding.shard_worlds(
            local, self.mesh, in_specs=(P(), P(AXIS), P(None, AXIS), P(None, AXIS)), out_specs=(P(None, AXIS), P(AXIS))
        )
        return sharded(params, jax.random.split(init_key, n), world_keys(sample_key, t, n), world_keys(reset_key, t, n))

    def _ppo_step(self, trainable, opt_state, frozen, ref_trainable, key, update):
        del ref_trainable, update
        cfg, agent = self.cfg, self.agent
        init_key, sample_key, reset_key, sgd_key = jax.random.split(key, 4)
        transitions, last_value = self.ppo_rollout((trainable, frozen), init_key, sample_key, reset_key)
        batch = ppo_lib.ppo_batch(transitions, last_value, cfg.ppo)
        loss_fn = ppo_lib.make_ppo_loss(agent, frozen, cfg.ppo)
        trainable, opt_state, metrics = self._sgd(loss_fn, trainable, opt_state, batch, sgd_key)
        metrics.update(episode_stats(transitions))
        metrics["value_mean"] = jnp.mean(transitions.value)
        metrics["log_std_mean"] = jnp.mean(flat_params(trainable)["log_std"])
        return trainable, opt_state, metrics

    def _grpo_step(self, trainable, opt_state, frozen, ref_trainable, key, update):
        cfg, env, agent, g = self.cfg, self.env, self.agent, self.cfg.grpo.group_size
        n, t = cfg.num_worlds, self.decisions_per_update
        keys = jax.random.split(key, 5)
        if cfg.grpo.mode == "step":

            def local(params, init_keys, cand_keys, choice_keys, reset_keys):
                _, batch = grpo_lib.step_group_rollout(
                    env, agent, params, env.reset(init_keys), cand_keys, choice_keys, reset_keys, cfg.grpo
                )
                return batch

            cand_keys = jax.vmap(lambda k: k.reshape(n, g, 2))(world_keys(keys[1], t, n * g))
            sharded = sharding.shard_worlds(
                local,
                self.mesh,
                in_specs=(P(), P(AXIS), P(None, AXIS), P(None, AXIS), P(None, AXIS)),
                out_specs=P(None, AXIS),
            )
            rollout_batch = sharded(
                (trainable, frozen),
                jax.random.split(keys[0], n),
                cand_keys,
                world_keys(keys[2], t, n),
                world_keys(keys[3], t, n),
            )
        else:
            groups = n // g
            num_instr = len(env.instructions)
            instructions = (update * groups + jnp.arange(groups)) % num_instr  # uniform cycle over instructions

            def local(params, group_keys, group_instr, sample_keys):
                _, batch, _ = grpo_lib.episode_group_rollout(
                    env, agent, params, group_keys, group_instr, sample_keys, cfg.grpo
                )
                return batch

            sharded = sharding.shard_worlds(
                local, self.mesh, in_specs=(P(), P(AXIS), P(AXIS), P(None, AXIS)), out_specs=P(None, AXIS)
            )
            rollout_batch = sharded(
                (trainable, frozen),
                jax.random.split(keys[0], groups),
                instructions.astype(jnp.int32),
                world_keys(keys[1], t, n),
            )
        batch = grpo_lib.grpo_batch(rollout_batch)
        loss_fn = grpo_lib.make_grpo_loss(agent, frozen, ref_trainable, cfg.grpo)
        trainable, opt_state, metrics = self._sgd(loss_fn, trainable, opt_state, batch, keys[4])
        metrics.update(episode_stats(rollout_batch))
        return trainable, opt_state, metrics
