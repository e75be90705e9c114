"""Trainer configuration: YAML files in train/configs/ plus dotted command-line overrides.

API:
    load_config(name_or_path, overrides=()) -> TrainConfig   (validated, and check_training)
    check_training(cfg) -> cfg     refuses settings training would ignore or that would measure nothing
    apply_overrides(tree, ["ppo.lr=3e-4", "num_worlds=64"]) -> dict
    TrainConfig.from_dict(d), .to_dict()   d's env section becomes TrainConfig.env, an mjx_cdpr EnvConfig
    saved_config_tree(tree) -> dict   a run's config.json written by an older version, in today's key names
    is_config_tree(tree) -> bool   a mapping of this trainer's keys and kinds (a run's config.json)
    is_complete_config(tree) -> bool   a whole config.json of this trainer (every key every version wrote)
    RENAMED                        old dotted key -> its name now; a YAML file or override that uses an old
                                   name is refused in one line naming the new one
Every bad value raises ConfigError naming the dotted key and what is allowed. out_dir's ~ is expanded.
"""

from __future__ import annotations

import dataclasses
import math
import os
import pathlib
import re
from typing import Any

import yaml

from mjx_cdpr.config import EnvConfig
from mjx_cdpr.rewards import RewardConfig

CONFIG_DIR = pathlib.Path(__file__).parents[1] / "configs"  # train/configs/
STAGES = ("ppo", "grpo")
CRITICS = ("features", "privileged")
WARMUP_TARGETS = ("instructed", "every_object")
GRPO_MODES = ("step", "episode")
CONTINUE_WITH = ("sample", "best")
# Keys older versions read under another name (a run folder's config.json may still hold them): old -> new.
# One name per concept: camera_size is a camera's resolution (the env's, and the one the policy accepts),
# tower_size the resolution the policy's vision towers run at.
RENAMED = {
    "env.num_worlds": "num_worlds",
    "env.image_size": "env.camera_size",
    "policy.overrides.input_size": "policy.overrides.camera_size",
    "policy.overrides.image_size": "policy.overrides.tower_size",
    **{f"env.{f.name}": f"env.reward.{f.name}" for f in dataclasses.fields(RewardConfig)},
}


class ConfigError(ValueError):
    pass


def _check(ok: bool, key: str, value: Any, allowed: str):
    if not ok:
        raise ConfigError(f"config {key}={value!r} is invalid: must be {allowed}")


def _positive_int(key, value):
    _check(isinstance(value, int) and not isinstance(value, bool) and value >= 1, key, value, "an int >= 1")


def _non_negative_int(key, value):
    _check(isinstance(value, int) and not isinstance(value, bool) and value >= 0, key, value, "an int >= 0")


# JAX's PRNG keys take a seed of 32 bits: a larger one would be cut to its low bits (2**40 gives seed 0's run).
SEED_LIMIT = 2**32


def _seed(key, value):
    ok = isinstance(value, int) and not isinstance(value, bool) and 0 <= value < SEED_LIMIT
    _check(ok, key, value, f"an int in [0, 2**32) (a {SEED_LIMIT.bit_length() - 1}-bit PRNG seed)")


def _number(key, value, lo=-math.inf, hi=math.inf, lo_open=False):
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (value > lo if lo_open else value >= lo) and value <= hi
    _check(ok, key, value, f"a finite number in {'(' if lo_open else '['}{lo}, {hi}]")


@dataclasses.dataclass(frozen=True)
class PolicySection:
    name: str = "tiny"
    seed: int = 0
    max_prompt_len: int = 32
    overrides: dict = dataclasses.field(default_factory=dict)
    # Local folders only (nothing is downloaded). pretrained: an openvla-7b / OpenVLA-OFT snapshot
    # (config.json, safetensors shards, tokenizer, optional OFT side files); its tokenizer is used.
    # tokenizer: a tokenizer folder for a randomly initialised model (default: the built-in word
    # tokenizer of tiny/small; openvla-7b needs one of the two, or random_weights).
    pretrained: str = ""
    tokenizer: str = ""
    # True: no snapshot on purpose, for measurement only (speed, memory; e.g. openvla-7b without its
    # weights): a fast random init (policies.init.random_init) and, unless policy.tokenizer names a
    # folder, the built-in word-level tokenizer; the log says so. What such a run learns means nothing.
    random_weights: bool = False


