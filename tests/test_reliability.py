"""Issues 13 and 21 (items 1-4, 6): nothing a user owns is lost. Run folders (only runs are moved, and only aside),
checkpoints (an unreadable newest step cannot block later saves; a checkpoint of other settings is refused),
metrics.jsonl (never emptied, a torn last line skipped, TensorBoard not re-logged) and the NaN stop.

The CLI runs in a fresh process (`python -m train.cli.train`) where the behaviour is the CLI's: those runs fail
before anything is built, or (the policy.seed refusal) before anything is compiled. Training itself runs
in-process on the pure-JAX stand-in env (tests/train_pointmass.py), with one compiled Trainer shared by
the tests of this file; its config is the shipped `cpu` config plus OVERRIDES, so the CLI can resume it."""

import json
import math
import os
import pathlib
import re
import struct
import subprocess
import sys

import jax
import jax.numpy as jnp
import pytest
from train_pointmass import PointMassEnv

from train.cli.train import main
from train.run import checkpoint as ckpt
from train.run.config import ConfigError, load_config
from train.run.loop import NonFiniteError, _stop_if_not_finite, fit
from train.run.metrics import read_metrics
from train.run.rundir import MARKER, check_run_dir, discard_run

OVERRIDES = [
    "env.impl=jax",
    "num_worlds=8",
    "decisions_per_update=4",
    "ppo.epochs=1",
    "ppo.minibatches=2",
    "checkpoint.every=1",
    "checkpoint.keep=3",
    "eval.every=0",
    "log.progress=false",
    "policy.overrides={llm: {layers: 1}, dino: {depth: 2}, siglip: {depth: 2}}",
]


def _cfg(run_dir, num_updates=2, extra=()):
    return load_config("cpu", [*OVERRIDES, f"num_updates={num_updates}", f"out_dir={run_dir}", *extra])


@pytest.fixture(scope="module")
def trainer(tmp_path_factory):
    from train.run.trainer import Trainer

    return Trainer(_cfg(tmp_path_factory.mktemp("unused")), base_env_factory=PointMassEnv)


def _fit(trainer, run_dir, num_updates=2, **kw):
    kw.setdefault("resume", True)
    return fit(_cfg(run_dir, num_updates), quiet=True, trainer=trainer, final_eval=False, **kw)


def _cli(*args, cwd, env=None):
    """`mjx-cdpr-train ARGS` in a fresh process: (exit code, stdout, stderr)."""
    out = subprocess.run(
        [sys.executable, "-m", "train.cli.train", *args],
        cwd=cwd,
        env={**os.environ, **(env or {})},
        capture_output=True,
        text=True,
        timeout=300,
    )
    return out.returncode, out.stdout, out.stderr


def _one_error_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), stderr
    assert "Traceback" not in stderr
    return lines[0]


def _tree(folder: pathlib.Path) -> dict:
    """Every file under `folder` with its bytes."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _steps(run_dir) -> list[int]:
    return sorted(int(p.name) for p in (pathlib.Path(run_dir) / "checkpoints" / "latest").iterdir() if p.name.isdigit())


# ------------------------------------------------------------------------------------- 1. run folders


def test_no_resume_on_the_working_directory_deletes_nothing(tmp_path):
    """The issue's report: `mjx-cdpr-train cpu out_dir=. --stage grpo --no-resume` emptied the directory."""
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "x.bin").write_bytes(b"\1\2")
    before = _tree(tmp_path)
    rc, _, err = _cli("cpu", "out_dir=.", "--stage", "grpo", "--no-resume", cwd=tmp_path)
    assert rc == 1
    line = _one_error_line(err)
    assert "out_dir='.'" in line and "working directory" in line
    assert _tree(tmp_path) == before and sorted(p.name for p in tmp_path.iterdir()) == ["data", "notes.txt"]


