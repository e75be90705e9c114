"""Issue 22, item 3: typed settings. The env section is an EnvConfig, its reward weights a RewardConfig, num_worlds
a top-level field; one name per concept (camera_size: a camera's resolution, tower_size: the towers'). Old names
are refused in one line naming the new key; an old run folder's config.json and checkpoint meta still load."""

import json
import pathlib

import jax
import jax.numpy as jnp
import pytest

from mjx_cdpr.config import EnvConfig
from mjx_cdpr.instructions import INSTRUCTIONS
from mjx_cdpr.rewards import RewardConfig, reward_terms
from train.run.config import (
    CONFIG_DIR,
    RENAMED,
    ConfigError,
    TrainConfig,
    apply_overrides,
    is_config_tree,
    load_config,
    saved_config_tree,
)

ROOT = pathlib.Path(__file__).resolve().parent.parent
# config.json files of runs made before the renames (committed results; historical, never rewritten)
RUN_CONFIGS = sorted((ROOT / "results").glob("*/*_config.json"))
SHIPPED = [p.stem for p in sorted(CONFIG_DIR.glob("*.yaml"))] + ["bench/configs/gpu-2026-12-13.yaml"]

# A run's config.json as the code before the renames wrote it: num_worlds, the camera's size and the reward
# weights in the env section, the towers' and the accepted camera's size under their old PolicyConfig names.
OLD_TREE = {
    "stage": "ppo",
    "num_updates": 3,
    "decisions_per_update": 4,
    "out_dir": "/tmp/old_run",
    "env": {
        "num_worlds": 8,
        "impl": "warp",
        "render": True,
        "image_size": 32,
        "light_intensity_range": [0.8, 1.2],
        "progress_weight": 4.0,
        "proximity_weight": 0.5,
    },
    "policy": {"name": "tiny", "overrides": {"image_size": 32, "input_size": 32, "proprio_dim": 0}},
}


def test_the_env_section_is_an_env_config_and_num_worlds_a_top_level_field():
    cfg = load_config("cpu_pixels", ["num_worlds=8", "env.camera_size=48", "env.reward.success_bonus=2.5"])
    assert isinstance(cfg.env, EnvConfig) and isinstance(cfg.env.reward, RewardConfig)
    assert (cfg.num_worlds, cfg.env.camera_size, cfg.env.render) == (8, 48, True)
    assert cfg.env.reward == RewardConfig(success_bonus=2.5)
    # TrainConfig's own env defaults (impl jax, no rendering) lie under what a config sets
    assert TrainConfig.from_dict({"env": {"chunk": 4}}).env == EnvConfig(impl="jax", render=False, chunk=4)


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_config_round_trips_through_json(name):
    cfg = load_config(name)
    tree = json.loads(json.dumps(cfg.to_dict()))
    assert TrainConfig.from_dict(tree) == cfg
    assert (
        "num_worlds" in tree
        and "num_worlds" not in tree["env"]
        and set(tree["env"]["reward"])
        == {
            "progress_weight",
            "success_bonus",
            "saturation_weight",
            "saturation_threshold",
            "proximity_weight",
            "proximity_scale",
        }
    )


@pytest.mark.parametrize(
    "override,message",
    [
        ("env.camera_size=abc", "config env.camera_size='abc' is invalid: must be an int in [8, 1024]"),
        ("env.render=3", "config env.render=3 is invalid: must be a bool"),
        ("env.reward.proximity_scale=0", "config env.reward.proximity_scale=0 is invalid: must be a finite number > 0"),
        ("env.reward.success_bonus=-1", "config env.reward.success_bonus=-1 is invalid: must be a finite number >= 0"),
        ("env.reward=2", "config env.reward=2 is invalid: must be a mapping"),
        ("env.reward.nope=1", "unknown config key(s) ['env.reward.nope']"),
        ("env.nope=1", "unknown config key(s) ['env.nope']"),
    ],
)
def test_a_bad_env_key_is_one_line_naming_its_dotted_key(override, message):
    with pytest.raises(ConfigError) as err:
        load_config("cpu", [override])
    assert message in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("old,new", sorted(RENAMED.items()))
def test_an_old_name_is_refused_naming_the_new_one(old, new):
    with pytest.raises(ConfigError) as err:
        load_config("cpu", [f"{old}=1"])
    assert str(err.value) == f"config {old} was renamed {new}: set {new}=1 instead"


