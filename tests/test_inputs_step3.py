"""Issue 29 ("nothing lost, step three"): the last folder taken for a run, settings read wrongly or not at all, the
errors that did not name the key, what a refusal left behind. A bad input gives one line naming the key, flag or
file, a non-zero exit and nothing changed in the user's folders; where the model is not needed, the refusal comes
before it is built (the Trainer is replaced by one that fails the test if it is reached)."""

import dataclasses
import json
import pathlib

import pytest
from conftest import assert_refused

from policies import configs as policy_configs
from train.cli.train import main as train_main
from train.run.config import load_config

# Fast to refuse: the pure-JAX physics and eight worlds.
SMALL = ["env.impl=jax", "num_worlds=8", "decisions_per_update=4", "ppo.minibatches=2"]


@pytest.fixture
def no_model(monkeypatch):
    """Building the run's Trainer (env and model) fails the test: the refusal must come before it."""
    import train.run.trainer

    def built(*args, **kwargs):
        raise AssertionError("the settings were taken: the env and the model were being built")

    monkeypatch.setattr(train.run.trainer, "Trainer", built)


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
        ["stage=grpo", "ppo.aux_warmup_steps=3000"],
        ["ppo.aux_warmup_steps=3000 is invalid", "a GRPO stage's warm-up is grpo.aux_warmup_steps"],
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
    assert_refused(train_main, [config, *small, *overrides, f"out_dir={tmp_path / 'run'}"], tmp_path, *needles)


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
    assert_refused(train_main, argv, tmp_path, f"--init-from {tmp_path / 'weights.bin'} is a file, not a folder")


# ------------------------------------------------------------------------------- 1. a folder is a run only if ours


def _whole_config(run_dir) -> str:
    return json.dumps(load_config("cpu", [*SMALL, f"out_dir={run_dir}"]).to_dict())


def _foreign(folder: pathlib.Path, config: str, checkpoint_file: str | None = None) -> pathlib.Path:
    (folder / "checkpoints").mkdir(parents=True)
    (folder / "config.json").write_text(config)
    if checkpoint_file:
        (folder / "checkpoints" / checkpoint_file).write_bytes(b"weights")
    return folder


@pytest.mark.parametrize(
    "config,checkpoint_file",
    [
        ('{"stage": "finetune", "seed": 42}', None),  # valid keys, an unknown stage
        ('{"stage": "ppo", "seed": 42}', None),  # valid keys and values, not a whole config
        (None, "step_1.bin"),  # a whole config of ours beside another tool's checkpoints
    ],
    ids=["unknown stage", "a few valid keys", "another tool's checkpoints"],
)
@pytest.mark.parametrize("flags", [[], ["--no-resume"]], ids=["resume", "no-resume"])
def test_a_folder_this_project_did_not_make_is_refused_untouched(tmp_path, no_model, config, checkpoint_file, flags):
    other = _foreign(tmp_path / "other", config or _whole_config(tmp_path / "other"), checkpoint_file)
    argv = ["cpu", *SMALL, f"out_dir={other}", *flags]
    assert_refused(train_main, argv, tmp_path, "not a mjx-cdpr-train run", "left untouched")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["other"]


def test_a_run_made_before_the_marker_with_its_saves_is_still_a_run(tmp_path):
    import jax.numpy as jnp

    from train.run import checkpoint as ckpt
    from train.run.rundir import check_run_dir, discard_run

    run = _foreign(tmp_path / "old_run", _whole_config(tmp_path / "old_run"))
    saver = ckpt.Checkpointer(run / "checkpoints", keep=2)
    saver.save(0, {"w": jnp.ones(2)}, (), {"update": 0}, val_success=0.5)
    saver.close()
    assert check_run_dir(run) == run.resolve()
    assert discard_run(run).name.startswith("old_run.old-")


# ------------------------------------------------------------------------------- 3. eval and export name the input