@dataclasses.dataclass(frozen=True)
class AuxSettings:
    """The auxiliary target loss and its perception warm-up: the same settings in either stage's section."""

    # > 0: an auxiliary head learns the target's offset from the tool (in units of AUX_SCALE) from the policy's
    # own features; this weight scales its squared error (training only).
    aux_coef: float = 0.0
    # its weight on the directions' samples (their goal points), against 1 on "move to <object>" ones; 0: objects only
    aux_direction_weight: float = 0.0
    # > 0: a direction sample's label is its axis times this many metres, the same at every step (what the
    # instruction says), not its goal point's offset, which depends on the start the policy never sees
    # (train.algos.ppo.aux_labels); no effect while aux_direction_weight is 0
    aux_direction_axis_m: float = 0.0
    # > 0 (with aux_coef > 0 and rendering): before the first update of a fresh run, this many supervised steps of
    # the auxiliary loss alone on aux_warmup_scenes freshly reset training scenes (no physics; "move to <object>"
    # only unless aux_direction_weight > 0),
    # aux_warmup_batch scenes a step at aux_warmup_lr (train.algos.aux_warmup); its wall time counts in max_minutes
    aux_warmup_steps: int = 0
    aux_warmup_scenes: int = 8192
    aux_warmup_batch: int = 128
    aux_warmup_lr: float = 1e-3
    # what an object scene of the warm-up teaches: "instructed", its own instruction's object; "every_object", each
    # object present in it, drawn anew each time (train.algos.aux_warmup.every_object_a_target)
    aux_warmup_targets: str = "instructed"


@dataclasses.dataclass(frozen=True)
class PPOSection(AuxSettings):
    lr: float = 3e-4  # LoRA / action head / log-std
    value_lr: float = 1e-3  # value head
    gamma: float = 0.99
    lam: float = 0.95
    clip: float = 0.2
    value_clip: float = 0.2
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    max_grad_norm: float = 1.0
    epochs: int = 4
    minibatches: int = 4
    grad_accum: int = 1
    normalize_advantages: bool = True
    # False: a time-limit truncation ends the return like a termination. For policies that do not see
    # the episode's start or clock, a truncated state looks like a fresh one, and bootstrapping from it
    # drives V towards R / (1 - gamma^T) (measured: value mean 0 -> 7.7 in 45 CPU updates). True also
    # renders each truncated world's final view and runs the policy on it once more per decision.
    bootstrap_truncation: bool = False
    # "privileged": an asymmetric critic, the value head also reads simulator state (obs["critic"]: the target's
    # offset and the tool's position) in training; the actor never does. "features": the policy's features only.
    critic: str = "features"


@dataclasses.dataclass(frozen=True)
class GRPOSection(AuxSettings):
    mode: str = "step"  # "step": candidates per decision (paper); "episode": whole-episode groups
    group_size: int = 2
    lr: float = 1e-4
    clip: float = 0.2
    ent_coef: float = 0.01
    kl_coef: float = 0.0  # k3 KL to the frozen starting policy; 0 = off (paper)
    adv_clip: float = 6.0
    max_grad_norm: float = 1.0
    epochs: int = 4
    minibatches: int = 4
    grad_accum: int = 1
    continue_with: str = "sample"  # step mode: which candidate continues the episode


@dataclasses.dataclass(frozen=True)
class CheckpointSection:
    every: int = 1  # updates between checkpoints
    keep: int = 3  # last k kept, plus the best by eval success


@dataclasses.dataclass(frozen=True)
class EvalSection:
    every: int = 0  # updates between validations (0: none; the last update is validated when > 0)
    episodes_per_instruction: int = 8  # validation episodes per direction
    episodes_per_object: int = 4  # validation episodes per move-to-<object> (runs that train on objects)
    test_directions: int = 100  # the final table on test scenes: the paper's protocol
    test_per_object: int = 50
    batch_size: int = 800  # worlds per validator batch
    seed: int = 12345
    baselines: bool = True  # the final table also runs the stay-put and random policies on its test scenes


