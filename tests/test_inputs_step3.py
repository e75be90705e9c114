"""Issue 29 ("nothing lost, step three"): the last folder taken for a run, settings read wrongly or not at all, the
errors that did not name the key, what a refusal left behind. A bad input gives one line naming the key, flag or
file, a non-zero exit and nothing changed in the user's folders; where the model is not needed, the refusal comes
before it is built (the Trainer is replaced by one that fails the test if it is reached)."""

import dataclasses
import pathlib

import pytest

from policies import configs as policy_configs
from train.cli.train import main as train_main
from train.run.config import load_config

# Fast to refuse: the pure-JAX physics and eight worlds.
SMALL = ["env.impl=jax", "num_worlds=8", "decisions_per_update=4", "ppo.minibatches=2"]


def _tree(folder: pathlib.Path) -> dict:
    """Every path under `folder` (folders too) with the bytes of the files."""
    return {str(p.relative_to(folder)): p.read_bytes() if p.is_file() else None for p in sorted(folder.rglob("*"))}


@pytest.fixture
def no_model(monkeypatch):
    """Building the run's Trainer (env and model) fails the test: the refusal must come before it."""
    import train.run.trainer

    def built(*args, **kwargs):
        raise AssertionError("the settings were taken: the env and the model were being built")

    monkeypatch.setattr(train.run.trainer, "Trainer", built)


def _refused(main, argv, tmp_path, *needles) -> str:
    """main(argv) exits with one line holding every needle and leaves tmp_path as it was."""
    before = _tree(tmp_path)
    with pytest.raises(SystemExit) as stop:
        main(argv)
    message = stop.value.code
    assert isinstance(message, str), f"exit status {message!r}: expected 1, with the error as its message"
    assert "\n" not in message.strip() and "error: " in message, message
    for needle in needles:
        assert needle in message, (needle, message)
    assert _tree(tmp_path) == before
    return message


# ------------------------------------------------------------------------------- 2. settings read wrongly


def _bool_fields():
    owners = {"PolicyConfig": policy_configs.PolicyConfig, "dino": policy_configs.ViTConfig}
    return [(owner, f.name) for owner, kind in owners.items() for f in dataclasses.fields(kind) if f.type == "bool"]


@pytest.mark.parametrize("owner,field", _bool_fields())
@pytest.mark.parametrize("value", ["nope", 1, "false"])
def test_every_policy_bool_field_refuses_a_string_or_a_number(owner, field, value):
    tiny = policy_configs.get_config("tiny")
    changes = {field: value} if owner == "PolicyConfig" else {"dino": dataclasses.replace(tiny.dino, **{field: value})}
    with pytest.raises(ValueError, match=rf"^{owner}.{field}={value!r} is invalid: must be true or false$"):
        dataclasses.replace(tiny, **changes)


