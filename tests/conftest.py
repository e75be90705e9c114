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