@dataclasses.dataclass(frozen=True)
class MeshSection:
    devices: int = 0  # 0: all local devices
    fsdp: bool = False  # shard the frozen base params over the mesh


@dataclasses.dataclass(frozen=True)
class LogSection:
    tensorboard: bool = True
    # tqdm bars where stderr is a terminal (train.run.loop.progress_bars); a log file gets one line per update, with
    # the time left, either way
    progress: bool = True


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    stage: str = "ppo"
    seed: int = 0
    num_updates: int = 10
    max_minutes: float = 0.0  # > 0: stop after the update that passes this wall time (then validate and test)
    num_worlds: int = 16  # parallel worlds over all devices (a multiple of the device count)
    decisions_per_update: int = 16  # rollout length per world (PPO; GRPO episode mode uses episode length)
    out_dir: str = "runs/default"
    env: EnvConfig = EnvConfig(impl="jax", render=False)  # a YAML env section: the fields it sets over these
    policy: PolicySection = PolicySection()
    ppo: PPOSection = PPOSection()
    grpo: GRPOSection = GRPOSection()
    checkpoint: CheckpointSection = CheckpointSection()
    eval: EvalSection = EvalSection()
    mesh: MeshSection = MeshSection()
    log: LogSection = LogSection()

    def __post_init__(self):
        if isinstance(self.out_dir, str):  # once, so the checks and every writer see the same folder
            object.__setattr__(self, "out_dir", os.path.expanduser(self.out_dir))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @property
    def stage_section(self):
        """The section of the stage this run trains: ppo or grpo."""
        return self.grpo if self.stage == "grpo" else self.ppo

    @classmethod
    def from_dict(cls, tree: dict) -> TrainConfig:
        return _build(cls(), tree, "").validate()

    def replace(self, **changes) -> TrainConfig:
        return dataclasses.replace(self, **changes).validate()

    def validate(self) -> TrainConfig:
        _check(self.stage in STAGES, "stage", self.stage, f"one of {STAGES}")
        _seed("seed", self.seed)
        _positive_int("num_updates", self.num_updates)
        _number("max_minutes", self.max_minutes, 0)
        _positive_int("num_worlds", self.num_worlds)
        _positive_int("decisions_per_update", self.decisions_per_update)
        _check(isinstance(self.out_dir, str) and self.out_dir, "out_dir", self.out_dir, "a non-empty path")
        _check(isinstance(self.env, EnvConfig), "env", self.env, "an EnvConfig (a mapping of its fields in YAML)")
        _check(isinstance(self.policy.name, str), "policy.name", self.policy.name, "a policy config name")
        _seed("policy.seed", self.policy.seed)
        _positive_int("policy.max_prompt_len", self.policy.max_prompt_len)
        _check(isinstance(self.policy.overrides, dict), "policy.overrides", self.policy.overrides, "a mapping")
        for key in ("pretrained", "tokenizer"):
            folder = getattr(self.policy, key)
            _check(
                isinstance(folder, str) and (not folder or os.path.isdir(folder)),
                f"policy.{key}",
                folder,
                "an existing local folder (or empty)",
            )
        _check(
            not (self.policy.pretrained and self.policy.tokenizer),
            "policy.tokenizer",
            self.policy.tokenizer,
            "empty when policy.pretrained is given (the snapshot's tokenizer is used)",
        )
        _check(
            isinstance(self.policy.random_weights, bool), "policy.random_weights", self.policy.random_weights, "a bool"
        )
        _check(
            not (self.policy.pretrained and self.policy.random_weights),
            "policy.random_weights",
            self.policy.random_weights,
            "false when policy.pretrained is given (a snapshot's weights are not random)",
        )
        for section, name in ((self.ppo, "ppo"), (self.grpo, "grpo")):
            _number(f"{name}.lr", section.lr, 0, 1, lo_open=True)
            _number(f"{name}.clip", section.clip, 0, 1, lo_open=True)
            _number(f"{name}.ent_coef", section.ent_coef, 0)
            _number(f"{name}.max_grad_norm", section.max_grad_norm, 0, lo_open=True)
            _positive_int(f"{name}.epochs", section.epochs)
            _positive_int(f"{name}.minibatches", section.minibatches)
            _positive_int(f"{name}.grad_accum", section.grad_accum)
            _number(f"{name}.aux_coef", section.aux_coef, 0)
            _number(f"{name}.aux_direction_weight", section.aux_direction_weight, 0)
            _number(f"{name}.aux_direction_axis_m", section.aux_direction_axis_m, 0)
        _number("ppo.value_lr", self.ppo.value_lr, 0, 1, lo_open=True)
        _number("ppo.gamma", self.ppo.gamma, 0, 1)
        _number("ppo.lam", self.ppo.lam, 0, 1)
        _number("ppo.value_clip", self.ppo.value_clip, 0, lo_open=True)
        _number("ppo.vf_coef", self.ppo.vf_coef, 0)
        _check(self.ppo.critic in CRITICS, "ppo.critic", self.ppo.critic, f"one of {CRITICS}")
        for section, name in ((self.ppo, "ppo"), (self.grpo, "grpo")):
            _non_negative_int(f"{name}.aux_warmup_steps", section.aux_warmup_steps)
            _positive_int(f"{name}.aux_warmup_scenes", section.aux_warmup_scenes)
            _positive_int(f"{name}.aux_warmup_batch", section.aux_warmup_batch)
            _number(f"{name}.aux_warmup_lr", section.aux_warmup_lr, 0, 1, lo_open=True)
            _check(
                section.aux_warmup_targets in WARMUP_TARGETS,
                f"{name}.aux_warmup_targets",
                section.aux_warmup_targets,
                f"one of {WARMUP_TARGETS}",
            )
        section, name = self.stage_section, self.stage
        if section.aux_warmup_steps:
            _check(
                section.aux_coef > 0,
                f"{name}.aux_warmup_steps",
                section.aux_warmup_steps,
                f"0 unless {name}.aux_coef > 0 (the warm-up trains the auxiliary head)",
            )
            _check(
                self.env.render and self.env.instructions == "all",
                f"{name}.aux_warmup_steps",
                section.aux_warmup_steps,
                "0 unless env.render is true and env.instructions is 'all' (it finds the objects in pixels)",
            )
        _check(self.grpo.mode in GRPO_MODES, "grpo.mode", self.grpo.mode, f"one of {GRPO_MODES}")
        _check(
            isinstance(self.grpo.group_size, int) and self.grpo.group_size >= 2,
            "grpo.group_size",
            self.grpo.group_size,
            "an int >= 2 (a group needs members to compare)",
        )
        _number("grpo.kl_coef", self.grpo.kl_coef, 0)
        _number("grpo.adv_clip", self.grpo.adv_clip, 0, lo_open=True)
        _check(
            self.grpo.continue_with in CONTINUE_WITH,
            "grpo.continue_with",
            self.grpo.continue_with,
            f"one of {CONTINUE_WITH}",
        )
        _positive_int("checkpoint.every", self.checkpoint.every)
        _positive_int("checkpoint.keep", self.checkpoint.keep)
        _non_negative_int("eval.every", self.eval.every)
        _positive_int("eval.episodes_per_instruction", self.eval.episodes_per_instruction)
        _non_negative_int("eval.episodes_per_object", self.eval.episodes_per_object)
        _non_negative_int("eval.test_directions", self.eval.test_directions)
        _non_negative_int("eval.test_per_object", self.eval.test_per_object)
        _check(
            self.eval.test_directions + self.eval.test_per_object > 0,
            "eval.test_directions",
            self.eval.test_directions,
            "> 0 or eval.test_per_object > 0 (the final table needs episodes)",
        )
        _positive_int("eval.batch_size", self.eval.batch_size)
        _seed("eval.seed", self.eval.seed)
        _non_negative_int("mesh.devices", self.mesh.devices)
        self._check_batch_divisibility()
        return self

    def _check_batch_divisibility(self):
        n = self.num_worlds
        if self.stage == "ppo":
            section, samples, what = self.ppo, n * self.decisions_per_update, "num_worlds * decisions_per_update"
        else:
            section = self.grpo
            if self.grpo.mode == "episode":
                _check(
                    n % self.grpo.group_size == 0,
                    "num_worlds",
                    n,
                    f"a multiple of grpo.group_size={self.grpo.group_size} (episode groups)",
                )
                samples = n * self.env.episode_decisions
                what = "num_worlds * env.episode_decisions"
            else:
                samples = n * self.decisions_per_update
                what = "num_worlds * decisions_per_update"
        chunk = section.minibatches * section.grad_accum
        _check(
            samples % chunk == 0,
            f"{self.stage}.minibatches",
            section.minibatches,
            f"such that minibatches * grad_accum ({chunk}) divides {what} ({samples})",
        )


