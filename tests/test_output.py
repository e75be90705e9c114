"""Issue 21, item 7: what a user reads is the progress bar, the table and one line per output. On the CPU,
mjx-cdpr-eval printed three absl warnings from orbax's read-only checkpoint manager and Warp's "could not find
the NVIDIA CUDA driver" line; in a log file the table's first line began on the progress bar's line."""

import pathlib
import subprocess
import sys
import types

import numpy as np
import pytest

from mjx_cdpr import EnvConfig
from mjx_cdpr.rendering import _cuda_driver_loads
from train.eval.validator import EPISODE_FIELDS, Validator

ROOT = pathlib.Path(__file__).resolve().parent.parent


def _stderr_of(code: str, cwd) -> str:
    """The stderr of `python -c code` in a fresh interpreter (whose stdout must say "done")."""
    out = subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and "done" in out.stdout, out.stderr[-3000:]
    return out.stderr


def test_reading_checkpoints_prints_no_orbax_notices(tmp_path):
    """What mjx-cdpr-eval and mjx-cdpr-export do to a run's checkpoints (load_params), and a resume (restore_latest),
    in a fresh process: absl's handler is installed there as in the CLIs, so its warnings would reach stderr."""
    code = f"""
import jax.numpy as jnp
from train.run import checkpoint as ckpt
saver = ckpt.Checkpointer({str(tmp_path / "checkpoints")!r}, keep=2)
saver.save(3, {{"w": jnp.ones(2)}}, (), {{"update": 3}}, val_success=0.5)
saver.close()
ckpt.load_params({str(tmp_path)!r}, prefer="best")
ckpt.load_params({str(tmp_path)!r}, prefer="latest")
ckpt.restore_latest({str(tmp_path / "checkpoints")!r}, {{"w": jnp.ones(2)}}, ())
print("done")
"""
    err = _stderr_of(code, ROOT)
    assert "absl" not in err and "read only" not in err and "read_only" not in err, err


@pytest.mark.skipif(_cuda_driver_loads(), reason="the NVIDIA driver loads here: Warp has nothing to warn about")
def test_warp_starts_without_the_cuda_driver_notice_on_the_cpu(tmp_path):
    code = """
import mjx_cdpr.rendering
import warp
warp.init()
print("done")
"""
    err = _stderr_of(code, ROOT)
    assert "CUDA" not in err and not err.strip(), err


def test_the_table_starts_on_its_own_line_after_the_progress_bar(capsys):
    """The validator's bar (on stderr) ends with a newline, so the table printed after it starts a line of its own in
    a log file of both streams; a cleared bar (leave=False) ended in a carriage return. The episodes come from a
    stand-in for the compiled episode runner."""
    validator = object.__new__(Validator)
    validator.env = types.SimpleNamespace(config=EnvConfig(impl="jax", render=False))
    validator.instructions = ("move left", "move right", "move forward", "move backward")
    validator.batch_size = 4

    def episodes(params, keys, ids, stream, policy_key):
        return {name: np.zeros(len(ids)) for name in EPISODE_FIELDS}

    validator._run = episodes
    capsys.readouterr()
    validator.run(np.float32(0.0), "test", directions=2, per_object=0, progress=True)
    err = capsys.readouterr().err
    assert err.endswith("\n"), repr(err[-80:])
    assert "eval test" in err and "8/8" in err, err


def test_time_left_reads_the_pace_of_the_updates_after_the_compiling_one():
    """A stage's first update compiles (111 s on the GPU against 0.66 s after it; on a CPU 204 s with the warm-up):
    read from it, the log said "212 min left" for a stage of 2 minutes, then "380 min left" for one of 3."""
    from train.run.loop import Pace

    pace = Pace(start=10)
    assert pace.left(10, 20, now=100.0) is None  # only the compiling update seen: nothing to say yet
    assert pace.left(11, 20, now=101.0) == 1.0 * 8
    assert pace.left(13, 20, now=103.0) == 1.0 * 6