SETTINGS = {  # case -> (config, overrides, needles of the one line)
    "use_film a word": ("cpu", ["policy.overrides.use_film=nope"], ["policy.overrides.use_film='nope'", "true or"]),
    "use_film a number": ("cpu", ["policy.overrides.use_film=1"], ["policy.overrides.use_film=1 ", "true or false"]),
    "use_film the string false": (
        "cpu",
        ['policy.overrides.use_film="false"'],
        ["policy.overrides.use_film='false' is invalid: must be true or false"],
    ),
    "chunk override disagreeing with env.chunk": (
        "cpu",
        ["policy.overrides.chunk=4"],
        ["policy.overrides.chunk=4 is invalid: must be 8 or left out (env.chunk sets it)"],
    ),
    "proprio_dim override disagreeing with the env": (
        "cpu",
        ["policy.overrides.proprio_dim=3"],
        ["policy.overrides.proprio_dim=3 is invalid: must be 5 or left out", "0: no proprio token"],
    ),
    "aux_coef without move-to-object episodes": (
        "cpu",
        ["ppo.aux_coef=0.25"],
        ["ppo.aux_coef=0.25 is invalid", "move to <object>", "the auxiliary loss would have no samples"],
    ),
    "aux_direction_weight without aux_coef": (
        "cpu",
        ["ppo.aux_direction_weight=0.1"],
        ["ppo.aux_direction_weight=0.1 is invalid: must be 0 unless ppo.aux_coef > 0"],
    ),
    "aux_dim without aux_coef": (
        "cpu",
        ["policy.overrides.aux_dim=3"],
        ["policy.overrides.aux_dim=3 is invalid", "unless ppo.aux_coef > 0"],
    ),
    "aux_to_action reading an untrained head": (
        "cpu",
        ["policy.overrides.aux_dim=3", "policy.overrides.aux_to_action=true"],
        ["policy.overrides.aux_to_action=True is invalid: must be false unless ppo.aux_coef > 0", "never trained"],
    ),
    "aux_warmup_steps in a grpo stage": (
        "cpu_pixels_objects",
        ["stage=grpo"],
        ["ppo.aux_warmup_steps=3000 is invalid", "the warm-up runs only in a PPO stage"],
    ),
    "aux_warmup_scenes beyond the memory bound": (
        "cpu_pixels_objects",
        ["ppo.aux_warmup_scenes=100000000"],
        ["ppo.aux_warmup_scenes=100000000 is invalid: must be at most", "env.camera_size=32", "host memory"],
    ),
    # 3. one line naming the key
    "log_std_init a word": ("cpu", ["policy.overrides.log_std_init=abc"], ["policy.overrides.log_std_init='abc'"]),
    "lora_alpha a word": ("cpu", ["policy.overrides.lora_alpha=abc"], ["policy.overrides.lora_alpha='abc'", "number"]),
    "log_std_init nan": (
        "cpu",
        ["policy.overrides.log_std_init=.nan"],
        ["policy.overrides.log_std_init=nan", "finite"],
    ),
    "aux_to_action without an auxiliary loss": (
        "cpu_pixels_objects",
        ["ppo.aux_coef=0", "ppo.aux_warmup_steps=0", "ppo.aux_direction_weight=0"],
        ["policy.overrides.aux_to_action=True is invalid", "ppo.aux_coef > 0"],
    ),
    "camera_size not a multiple of the patch": (
        "cpu_pixels",
        ["env.camera_size=12"],
        ["env.camera_size=12 is invalid: must be a multiple of the policy's patch_size 8"],
    ),
    "views a list": ("cpu", ["env.views=[workspace]"], ["env.views=['workspace'] is invalid: must be one of"]),
    "pad_id outside the token table": (
        "cpu",
        ["policy.overrides.pad_id=999999"],
        ["policy.overrides.pad_id=999999 is invalid: must be an int in [0, llm.vocab_size=64)"],
    ),
    "pad_id not the tokenizer's": ("cpu", ["policy.overrides.pad_id=5"], ["policy.overrides.pad_id=5 is invalid"]),
    "vocab_size not the tokenizer's": (
        "cpu",
        ["policy.overrides.llm.vocab_size=10"],
        ["policy.overrides.llm.vocab_size=10 is invalid: must be 64 with the built-in word-level tokenizer"],
    ),
    "dtype a list": ("cpu", ["policy.overrides.dtype=[a]"], ["policy.overrides.dtype=['a'] is invalid"]),
}


@pytest.mark.parametrize("case", sorted(SETTINGS))
def test_a_setting_read_wrongly_is_refused_by_name_before_the_model(tmp_path, monkeypatch, no_model, case):
    monkeypatch.chdir(tmp_path)
    config, overrides, needles = SETTINGS[case]
    small = SMALL if config == "cpu" else []
    _refused(train_main, [config, *small, *overrides, f"out_dir={tmp_path / 'run'}"], tmp_path, *needles)


def test_the_shipped_configs_pass_the_training_checks():
    from train.run.config import CONFIG_DIR, check_training
    from train.run.trainer import policy_config

    for path in sorted(CONFIG_DIR.glob("*.yaml")):
        cfg = check_training(load_config(path.stem))
        policy_config(cfg, cfg.env, value_head=cfg.stage == "ppo")


def test_init_from_a_plain_file_is_refused_naming_the_flag(tmp_path, monkeypatch, no_model):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "weights.bin").write_bytes(b"mine")
    argv = ["cpu_grpo", *SMALL, "--init-from", str(tmp_path / "weights.bin"), f"out_dir={tmp_path / 'run'}"]
    _refused(train_main, argv, tmp_path, f"--init-from {tmp_path / 'weights.bin'} is a file, not a folder")