# Sections that check their own values (range and kind, naming the field): given as they are, not coerced.
_SELF_CHECKING = (EnvConfig, RewardConfig)


def _build(defaults, tree: Any, prefix: str):
    """A copy of the dataclass `defaults` with the fields `tree` gives (nested sections likewise), each checked."""
    if not isinstance(tree, dict):
        raise ConfigError(f"config {prefix.rstrip('.') or '<root>'}={tree!r} is invalid: must be a mapping")
    fields = {f.name: f for f in dataclasses.fields(defaults)}
    _refuse_old_names(tree, prefix, known=fields)
    unknown = sorted(set(tree) - set(fields))
    if unknown:
        raise ConfigError(
            f"unknown config key(s) {[prefix + k for k in unknown]}; known: {[prefix + k for k in fields]}"
        )
    kwargs = {}
    self_checking = isinstance(defaults, _SELF_CHECKING)
    for name, value in tree.items():
        default = getattr(defaults, name)
        key = prefix + name
        if dataclasses.is_dataclass(default):
            kwargs[name] = _build(default, value, key + ".")
        elif isinstance(default, dict):
            _check(isinstance(value, dict), key, value, "a mapping")
            _refuse_old_names(value, key + ".")
            kwargs[name] = dict(value)
        elif self_checking:  # JSON and YAML give a pair as a list
            kwargs[name] = tuple(value) if isinstance(default, tuple) and isinstance(value, list) else value
        else:
            kwargs[name] = _coerce(key, value, default)
    if not self_checking:
        return dataclasses.replace(defaults, **kwargs)
    try:
        return dataclasses.replace(defaults, **kwargs)
    except (TypeError, ValueError) as err:  # "EnvConfig.<field>=<value> is invalid: must be ..."
        owner, text = type(defaults).__name__ + ".", str(err)
        where = prefix + text.removeprefix(owner) if text.startswith(owner) else f"{prefix.rstrip('.')}: {text}"
        raise ConfigError(f"config {where}") from None