def test_an_old_name_in_a_yaml_file_is_refused(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text("base: cpu_pixels\nenv:\n  image_size: 48\n")
    with pytest.raises(ConfigError, match=r"^config env.image_size was renamed env.camera_size: set env.camera_size"):
        load_config(str(path))
    path.write_text("base: cpu\npolicy:\n  overrides:\n    input_size: 48\n")
    with pytest.raises(ConfigError, match=r"^config policy.overrides.input_size was renamed policy.overrides.camera"):
        load_config(str(path))


def test_an_old_run_config_json_loads_in_the_new_names():
    assert is_config_tree(OLD_TREE)  # a run made before the marker is still recognised as one
    with pytest.raises(ConfigError, match="was renamed"):  # as it is, it holds old names
        TrainConfig.from_dict(OLD_TREE)
    cfg = TrainConfig.from_dict(saved_config_tree(OLD_TREE))
    assert (cfg.num_worlds, cfg.env.camera_size, cfg.env.light_intensity_range) == (8, 32, (0.8, 1.2))
    assert cfg.env.reward == RewardConfig(progress_weight=4.0, proximity_weight=0.5)
    assert cfg.policy.overrides == {"tower_size": 32, "camera_size": 32, "proprio_dim": 0}
    assert OLD_TREE["env"]["num_worlds"] == 8  # the caller's tree is left as it was
    # mjx-cdpr-eval's overrides come after the translation, in the new names
    again = TrainConfig.from_dict(apply_overrides(saved_config_tree(OLD_TREE), ["env.camera_size=64"]))
    assert again.env.camera_size == 64


def test_a_run_saved_before_the_scans_is_evaluated_on_the_proxies_it_trained_on():
    """env.objects came with the YCB scans as their default: a config.json written before it (no env.objects) was
    trained on the lathe proxies, and read as today's default its policy was evaluated on other objects."""
    import copy

    old = copy.deepcopy(OLD_TREE)
    old.get("env", {}).pop("objects", None)
    assert TrainConfig.from_dict(saved_config_tree(old)).env.objects == "proxies"
    new = TrainConfig.from_dict(saved_config_tree(OLD_TREE)).to_dict()
    new["env"]["objects"] = "scans"
    assert TrainConfig.from_dict(saved_config_tree(new)).env.objects == "scans"  # a saved setting stands


def test_the_committed_run_configs_include_one_in_the_old_names():
    """The translation below is exercised on real files, not only on OLD_TREE."""
    assert any("num_worlds" in json.loads(p.read_text())["env"] for p in RUN_CONFIGS)


@pytest.mark.parametrize("path", RUN_CONFIGS, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_committed_run_configs_still_load(path):
    """Each run config committed under results/, written before the renames or after, still builds the config
    it was run with: a rename that forgets old runs, or a translation that touches new ones, fails here."""
    tree = json.loads(path.read_text())
    env = tree["env"]
    assert is_config_tree(tree)
    cfg = TrainConfig.from_dict(saved_config_tree(tree))
    assert cfg.num_worlds == env.get("num_worlds", tree.get("num_worlds"))
    assert cfg.env.camera_size == env.get("image_size", env.get("camera_size", EnvConfig.camera_size))


def test_an_old_checkpoints_settings_are_read_in_the_new_names(tmp_path):
    """A checkpoint's meta written before the renames (image_size, old policy_overrides names) resumes under
    the translated config, and a real difference is still refused naming the new key."""
    from train.run.loop import _check_resumable, _run_settings

    cfg = TrainConfig.from_dict(saved_config_tree(OLD_TREE))
    old_meta = {"image_size" if k == "camera_size" else k: v for k, v in _run_settings(cfg).items()}
    old_meta.update(instruction_list=list(INSTRUCTIONS), policy_overrides=OLD_TREE["policy"]["overrides"])
    assert "camera_size" not in old_meta
    _check_resumable(cfg, None, old_meta, tmp_path)
    with pytest.raises(ConfigError, match=r"env.camera_size: checkpoint 64, config 32") as err:
        _check_resumable(cfg, None, dict(old_meta, image_size=64), tmp_path)
    assert "policy.overrides" not in str(err.value)


def test_a_reward_weight_override_changes_the_reward():
    """env.reward.<name> reaches RewardConfig, and the reward terms scale with it."""
    default = load_config("cpu").env.reward
    tuned = load_config("cpu", ["env.reward.progress_weight=20.0", "env.reward.success_bonus=3.0"]).env.reward
    action = jnp.zeros(5)
    base, new = (reward_terms(0.30, 0.25, 1.0, action, r) for r in (default, tuned))
    assert float(base["reward/progress"]) == pytest.approx(10.0 * 0.05)
    assert float(new["reward/progress"]) == pytest.approx(20.0 * 0.05)
    assert (float(base["reward/success"]), float(new["reward/success"])) == (1.0, 3.0)


def test_the_env_step_computes_its_reward_with_the_config_reward(monkeypatch):
    """CDPREnv.step passes EnvConfig.reward to the reward terms (traced only: no compile)."""
    from mjx_cdpr import env as env_module

    seen = []
    terms = env_module.rewards.reward_terms
    monkeypatch.setattr(env_module.rewards, "reward_terms", lambda *args: seen.append(args[-1]) or terms(*args))
    cfg = load_config("cpu", ["env.impl=jax", "env.reward.success_bonus=3.0"])
    env = env_module.CDPREnv(cfg.env)
    state = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
    jax.eval_shape(env.step, state, jax.ShapeDtypeStruct((env.action_size,), jnp.float32))
    assert seen and all(r is cfg.env.reward for r in seen) and seen[0].success_bonus == 3.0
