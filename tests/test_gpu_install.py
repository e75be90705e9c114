"""GPU install path on a CPU machine: a stand-in `nvidia-smi` on PATH.

Bugs caught: `make install` installing CPU-only JAX on a machine with an NVIDIA driver (the CUDA extra never
chosen), or the CUDA extra chosen where no GPU answers; and `mjx-cdpr-train` silently training on the CPU
when nvidia-smi lists a GPU that JAX cannot use.
"""

import os
import pathlib
import shutil
import subprocess

import pytest

from train.cli import train as cli
from train.run import backend
from train.run.config import ConfigError

ROOT = pathlib.Path(__file__).resolve().parents[1]
MAKE = shutil.which("make")

GPU_LIST = "GPU 0: NVIDIA H100 80GB HBM3 (UUID: GPU-00000000-0000-0000-0000-000000000000)"
NO_DRIVER = "NVIDIA-SMI has failed because it couldn't communicate with the NVIDIA driver."


def stand_in(folder: pathlib.Path, stdout: str, code: int = 0) -> pathlib.Path:
    """A folder holding an `nvidia-smi` that prints `stdout` and exits with `code`."""
    folder.mkdir(parents=True, exist_ok=True)
    exe = folder / "nvidia-smi"
    exe.write_text(f"#!/bin/sh\necho '{stdout}'\nexit {code}\n")
    exe.chmod(0o755)
    return folder


def dry_run(path: str, tmp_path, **env) -> str:
    """`make -n install` (prints the install step, runs nothing) with PATH=`path` and a venv that does not exist
    yet; EXTRAS as a make variable where given."""
    extras = [f"EXTRAS={env.pop('EXTRAS')}"] if "EXTRAS" in env else []
    out = subprocess.run(
        [MAKE, "-n", "install", f"VENV={tmp_path / 'venv'}", *extras],
        cwd=ROOT,
        env={"PATH": path, **env},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    return out.stdout


def pip_install_line(stdout: str) -> str:
    lines = [line for line in stdout.splitlines() if "pip install" in line and " -e " in line]
    assert len(lines) == 1, stdout
    return lines[0]


def test_make_install_picks_cuda_extra_when_nvidia_smi_lists_a_gpu(tmp_path):
    gpu = stand_in(tmp_path / "gpu", GPU_LIST)
    line = pip_install_line(dry_run(str(gpu), tmp_path))
    assert line.endswith("-e '.[test,cuda]'"), line


@pytest.mark.parametrize(
    "case",
    ["no nvidia-smi", "driver not loaded", "no devices"],
)
def test_make_install_picks_cpu_extras_without_a_gpu(tmp_path, case):
    if case == "no nvidia-smi":
        path = tmp_path / "empty"
        path.mkdir()
    elif case == "driver not loaded":
        path = stand_in(tmp_path / "bin", NO_DRIVER, code=9)
    else:
        path = stand_in(tmp_path / "bin", "No devices were found", code=0)
    stdout = dry_run(str(path), tmp_path)
    assert pip_install_line(stdout).endswith("-e '.[test]'"), stdout
    assert "cuda" not in pip_install_line(stdout)


def test_make_install_extras_override_and_dry_run_installs_nothing(tmp_path):
    gpu = stand_in(tmp_path / "gpu", GPU_LIST)
    stdout = dry_run(str(gpu), tmp_path, EXTRAS="test")
    assert pip_install_line(stdout).endswith("-e '.[test]'")
    assert f"python3 -m venv {tmp_path / 'venv'}" in stdout  # printed, not run
    assert not (tmp_path / "venv").exists()


def test_pyproject_cuda_extra_pins_the_jax_version():
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    jax_pin = next(d for d in project["dependencies"] if d.startswith("jax=="))
    version = jax_pin.split("==")[1]
    cuda = project["optional-dependencies"]["cuda"]
    assert f"jax[cuda12]=={version}" in cuda
    assert f"jax-cuda12-plugin[with-cuda]=={version}" in cuda


def test_check_backend_stops_when_a_gpu_answers_but_jax_is_on_cpu(tmp_path, monkeypatch):
    import jax

    assert jax.default_backend() == "cpu"
    monkeypatch.setenv("PATH", str(stand_in(tmp_path / "gpu", GPU_LIST)) + os.pathsep + os.environ["PATH"])
    assert backend.nvidia_gpu_present()
    with pytest.raises(ConfigError, match=r"NVIDIA GPU but JAX sees only the CPU.*\.\[cuda\].*--cpu") as err:
        backend.check_backend(False)
    assert "\n" not in str(err.value)
    assert backend.check_backend(True) == "cpu"
    # the command line: one line, before any config is loaded or anything compiled
    with pytest.raises(SystemExit) as stop:
        cli.main(["cpu"])
    assert str(stop.value.code).startswith("error: this machine has an NVIDIA GPU but JAX sees only the CPU")


@pytest.mark.parametrize("case", ["no nvidia-smi", "driver not loaded"])
def test_check_backend_passes_without_a_gpu(tmp_path, monkeypatch, case):
    if case == "no nvidia-smi":
        empty = tmp_path / "empty"
        empty.mkdir()
        monkeypatch.setenv("PATH", str(empty))
    else:
        path = stand_in(tmp_path / "bin", NO_DRIVER, code=9)
        monkeypatch.setenv("PATH", str(path) + os.pathsep + os.environ["PATH"])
    assert not backend.nvidia_gpu_present()
    assert backend.check_backend(False) == "cpu"