def _refuse_old_names(tree: dict, prefix: str, known=()):
    """A key of `tree` that is an old name (RENAMED) is refused in one line naming the new one."""
    for name, value in tree.items():
        if name not in known and prefix + name in RENAMED:
            new = RENAMED[prefix + name]
            raise ConfigError(f"config {prefix}{name} was renamed {new}: set {new}={value!r} instead")


def saved_config_tree(tree: Any) -> Any:
    """A run folder's config.json as an older version wrote it, in today's key names: each RENAMED key it holds
    moves to its new place (the value as it is), so that old runs resume, evaluate and export. What else it
    holds is left to from_dict to judge."""
    import copy

    if not isinstance(tree, dict):
        return tree
    tree = copy.deepcopy(tree)
    for old, new in RENAMED.items():
        *path, name = old.split(".")
        node = tree
        for part in path:
            node = node.get(part) if isinstance(node, dict) else None
        if not isinstance(node, dict) or name not in node:
            continue
        value = node.pop(name)
        *path, name = new.split(".")
        node = tree
        for part in path:
            node = node.setdefault(part, {}) if isinstance(node, dict) else None
        if isinstance(node, dict):
            node.setdefault(name, value)
    for key, value in BEFORE_IT_EXISTED.items():  # a setting added later: the saved run had the old behaviour
        section, name = key.split(".")
        if isinstance(tree.get(section), dict):
            tree[section].setdefault(name, value)
    return tree


# Settings whose default changed when they were added, with the value a config.json that lacks them was run with:
# runs saved before the YCB scans trained on the lathe proxies.
BEFORE_IT_EXISTED = {"env.objects": "proxies"}