def _run_folder(folder: pathlib.Path, metrics: str | None = None) -> pathlib.Path:
    """A mjx-cdpr-train run folder (marker, config.json, checkpoints/): enough to be refused before any load."""
    from train.run.rundir import MARKER

    (folder / "checkpoints").mkdir(parents=True)
    (folder / MARKER).touch()
    (folder / "config.json").write_text(_whole_config(folder))
    if metrics is not None:
        (folder / "metrics.jsonl").write_text(metrics)
    return folder


def test_eval_and_export_of_another_tools_folder_name_its_config_file(tmp_path, monkeypatch, no_model):
    from train.cli.eval import main as eval_main
    from train.cli.export import main as export_main

    monkeypatch.chdir(tmp_path)
    other = _foreign(tmp_path / "hf_model", json.dumps({"model_type": "llama", "hidden_size": 64}), "step_1.bin")
    needles = [f"--run {other}: {other / 'config.json'} is not a mjx-cdpr-train run's config", "model_type"]
    assert_refused(eval_main, ["--run", str(other)], tmp_path, *needles)
    assert_refused(export_main, ["--run", str(other), "--out", str(tmp_path / "export")], tmp_path, *needles)


@pytest.mark.parametrize(
    "flag,value,lo", [("--directions", "-1", 0), ("--per-object", "-2", 0), ("--batch-size", "0", 1)]
)
def test_eval_names_the_flag_of_a_bad_count(tmp_path, capsys, flag, value, lo):
    from train.cli.eval import main as eval_main

    with pytest.raises(SystemExit) as stop:
        eval_main(["--run", str(tmp_path), flag, value])
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert stop.value.code == 2 and len(lines) == 1, lines
    assert f"argument {flag}: {value} is invalid: must be an int >= {lo}" in lines[0]


def test_eval_override_of_a_setting_the_weights_need_is_refused_by_name(tmp_path, no_model):
    from train.cli.eval import main as eval_main

    run = _run_folder(tmp_path / "run")
    needles = ["override env.chunk=4 is invalid for the learned policy", "trained with env.chunk=8"]
    assert_refused(eval_main, ["--run", str(run), "env.chunk=4"], tmp_path, *needles)


def test_eval_expands_the_home_folder_in_run(tmp_path, monkeypatch, no_model):
    from train.cli.eval import main as eval_main

    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.chdir(tmp_path)
    run = _run_folder(tmp_path / "home" / "run", metrics='{"update": 0}\n[1, 2]\n')
    assert_refused(eval_main, ["--run", "~/run", "--policy", "oracle"], tmp_path, f"{run / 'metrics.jsonl'}:2")


def test_export_without_out_is_one_line(capsys):
    from train.cli.export import main as export_main

    with pytest.raises(SystemExit) as stop:
        export_main(["--run", "runs/x"])
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert stop.value.code == 2 and len(lines) == 1, lines
    assert lines[0].startswith("mjx-cdpr-export: error: the following arguments are required: --out")


# ------------------------------------------------------------------------------- 4. a refusal leaves nothing behind


def test_eval_of_no_episodes_leaves_no_out_folder(tmp_path, no_model):
    from train.cli.eval import main as eval_main

    run = _run_folder(tmp_path / "run")
    argv = ["--run", str(run), "--policy", "oracle", "--directions", "0", "--per-object", "0"]
    assert_refused(eval_main, [*argv, "--out", str(tmp_path / "out")], tmp_path, "--directions 0 --per-object 0")


# ------------------------------------------------------------------------------- 5. base, export modes, warnings


def test_a_relative_base_is_read_against_its_files_folder(tmp_path, monkeypatch):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "parent.yaml").write_text("base: cpu\nnum_updates: 7\n")
    (tmp_path / "mine" / "child.yaml").write_text("base: parent.yaml\nseed: 3\n")
    (tmp_path / "work").mkdir()
    (tmp_path / "work" / "parent.yaml").write_text("base: cpu\nnum_updates: 99\n")  # the working directory's
    monkeypatch.chdir(tmp_path / "work")
    cfg = load_config(str(tmp_path / "mine" / "child.yaml"))
    assert (cfg.num_updates, cfg.seed) == (7, 3)


