"""Which backend a run trains on: a GPU that JAX cannot use is an error, not a silent CPU run; a bare
`mjx-cdpr-train` runs the GPU recipe on a GPU and the CPU demo elsewhere.

    nvidia_gpu_present() -> bool       an NVIDIA driver answers (`nvidia-smi -L` lists a GPU)
    check_backend(allow_cpu) -> str    jax's backend; ConfigError when a GPU answers but JAX is on the CPU
    default_plan() -> [config names]   the stages of a bare `mjx-cdpr-train`
"""

from __future__ import annotations

import shutil
import subprocess

import jax

from train.run.config import ConfigError


def nvidia_gpu_present() -> bool:
    """True when an NVIDIA driver answers (`nvidia-smi -L` lists a GPU)."""
    exe = shutil.which("nvidia-smi")
    if exe is None:
        return False
    try:
        out = subprocess.run([exe, "-L"], capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.SubprocessError):
        return False
    return out.returncode == 0 and "GPU" in out.stdout


def check_backend(allow_cpu: bool) -> str:
    """The backend JAX runs on; a GPU that JAX cannot use is an error, not a silent CPU run."""
    backend = jax.default_backend()
    if backend == "cpu" and not allow_cpu and nvidia_gpu_present():
        raise ConfigError(
            "this machine has an NVIDIA GPU but JAX sees only the CPU: install the CUDA build "
            "(`make install` does it when nvidia-smi works, or `pip install -e '.[cuda]'`), "
            "or pass --cpu to train on the CPU anyway"
        )
    return backend


def default_plan():
    """The configs a bare `mjx-cdpr-train` runs, the paper's two stages (PPO, then GRPO from its selected
    checkpoint): the GPU recipe, or on a CPU the recipe that learns all twelve instructions from two 32 px cameras
    and the instruction."""
    on_gpu = any(d.platform == "gpu" for d in jax.devices())
    return ["gpu", "gpu_grpo"] if on_gpu else ["cpu_pixels_objects", "cpu_pixels_objects_grpo"]