def is_config_tree(tree: Any) -> bool:
    """Whether `tree` (e.g. a run's config.json, of this version or an older one: saved_config_tree) has this
    trainer's layout: a mapping with a stage, of known keys and values of the right kinds (their ranges unchecked,
    but for the env section's: an EnvConfig checks its own)."""
    try:
        _build(TrainConfig(), saved_config_tree(tree), "")
    except ConfigError:
        return False
    return "stage" in tree


# The top-level keys of every config.json this trainer has written (later versions added num_worlds, max_minutes).
WRITTEN_KEYS = (
    "stage",
    "seed",
    "num_updates",
    "decisions_per_update",
    "out_dir",
    "env",
    "policy",
    "ppo",
    "grpo",
    "checkpoint",
    "eval",
    "mesh",
    "log",
)


def is_complete_config(tree: Any) -> bool:
    """Whether `tree` is a whole config.json of this trainer (of any version): is_config_tree, a known stage and
    every one of WRITTEN_KEYS. A few valid keys (e.g. {"stage": "ppo", "seed": 42}) are not a run's config."""
    return is_config_tree(tree) and tree["stage"] in STAGES and all(key in tree for key in WRITTEN_KEYS)


def _coerce(key: str, value: Any, default: Any):
    if isinstance(default, bool):
        _check(isinstance(value, bool), key, value, "true or false")
    elif isinstance(default, int):
        _check(isinstance(value, int) and not isinstance(value, bool), key, value, "an integer")
    elif isinstance(default, float):
        if isinstance(value, str):  # YAML 1.1 reads "3e-4" (no dot) as a string
            try:
                value = float(value)
            except ValueError:
                pass
        _check(isinstance(value, (int, float)) and not isinstance(value, bool), key, value, "a number")
        value = float(value)
    elif isinstance(default, str):
        _check(isinstance(value, str), key, value, "a string")
    return value


def apply_overrides(tree: dict, overrides) -> dict:
    """Apply "a.b.c=value" strings (value parsed as YAML) to a nested dict copy."""
    import copy

    tree = copy.deepcopy(tree)
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r} is not of the form dotted.key=value")
        key, raw = item.split("=", 1)
        parts = key.strip().split(".")
        if not all(parts):
            raise ConfigError(f"override key {key!r} is malformed")
        try:
            value = _yaml(raw)
        except yaml.YAMLError as err:
            raise ConfigError(f"override {item!r}: value is not valid YAML ({_yaml_problem(err)})") from None
        node = tree
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override {item!r}: {part!r} is not a section")
        node[parts[-1]] = value
    return tree


def resolve_config_path(name_or_path: str, folder: pathlib.Path | None = None) -> pathlib.Path:
    """A config name (train/configs/<name>.yaml) or a .yaml path; `folder`: what a relative path is read against
    (a `base:` against its file's folder), else the working directory."""
    path = pathlib.Path(name_or_path).expanduser()
    if folder is not None and not path.is_absolute():
        path = folder / path
    if path.suffix in (".yaml", ".yml"):
        if path.is_file():
            return path
        raise ConfigError(f"config {name_or_path!r} not found: no file {path}")
    candidate = CONFIG_DIR / f"{name_or_path}.yaml"
    if candidate.exists():
        return candidate
    known = sorted(p.stem for p in CONFIG_DIR.glob("*.yaml"))
    raise ConfigError(f"config {name_or_path!r} not found: give a .yaml path or one of {known}")


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader with two of YAML 1.2's rules: a number in exponent form without a dot (1e2, 3e-4) is a
    float, not a string; a key given twice in one mapping is an error, not the last one silently."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            self.flatten_mapping(node)
            seen = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=deep)
                if not isinstance(key, (str, int, float, bool)):
                    continue  # an unhashable key is SafeLoader's to refuse
                if key in seen:
                    raise yaml.constructor.ConstructorError(
                        problem=f"key {key!r} is given twice", problem_mark=key_node.start_mark
                    )
                seen.add(key)
        return super().construct_mapping(node, deep=deep)


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def _yaml(text: str):
    return yaml.load(text, Loader=_Loader)  # a SafeLoader: plain data only


def _yaml_problem(err: yaml.YAMLError) -> str:
    """What the YAML parser found wrong, and where, on one line."""
    mark = getattr(err, "problem_mark", None)
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    return f"{getattr(err, 'problem', None) or ' '.join(str(err).split())}{where}"