def test_export_writes_its_weight_files_readable_like_the_others(tmp_path):
    import os
    import stat

    from flax import nnx

    from policies import OpenVLAOFT, build_word_tokenizer
    from train.run import export
    from train.run.trainer import policy_config

    pytest.importorskip("torch")
    cfg = load_config("cpu", [*SMALL, "policy.overrides={llm: {layers: 1}, dino: {depth: 2}, siglip: {depth: 2}}"])
    model = OpenVLAOFT(policy_config(cfg, cfg.env, value_head=True), rngs=nnx.Rngs(0))
    umask = os.umask(0o022)
    try:
        export.write_export(model, tmp_path / "export", step=0, tokenizer=build_word_tokenizer())
    finally:
        os.umask(umask)
    modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in (tmp_path / "export").iterdir()}
    assert any(name.endswith(".safetensors") for name in modes) and set(modes.values()) == {0o644}, modes


def _damaged_saves(folder: pathlib.Path) -> pathlib.Path:
    """A run's checkpoints/ with saves 0, 1, 2 of which 1 and 2 have their array data overwritten."""
    import jax.numpy as jnp

    from train.run import checkpoint as ckpt

    saver = ckpt.Checkpointer(folder / "checkpoints", keep=3)
    for update in range(3):
        saver.save(update, {"w": jnp.ones(2)}, (), {"update": update})
    saver.close()
    for step in ("1", "2"):
        for file in (folder / "checkpoints" / "latest" / step / "params").rglob("d/*"):
            file.write_bytes(b"garbage")
    return folder


def test_an_unreadable_checkpoint_is_one_warning_line(tmp_path):
    import jax.numpy as jnp

    from train.run import checkpoint as ckpt

    run = _damaged_saves(tmp_path / "run")
    with pytest.warns(RuntimeWarning) as caught:
        assert ckpt.load_params(run)[1]["update"] == 0
        assert ckpt.restore_latest(run / "checkpoints", {"w": jnp.ones(2)}, ())[0] == 0
    skipped = [str(w.message) for w in caught if "skipping unreadable checkpoint" in str(w.message)]
    assert len(skipped) == 4, skipped
    assert all("\n" not in m and "tensorstore_spec" not in m and len(m) < 400 for m in skipped), skipped


def test_the_commands_print_a_warning_in_one_line(tmp_path):
    import subprocess
    import sys

    run = _damaged_saves(_run_folder(tmp_path / "run"))
    out = subprocess.run(
        [sys.executable, "-m", "train.cli.eval", "--run", str(run), "--checkpoint", "latest", "--video", "nope"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    lines = [line for line in out.stderr.splitlines() if line.strip()]
    warned = [line for line in lines if line.startswith("warning: skipping unreadable checkpoint")]
    assert len(warned) == 2 and lines == [*warned, lines[-1]] and "unknown instruction 'nope'" in lines[-1], lines


# ------------------------------------------------------------------------------- 2. a metric without samples


def test_a_metric_without_samples_is_left_out_not_written_as_zero():
    import jax.numpy as jnp

    from train.algos.ppo import aux_target_loss
    from train.run.loop import sampled

    directions = {"critic": jnp.ones((4, 6)), "instruction": jnp.zeros(4, jnp.int32)}  # ids 0-3: the directions
    _, stats = aux_target_loss(jnp.zeros((4, 3)), directions, direction_weight=0.5)
    record = sampled({k: float(v) for k, v in stats.items()} | {"obj/episodes": 0.0, "obj/success": 0.0})
    assert "aux_error_m" not in record and "obj/success" not in record  # no "move to <object>" sample
    assert record["aux_direction_error_m"] > 0 and record["obj/episodes"] == 0.0
    assert not any(key.endswith("_samples") for key in record)
