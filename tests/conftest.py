"""Session-wide test setup: CPU only, 4 forced host devices, persistent compile caches."""
import os

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=4")
os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MUJOCO_GL", "disable")

import jax  # noqa: E402

jax.config.update("jax_compilation_cache_dir", os.path.expanduser("~/.cache/mjx_cdpr_jax"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 2.0)