def test_init_from_inside_out_dir_is_refused_and_nothing_moves(tmp_path):
    prev = tmp_path / "out" / "ppo"
    (prev / "checkpoints").mkdir(parents=True)
    (prev / MARKER).touch()
    (prev / "config.json").write_text("{}")
    (tmp_path / "out" / MARKER).touch()
    before = _tree(tmp_path)
    rc, _, err = _cli("cpu", "--stage", "grpo", "--no-resume", "out_dir=out", "--init-from", "out/ppo", cwd=tmp_path)
    assert rc == 1
    line = _one_error_line(err)
    assert "out_dir='out'" in line and "--init-from run 'out/ppo'" in line
    assert _tree(tmp_path) == before and sorted(p.name for p in tmp_path.iterdir()) == ["out"]


@pytest.mark.parametrize("where", ["cwd", "parent", "home"])
def test_protected_folders_are_refused(tmp_path, monkeypatch, where):
    """Inside tmp_path only (HOME too), so that a regression cannot reach a real folder; the root: below. Each case
    by its own reason: home is a parent of the working directory here too, and `..` is not home."""
    work = tmp_path / "home" / "projects" / "work"
    work.mkdir(parents=True)
    (work / "keep.txt").write_text("x")
    monkeypatch.chdir(work)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    out_dir = {"cwd": ".", "parent": "..", "home": "~/"}[where]
    reason = {"cwd": "the working directory", "parent": "the working directory or one", "home": "the home folder"}
    with pytest.raises(SystemExit) as err:
        main(["cpu", f"out_dir={out_dir}", "--no-resume"])
    named = os.fspath(pathlib.Path(out_dir).expanduser())
    assert str(err.value).startswith(f"error: out_dir={named!r} is {reason[where]}") and "\n" not in str(err.value)
    assert (work / "keep.txt").read_text() == "x" and sorted(p.name for p in tmp_path.iterdir()) == ["home"]


def test_the_filesystem_root_is_refused():
    with pytest.raises(ConfigError, match="out_dir='/' is the filesystem root"):
        check_run_dir("/")  # the check alone: never discard_run or main on "/", even in a test


def test_a_folder_that_is_not_a_run_is_never_moved_or_written(tmp_path):
    (tmp_path / "photos").mkdir()
    (tmp_path / "photos" / "a.jpg").write_bytes(b"jpg")
    for flags in (["--no-resume"], []):
        with pytest.raises(SystemExit, match="is a non-empty folder that is not a mjx-cdpr-train run"):
            main(["cpu", f"out_dir={tmp_path / 'photos'}", *flags])
    assert _tree(tmp_path) == {"photos/a.jpg": b"jpg"}


def test_a_folder_another_tool_wrote_is_not_taken_for_a_run(tmp_path):
    """Issue 21, item 1: config.json + checkpoints/ is a layout many ML tools write. Without the marker, and with a
    config.json that is not this trainer's, it was a run "made before the marker": resumed (its config.json
    overwritten) or, with --no-resume, renamed. It is neither."""
    other = tmp_path / "hf_model"
    (other / "checkpoints").mkdir(parents=True)
    (other / "config.json").write_text(json.dumps({"model_type": "llama", "hidden_size": 64}))
    (other / "checkpoints" / "step_1.bin").write_bytes(b"weights")
    before = _tree(tmp_path)
    with pytest.raises(ConfigError, match="is a non-empty folder that is not a mjx-cdpr-train run"):
        check_run_dir(other)
    with pytest.raises(ConfigError, match="is not a mjx-cdpr-train run; it is left untouched"):
        discard_run(other)
    for flags in ([], ["--no-resume"]):
        with pytest.raises(SystemExit, match="not a mjx-cdpr-train run"):
            main(["cpu", *OVERRIDES, f"out_dir={other}", *flags])
    assert _tree(tmp_path) == before and sorted(p.name for p in tmp_path.iterdir()) == ["hf_model"]