def read_yaml(path: pathlib.Path, _inheriting=()) -> dict:
    """Read a config YAML; a top-level `base: <name or .yaml path>` key inherits from another config (a relative
    path is read against this file's folder)."""
    try:
        tree = _yaml(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise ConfigError(f"config file {path} is not valid YAML: {_yaml_problem(err)}") from None
    except OSError as err:
        raise ConfigError(f"config file {path} cannot be read: {err.strerror or err}") from None
    except UnicodeDecodeError as err:
        raise ConfigError(f"config file {path} is not UTF-8 text (byte {err.start}): save it as UTF-8") from None
    if not isinstance(tree, dict):
        raise ConfigError(f"config file {path} must hold a mapping")
    base = tree.pop("base", None)
    if base is not None:
        _check(isinstance(base, str) and bool(base), f"file {path}: base", base, "a config name or a .yaml path")
        chain = (*_inheriting, path.resolve())
        try:
            base_path = resolve_config_path(base, path.parent)
        except ConfigError as err:
            raise ConfigError(f"config file {path}: base: {err}") from None
        if base_path.resolve() in chain:
            cycle = " -> ".join(str(p) for p in (*chain, base_path.resolve()))
            raise ConfigError(f"config file {path}: base={base!r} makes it inherit from itself ({cycle})")
        tree = _merge(read_yaml(base_path, chain), tree)
    return tree


def _merge(base: dict, top: dict) -> dict:
    out = dict(base)
    for key, value in top.items():
        out[key] = _merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def load_config(name_or_path: str, overrides=()) -> TrainConfig:
    tree = read_yaml(resolve_config_path(name_or_path))
    return check_training(TrainConfig.from_dict(apply_overrides(tree, overrides)))


# The warm-up holds every scene's camera images (uint8) in host memory: <stage>.aux_warmup_scenes is bounded by this.
AUX_WARMUP_MAX_BYTES = 16 * 2**30


def check_training(cfg: TrainConfig) -> TrainConfig:
    """Refuses (ConfigError naming the key) settings that training would ignore or that would measure nothing: an
    auxiliary loss without samples, its direction weight without it, PPO's warm-up in a GRPO stage, a warm-up
    pool larger than AUX_WARMUP_MAX_BYTES of images. Checked for the settings a run is started or resumed with
    (load_config, fit), not for a finished run's config.json (evaluation and export read it as it is)."""
    from mjx_cdpr.config import CAMERAS

    stage, section = cfg.stage, cfg.stage_section
    if stage == "grpo":
        _check(
            cfg.ppo.aux_warmup_steps == 0,
            "ppo.aux_warmup_steps",
            cfg.ppo.aux_warmup_steps,
            "0 in a grpo stage (a GRPO stage's warm-up is grpo.aux_warmup_steps)",
        )
    _check(
        section.aux_direction_weight == 0 or section.aux_coef > 0,
        f"{stage}.aux_direction_weight",
        section.aux_direction_weight,
        f"0 unless {stage}.aux_coef > 0 (it weighs the auxiliary loss's direction samples)",
    )
    objects = cfg.env.instructions == "all" and cfg.env.object_share != 0
    _check(
        section.aux_coef == 0 or objects or section.aux_direction_weight > 0,
        f"{stage}.aux_coef",
        section.aux_coef,
        "0 unless the training scenes hold \"move to <object>\" episodes (env.instructions='all', env.object_share "
        f"!= 0) or {stage}.aux_direction_weight > 0: the auxiliary loss would have no samples",
    )
    if section.aux_warmup_steps:
        size = cfg.env.camera_size
        scene = len(CAMERAS) * size * size * 3
        _check(
            section.aux_warmup_scenes <= AUX_WARMUP_MAX_BYTES // scene,
            f"{stage}.aux_warmup_scenes",
            section.aux_warmup_scenes,
            f"at most {AUX_WARMUP_MAX_BYTES // scene} at env.camera_size={size} (the warm-up holds every scene's "
            f"images in host memory, {scene} bytes a scene: {AUX_WARMUP_MAX_BYTES // 2**30} GiB at most)",
        )
    return cfg
