"""Session-wide test setup: CPU only, 4 forced host devices, persistent compile caches."""
import os

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=4")
os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MUJOCO_GL", "disable")

import jax  # noqa: E402

jax.config.update("jax_compilation_cache_dir", os.path.expanduser("~/.cache/mjx_cdpr_jax"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 2.0)


# --- mjx_cdpr env fixtures (test_env.py, test_rendering.py): built and compiled once per session ---
import pytest  # noqa: E402

ENV_TEST_WORLDS = 4


class CompiledEnv:
    """A CDPREnv, its batched form (make_env's stack) and their jitted functions."""

    def __init__(self, env):
        from mjx_cdpr.env import batch
        self.env = env
        self.batched = batch(env)
        self.reset = jax.jit(self.batched.reset)
        self.reset_with = jax.jit(self.batched.reset_with)
        self.step = jax.jit(self.batched.step)
        self.reset_to = jax.jit(jax.vmap(env.reset_to))

    def keys(self, seed, n=ENV_TEST_WORLDS):
        return jax.random.split(jax.random.PRNGKey(seed), n)


@pytest.fixture(scope="session")
def warp_env():
    """impl="warp", 48 px rendering of both cameras, all 12 instructions, 3-decision episodes."""
    from mjx_cdpr import CDPREnv, EnvConfig
    cfg = EnvConfig(impl="warp", render=True, image_size=48, instructions="all", episode_decisions=3)
    return CompiledEnv(CDPREnv(cfg, num_worlds=ENV_TEST_WORLDS))


# ---------------------------------------------------------------------------------------------
# Trainer fixtures (train/, tests/test_train_*.py): one tiny PPO run shared by every trainer test.
# ---------------------------------------------------------------------------------------------
TRAIN_TEST_POLICY = {"llm": {"layers": 1}, "dino": {"depth": 2}, "siglip": {"depth": 2}}

def _train_env_factory():
    """The real CDPREnv (None), or with MJX_CDPR_TRAIN_TEST_ENV=pointmass a tiny pure-JAX stand-in for
    debugging the trainer's algorithms quickly."""
    if os.environ.get("MJX_CDPR_TRAIN_TEST_ENV") == "pointmass":
        from train_pointmass import PointMassEnv
        return PointMassEnv
    return None


TRAIN_ENV_FACTORY = _train_env_factory()


def train_test_config(out_dir, **sections):
    """A tiny real-env / tiny-policy TrainConfig (impl="jax", render=False); `sections` override keys."""
    from train.config import TrainConfig, _merge
    tree = {
        "stage": "ppo", "seed": 0, "num_updates": 4, "decisions_per_update": 4, "out_dir": str(out_dir),
        "env": {"num_worlds": 8, "impl": "jax", "render": False, "instructions": "directions",
                "domain_randomization": False},
        "policy": {"name": "tiny", "seed": 0, "overrides": TRAIN_TEST_POLICY},
        "ppo": {"lr": 3e-5, "epochs": 2, "minibatches": 2},
        "grpo": {"lr": 3e-5, "epochs": 1, "minibatches": 2, "group_size": 2},
        "checkpoint": {"every": 1, "keep": 2},
        "eval": {"every": 0, "episodes_per_instruction": 2},
        "log": {"tensorboard": True, "progress": False},
    }
    return TrainConfig.from_dict(_merge(tree, sections))


@pytest.fixture(scope="session")
def ppo_run(tmp_path_factory):
    """4 PPO updates on 8 worlds over all 4 forced CPU devices, checkpoint every update."""
    from train.cli import train
    cfg = train_test_config(tmp_path_factory.mktemp("ppo_run") / "run")
    result = train(cfg, resume=False, quiet=True, base_env_factory=TRAIN_ENV_FACTORY)
    result["cfg"] = cfg
    return result