def test_a_run_made_before_the_marker_is_still_a_run(tmp_path):
    """Its config.json parses as this trainer's: checked as a run, and --no-resume moves it aside."""
    run = tmp_path / "old_run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.json").write_text(json.dumps(_cfg(run).to_dict()))
    assert check_run_dir(run) == run.resolve()
    aside = discard_run(run)
    assert aside.name.startswith("old_run.old-") and (aside / "config.json").is_file() and not run.exists()


def test_out_dir_under_home_is_expanded_for_every_writer(trainer, tmp_path, monkeypatch):
    """Issue 21, item 4: `out_dir=~/x` was expanded by the checks, not by the writers: the run failed after the
    model was built (config.json into a literal ./~/x), leaving a marker in ~/x."""
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.chdir(tmp_path)
    cfg = _cfg("~/runs/x", num_updates=1)
    assert cfg.out_dir == str(tmp_path / "home" / "runs" / "x") and cfg.replace(seed=1).out_dir == cfg.out_dir
    fit(cfg, quiet=True, trainer=trainer, final_eval=False)
    run = tmp_path / "home" / "runs" / "x"
    assert json.loads((run / "config.json").read_text())["out_dir"] == str(run) and _steps(run) == [0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["home"]  # no literal ~ folder


def test_no_resume_moves_the_previous_run_aside(trainer, tmp_path, capsys):
    run = tmp_path / "run"
    _fit(trainer, run, num_updates=1)
    old = _tree(run)
    _fit(trainer, run, num_updates=1, resume=False)
    (aside,) = tmp_path.glob("run.old-*")
    assert _tree(aside) == old  # the old run, whole, beside the new one
    assert f"moved the previous run {run.resolve()} to {aside}" in capsys.readouterr().out
    assert _steps(run) == [0] and [r["update"] for r in read_metrics(run)] == [0]


# ------------------------------------------------------------------------------------- 2. checkpoints


def test_corrupt_newest_checkpoint_is_moved_aside_and_later_saves_land(trainer, tmp_path):
    run = tmp_path / "run"
    _fit(trainer, run, num_updates=2)
    first_line = (run / "metrics.jsonl").read_text().splitlines()[0]
    for f in (run / "checkpoints" / "latest" / "1" / "params").rglob("*"):
        if f.is_file():
            f.write_bytes(b"garbage")
    with pytest.warns(RuntimeWarning, match="moved the unreadable checkpoint"):
        result = _fit(trainer, run, num_updates=4)
    assert result["start"] == 1  # resumed from update 0, the newest loadable save
    assert _steps(run) == [1, 2, 3]  # update 1 saved again, and every save after it
    assert len(list((run / "checkpoints" / "unreadable").glob("latest-1-*"))) == 1
    flat, meta = ckpt.load_params(run)
    assert meta["update"] == 3
    saved = jax.device_get(ckpt.flat_params(trainer.trainable))
    assert all((jnp.asarray(flat[k]) == saved[k]).all() for k in saved)  # the final weights, not update 0's
    assert (run / "metrics.jsonl").read_text().splitlines()[0] == first_line  # not emptied
    assert [r["update"] for r in read_metrics(run)] == [0, 1, 2, 3]


def test_resume_with_another_policy_seed_is_refused_by_name(trainer, tmp_path):
    """In a fresh CLI process: the refusal comes before anything in the run is rewritten (config.json too)."""
    run = tmp_path / "run"
    _fit(trainer, run, num_updates=1)
    before = _tree(run)
    rc, _, err = _cli("cpu", *OVERRIDES, f"out_dir={run}", "num_updates=2", "policy.seed=1", cwd=tmp_path)
    assert rc == 1
    assert "policy.seed: checkpoint 0, config 1" in _one_error_line(err)
    assert _tree(run) == before


@pytest.mark.parametrize(
    "setting,named",
    [
        ("env.chunk=4", "env.chunk: checkpoint 8, config 4"),
        ("env.privileged_obs=true", "env.privileged_obs: checkpoint False, config True"),
        ("env.instructions=all", "env.instructions: checkpoint 'directions', config 'all'"),
        ("env.camera_size=64", "env.camera_size: checkpoint 224, config 64"),
        ("policy.max_prompt_len=8", "policy.max_prompt_len: checkpoint 32, config 8"),
        ("policy.random_weights=true", "policy.random_weights: checkpoint False, config True"),
        ("policy.name=small", "policy.name: checkpoint 'tiny', config 'small'"),
        ("policy.overrides={lora_rank: 2}", "policy.overrides: checkpoint {'llm': {'layers': 1}"),
    ],
)
def test_resume_with_a_setting_that_changes_the_weights_is_refused_by_name(trainer, tmp_path, setting, named):
    """Issue 21, item 2: with env.chunk changed, every good checkpoint was called unreadable, moved aside, and the
    run restarted at update 0 (exit 0). Every setting that changes a parameter's shape or what the weights mean is
    refused by its config key, before the model is built and before anything is moved."""
    run = tmp_path / "run"
    _fit(trainer, run, num_updates=1)
    before = _tree(run)
    with pytest.raises(ConfigError, match=re.escape(named)):
        fit(_cfg(run, 2, [setting]), quiet=True, base_env_factory=PointMassEnv, final_eval=False)
    assert _tree(run) == before


def test_a_checkpoint_of_other_shapes_is_refused_not_set_aside(tmp_path):
    """One saved before a setting was recorded in its meta (or of a setting not compared): parameters of other
    shapes make it another configuration's checkpoint, not a damaged one. Refused naming the parameter."""
    saver = ckpt.Checkpointer(tmp_path / "checkpoints", keep=2)
    saver.save(0, {"head": jnp.ones((4, 8))}, (), {"update": 0})
    saver.close()
    before = _tree(tmp_path)
    with pytest.raises(ConfigError, match=r"its parameter 'head' has shape \(4, 8\), this config's \(4, 4\)"):
        ckpt.restore_latest(tmp_path / "checkpoints", {"head": jnp.ones((4, 4))}, ())
    with pytest.raises(ConfigError, match=r"latest/0 belongs to another configuration \(it has no parameter 'tail'"):
        ckpt.restore_latest(tmp_path / "checkpoints", {"head": jnp.ones((4, 8)), "tail": jnp.ones(2)}, ())
    assert _tree(tmp_path) == before


def test_a_checkpoint_of_another_frozen_base_is_refused(trainer, tmp_path):
    """Same settings, another frozen base (e.g. policy.pretrained's folder now holds other weights)."""
    run = tmp_path / "run"
    _fit(trainer, run, num_updates=1)
    meta_file = run / "checkpoints" / "latest" / "0" / "meta" / "metadata"
    meta_file.write_text(json.dumps(dict(json.loads(meta_file.read_text()), frozen_fingerprint=1.0)))
    before = _tree(run)
    with pytest.raises(ConfigError, match="frozen base fingerprint: checkpoint 1, config"):
        _fit(trainer, run, num_updates=2)
    assert _tree(run) == before


def test_a_checkpoint_of_another_instruction_set_is_refused_by_name(trainer, tmp_path):
    """Issue 22, item 5: a save records the instruction list its ids index; one of another list (an instruction
    added, dropped or moved since) is refused in one line naming the difference, by every reader (resume before
    anything is moved, --init-from, eval and export through load_params), not read renumbered. A save from before
    the list was recorded holds the twelve of that time."""
    from mjx_cdpr.instructions import INSTRUCTIONS

    run = tmp_path / "run"
    _fit(trainer, run, num_updates=1)
    meta_file = run / "checkpoints" / "latest" / "0" / "meta" / "metadata"
    meta = json.loads(meta_file.read_text())
    assert meta["instruction_list"] == list(INSTRUCTIONS)
    moved = [INSTRUCTIONS[5], INSTRUCTIONS[4], *INSTRUCTIONS[6:]]
    cases = {
        "id 4 is 'move to baseball' in the checkpoint, 'move to apple' here": [*INSTRUCTIONS[:4], *moved],
        "gone here: 'move to kiwi'": [*INSTRUCTIONS, "move to kiwi"],
        "new here: 'move to plate'": list(INSTRUCTIONS[:-1]),
    }
    for named, listed in cases.items():
        meta_file.write_text(json.dumps(dict(meta, instruction_list=listed)))
        before = _tree(run)
        with pytest.raises(ConfigError, match=re.escape(named)) as err:
            _fit(trainer, run, num_updates=2)
        assert "another instruction set" in str(err.value) and "\n" not in str(err.value)
        with pytest.raises(ConfigError, match=re.escape(named)):
            ckpt.load_params(run, prefer="latest")
        assert _tree(run) == before
    meta_file.write_text(json.dumps({k: v for k, v in meta.items() if k != "instruction_list"}))
    assert ckpt.load_params(run, prefer="latest")[1]["update"] == 0  # recorded before the list was: the twelve


def test_a_best_save_orbax_drops_is_an_error(tmp_path):
    """Issue 21, item 3: orbax refuses a best/ save at or below the step it holds without raising: the Checkpointer
    must, as for latest/. A save that ranks below the kept best is written and then dropped: no error."""
    saver = ckpt.Checkpointer(tmp_path / "checkpoints", keep=2)
    saver.save(3, {"w": jnp.ones(2)}, (), {"update": 3}, val_success=0.5)
    saver.close()
    (tmp_path / "checkpoints" / "latest" / "3").rename(tmp_path / "latest-3")  # so latest/ takes step 3 again
    saver = ckpt.Checkpointer(tmp_path / "checkpoints", keep=2)
    with pytest.raises(ckpt.CheckpointError, match="update 3 was not written to .*best"):
        saver.save(3, {"w": jnp.zeros(2)}, (), {"update": 3}, val_success=0.9)
    saver.save(4, {"w": jnp.zeros(2)}, (), {"update": 4}, val_success=0.1)
    saver.close()
    assert ckpt.load_params(tmp_path, prefer="best")[1]["update"] == 3


def test_a_restarted_run_keeps_no_best_of_the_updates_it_redoes(trainer, tmp_path, monkeypatch):
    """Issue 21, item 3: a run restarted from scratch (every latest save unreadable) validated its updates again,
    but orbax dropped their best/ saves (steps at or below the old best's) with at most a warning: the final table,
    `--checkpoint best` and --init-from then used the best of the run before. The old best saves are moved to
    checkpoints/superseded/ and the new ones land."""
    import train.run.loop

    scores = iter([0.9, 0.1, 0.2, 0.3])  # the first run's update 0 scores above all of the second run's
    monkeypatch.setattr(train.run.loop, "validate", lambda trainer, cache: {"val_success": next(scores)})
    run = tmp_path / "run"
    cfg = _cfg(run, 2, ["eval.every=1"])
    fit(cfg, quiet=True, trainer=trainer, final_eval=False)
    assert ckpt.load_params(run, prefer="best")[1]["update"] == 0
    for f in (run / "checkpoints" / "latest").rglob("*"):
        if f.is_file() and "params" in f.parts:
            f.write_bytes(b"garbage")
    with pytest.warns(RuntimeWarning, match="superseded"):
        assert fit(cfg, quiet=True, trainer=trainer, final_eval=False)["start"] == 0
    best, meta = ckpt.load_params(run, prefer="best")
    assert meta["update"] == 1 and meta["metrics"]["val_success"] == 0.3
    latest, _ = ckpt.load_params(run, prefer="latest")
    assert all((jnp.asarray(best[k]) == jnp.asarray(latest[k])).all() for k in latest)  # this run's update 1
    assert len(list((run / "checkpoints" / "superseded").glob("best-0-*"))) == 1  # kept, not deleted


def test_a_ppo_checkpoint_is_not_resumed_or_set_aside_by_a_grpo_run(trainer, tmp_path):
    """`--stage grpo` pointed at the PPO run's own folder: refused by the checkpoint's meta, before restore_latest
    could set the PPO checkpoints aside as unreadable (a GRPO run cannot load them) and train from scratch."""
    run = tmp_path / "run"
    _fit(trainer, run, num_updates=1)
    before = _tree(run)
    with pytest.raises(ConfigError, match="stage: checkpoint 'ppo', config 'grpo'"):
        fit(_cfg(run, 2, ["stage=grpo"]), quiet=True, base_env_factory=PointMassEnv, final_eval=False)
    assert _tree(run) == before


@pytest.mark.parametrize(
    "extra,error,match,resumes",
    [
        (["mesh.devices=99"], ValueError, "mesh.devices=99 is invalid: must be an int from 0", (True, False)),
        # a resume refuses another num_worlds by name first (_changed_settings), --no-resume at the mesh
        (["num_worlds=6"], ValueError, "num_worlds: checkpoint 8, config 6|num_worlds=6 is invalid", (True, False)),
        (["policy.seed=3"], ConfigError, "policy.seed: checkpoint 0, config 3", (True,)),
    ],
)
def test_config_json_is_not_rewritten_before_the_config_is_validated(trainer, tmp_path, extra, error, match, resumes):
    """Overrides that only the mesh, the Trainer or the checkpoint can reject: nothing of the run changes, with
    --no-resume (resume=False) nothing is moved aside either."""
    run = tmp_path / "run"
    _fit(trainer, run, num_updates=1)
    before = _tree(run)
    for resume in resumes:
        with pytest.raises(error, match=match):
            fit(_cfg(run, 2, extra), resume=resume, quiet=True, base_env_factory=PointMassEnv, final_eval=False)
        assert _tree(run) == before
        assert not list(tmp_path.glob("run.old-*"))


# ------------------------------------------------------------------------------------- 3. metrics


def test_torn_last_metrics_line_is_skipped_with_a_warning(trainer, tmp_path):
    run = tmp_path / "run"
    _fit(trainer, run, num_updates=2)
    with (run / "metrics.jsonl").open("a") as f:
        f.write('{"update": 2, "loss": 0.1')  # killed mid-write
    with pytest.warns(RuntimeWarning, match="torn line"):
        _fit(trainer, run, num_updates=3)
    lines = (run / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(x)["update"] for x in lines] == [0, 1, 2]


def test_a_restart_from_scratch_keeps_the_old_metrics_beside_the_new(trainer, tmp_path):
    """No checkpoint loads (all unreadable): update 0 again, and the old metrics.jsonl is kept aside."""
    run = tmp_path / "run"
    _fit(trainer, run, num_updates=1)
    old = (run / "metrics.jsonl").read_text()
    for f in (run / "checkpoints" / "latest").rglob("*"):
        if f.is_file() and "params" in f.parts:
            f.write_bytes(b"garbage")
    with pytest.warns(RuntimeWarning, match="unreadable"):
        assert _fit(trainer, run, num_updates=1)["start"] == 0
    (kept,) = run.glob("metrics.jsonl.before-*")
    assert kept.read_text() == old
    assert [r["update"] for r in read_metrics(run)] == [0]


def _tensorboard_steps(run_dir, tag="loss") -> list[int]:
    """The steps of every `tag` scalar in the run's TensorBoard event files (TFRecord-framed Event protos)."""
    from tensorboardX.proto.event_pb2 import Event

    steps = []
    for path in sorted((pathlib.Path(run_dir) / "tensorboard").glob("events.out.tfevents.*")):
        data, offset = path.read_bytes(), 0
        while offset + 12 <= len(data):
            (length,) = struct.unpack("<Q", data[offset : offset + 8])
            event = Event.FromString(data[offset + 12 : offset + 12 + length])
            offset += 12 + length + 4
            steps += [event.step for v in event.summary.value if v.tag == tag]
    return sorted(steps)


def test_tensorboard_is_not_relogged_for_updates_already_logged(trainer, tmp_path):
    run = tmp_path / "run"
    _fit(trainer, run, num_updates=2)
    # a kill after update 1's log line, before its checkpoint: update 1 is redone on resume
    ckpt_1 = run / "checkpoints" / "latest" / "1"
    ckpt_1.rename(run / "checkpoints" / "1.removed")
    _fit(trainer, run, num_updates=3)
    per_update = trainer.env_steps_per_update
    assert _tensorboard_steps(run) == [per_update, 2 * per_update, 3 * per_update]


# ------------------------------------------------------------------------------------- 4. NaN / Inf


def _nan_at(trainer, monkeypatch, bad_update: int):
    real_step = trainer.step

    def step(update):
        metrics = real_step(update)
        if update == bad_update:
            trainer.set_trainable(jax.tree.map(lambda x: x * jnp.nan, trainer.trainable), trainer.opt_state)
        return metrics

    monkeypatch.setattr(trainer, "step", step)


def test_nan_parameters_stop_the_run_before_a_checkpoint(trainer, tmp_path, monkeypatch):
    run = tmp_path / "run"
    _nan_at(trainer, monkeypatch, bad_update=1)
    with pytest.raises(NonFiniteError, match=r"update 1: non-finite values .*first non-finite parameter: \S+"):
        _fit(trainer, run, num_updates=3)
    assert _steps(run) == [0]  # the NaN weights were not saved as latest
    flat, _ = ckpt.load_params(run)
    assert all(bool(jnp.isfinite(jnp.asarray(v)).all()) for v in flat.values())
    assert [r["update"] for r in read_metrics(run)] == [0]


def test_nan_stop_is_one_line_from_the_cli(trainer, tmp_path, monkeypatch):
    """main() -> fit -> NonFiniteError: `error: update 1: ...` and exit, no traceback (fit runs on the stand-in)."""
    import train.run.loop

    real_fit = train.run.loop.fit
    _nan_at(trainer, monkeypatch, bad_update=0)
    monkeypatch.setattr(train.run.loop, "fit", lambda cfg, **kw: real_fit(cfg, **dict(kw, trainer=trainer)))
    with pytest.raises(SystemExit) as err:
        main(["cpu", *OVERRIDES, "num_updates=2", f"out_dir={tmp_path / 'run'}", "--no-eval"])
    assert str(err.value).startswith("error: update 0: non-finite values") and "\n" not in str(err.value)
    assert not (tmp_path / "run" / "checkpoints" / "latest").exists() or _steps(tmp_path / "run") == []


def test_a_new_run_stopped_at_its_first_update_leaves_nothing_behind(trainer, tmp_path, monkeypatch):
    """Issue 29, item 4: non-finite values at update 0 of a new run left its folder (marker, config.json, empty
    metrics and checkpoints), which the next command took for the run; with --no-resume the old run stayed aside."""
    run = tmp_path / "run"
    _fit(trainer, run, num_updates=1)
    old = _tree(run)
    _nan_at(trainer, monkeypatch, bad_update=0)
    with pytest.raises(NonFiniteError, match="update 0: non-finite values"):
        _fit(trainer, tmp_path / "new_run", num_updates=2)
    with pytest.raises(NonFiniteError, match="update 0: non-finite values"):
        _fit(trainer, run, num_updates=2, resume=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"] and _tree(run) == old


def test_non_finite_loss_or_gradient_stops_the_run(trainer):
    trainer.reinitialize()  # finite parameters (a NaN test before may have left NaN ones)
    with pytest.raises(NonFiniteError, match="update 7: non-finite values \\(loss=nan, grad_norm=inf"):
        _stop_if_not_finite(7, {"loss": math.nan, "grad_norm": math.inf, "entropy": 1.0}, trainer.trainable)
    _stop_if_not_finite(7, {"loss": 1.0, "grad_norm": 2.0}, trainer.trainable)  # finite: no error


def test_nan_actions_are_logged(trainer, tmp_path):
    run = tmp_path / "run"
    _fit(trainer, run, num_updates=1)
    (record,) = read_metrics(run)
    assert record["nan_actions"] == 0.0
