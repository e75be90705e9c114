"""Session-wide test setup: CPU only, 4 forced host devices, persistent compile caches."""
import os

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=4")
os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MUJOCO_GL", "disable")

import jax  # noqa: E402

jax.config.update("jax_compilation_cache_dir", os.path.expanduser("~/.cache/mjx_cdpr_jax"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 2.0)


# --- mjx_cdpr env fixtures (scenes/tasks/env/rendering tests): compiled once per session ---------
import pytest  # noqa: E402

ENV_TEST_WORLDS = 4


class CompiledEnv:
    """An env plus its jitted, world-vmapped reset / reset_with / step."""

    def __init__(self, env, batched=None):
        self.env = env
        self.batched = batched
        self.reset = jax.jit(batched.reset if batched else jax.vmap(env.reset))
        self.step = jax.jit(batched.step if batched else jax.vmap(env.step))
        self.reset_with = jax.jit(jax.vmap(env.reset_with))

    def keys(self, seed):
        return jax.random.split(jax.random.PRNGKey(seed), ENV_TEST_WORLDS)


@pytest.fixture(scope="session")
def jax_batched_env():
    """impl="jax", state only, all 12 instructions, batched + episode + auto-reset (make_env)."""
    from mjx_cdpr import EnvConfig, make_env
    cfg = EnvConfig(impl="jax", render=False, instructions="all", episode_decisions=3)
    batched = make_env(cfg, num_worlds=ENV_TEST_WORLDS)
    return CompiledEnv(batched.unwrapped, batched)


@pytest.fixture(scope="session")
def warp_render_env():
    """impl="warp" with 32 px rendering of both cameras, unbatched env vmapped over the worlds."""
    from mjx_cdpr import CDPREnv, EnvConfig
    cfg = EnvConfig(impl="warp", render=True, image_size=32, instructions="all", episode_decisions=3)
    return CompiledEnv(CDPREnv(cfg, num_worlds=ENV_TEST_WORLDS))
