"""Issue 39 ("nothing lost, step four"): eval and bench outputs, one writer per run folder, the settings a resume
changes, seeds and YAML read wrongly. A bad input gives one line naming the key, flag or file, a non-zero exit and
nothing changed in the user's folders."""

import json
import os
import pathlib
import re

import pytest
from conftest import assert_refused, folder_tree

from train.run.config import load_config

# Fast to refuse: the pure-JAX physics and eight worlds.
SMALL = ["env.impl=jax", "num_worlds=8", "decisions_per_update=4", "ppo.minibatches=2"]


def _run_folder(folder: pathlib.Path) -> pathlib.Path:
    """A mjx-cdpr-train run folder (marker, config.json, checkpoints/) with the learned policy's test table."""
    from train.run.rundir import MARKER

    (folder / "checkpoints").mkdir(parents=True)
    (folder / MARKER).touch()
    (folder / "config.json").write_text(json.dumps(load_config("cpu", [*SMALL, f"out_dir={folder}"]).to_dict()))
    (folder / "eval").mkdir()
    (folder / "eval" / "test.json").write_text(json.dumps({"policy": "learned", "label": "PPO tiny (learned)"}))
    (folder / "eval" / "test.md").write_text("the learned policy's table\n")
    return folder


@pytest.fixture
def fake_evaluation(monkeypatch):
    """evaluate_run replaced by one that writes a report of the asked policy into its folder (no env, no model)."""
    import train.eval.evaluate
    from train.eval import report as report_lib

    written = []

    def evaluate_run(cfg, learned, out_dir, *, policy_kind="learned", split="test", **kwargs):
        report = {"policy": policy_kind, "direction_mean": 0.0, "per_instruction": {}, "baselines": None}
        (pathlib.Path(out_dir) / f"{split}.json").write_text(json.dumps(report))
        (pathlib.Path(out_dir) / f"{split}.md").write_text(f"{policy_kind}\n")
        written.append(pathlib.Path(out_dir))
        return report

    monkeypatch.setattr(train.eval.evaluate, "evaluate_run", evaluate_run)
    monkeypatch.setattr(report_lib, "run_markdown", lambda report: "")
    return written


# ------------------------------------------------------------------------------- 1, 2. eval keeps the user's files


@pytest.mark.parametrize("policy", ["stay", "random", "oracle"])
def test_scripted_eval_leaves_the_runs_test_table_as_it_was(tmp_path, fake_evaluation, policy):
    """Catches a scripted policy's eval writing the run's own eval/test.json (then printed by --table as ours)."""
    from train.cli.eval import main as eval_main

    run = _run_folder(tmp_path / "run")
    learned_table = folder_tree(run / "eval")
    assert eval_main(["--run", str(run), "--policy", policy]) == 0
    assert fake_evaluation == [run / "eval" / policy]
    assert json.loads((run / "eval" / policy / "test.json").read_text())["policy"] == policy
    assert {k: v for k, v in folder_tree(run / "eval").items() if not k.startswith(policy)} == learned_table


def test_scripted_eval_into_the_runs_eval_folder_is_refused(tmp_path, fake_evaluation):
    """Catches `--out RUN/eval --policy stay` replacing the learned policy's test table."""
    from train.cli.eval import main as eval_main

    run = _run_folder(tmp_path / "run")
    needles = [f"--out {run / 'eval'} holds the learned policy's test table", "a stay policy's would replace"]
    assert_refused(eval_main, ["--run", str(run), "--policy", "stay", "--out", str(run / "eval")], tmp_path, *needles)


def test_eval_into_a_non_empty_folder_of_the_users_keeps_its_files(tmp_path, fake_evaluation):
    """Catches eval overwriting test.md and the rest in a folder it did not make."""
    from train.cli.eval import main as eval_main

    run = _run_folder(tmp_path / "run")
    mine = tmp_path / "notes"
    mine.mkdir()
    (mine / "test.md").write_text("my notes\n")
    needles = [f"--out {mine} is a non-empty folder that mjx-cdpr-eval did not write", "left untouched"]
    assert_refused(eval_main, ["--run", str(run), "--policy", "oracle", "--out", str(mine)], tmp_path, *needles)
    # a new folder is taken, and the same evaluation may write it again
    out = tmp_path / "out"
    for _ in range(2):
        assert eval_main(["--run", str(run), "--policy", "oracle", "--out", str(out)]) == 0
    assert json.loads((out / "test.json").read_text())["policy"] == "oracle"


# ------------------------------------------------------------------------------- 4. one writer per run folder


@pytest.fixture
def no_model(monkeypatch):
    """Building the run's Trainer (env and model) fails the test: the refusal must come before it."""
    import train.run.trainer

    def built(*args, **kwargs):
        raise AssertionError("the settings were taken: the env and the model were being built")

    monkeypatch.setattr(train.run.trainer, "Trainer", built)


def test_a_second_trainer_on_a_running_out_dir_is_refused_and_a_killed_ones_lock_goes(tmp_path, no_model):
    """Catches two trainers writing one out_dir (metrics rows 0, 0, 1, 1; one's checkpoints replacing the other's),
    and a lock that outlives the process holding it."""
    import subprocess
    import sys

    from train.cli.train import main as train_main
    from train.run.rundir import RunLock

    run = _run_folder(tmp_path / "run")
    script = (
        "import sys, time\nfrom train.run.rundir import RunLock\n"
        f"lock = RunLock()\nlock.hold({str(run)!r})\nprint('held', flush=True)\ntime.sleep(120)\n"
    )
    holder = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        needles = [f"out_dir={str(run)!r} is being written by another mjx-cdpr-train process", "another out_dir"]
        for extra in ([], ["--no-resume"]):  # --no-resume must not move a running run aside either
            assert_refused(train_main, ["cpu", *SMALL, f"out_dir={run}", *extra], tmp_path, *needles)
    finally:
        holder.kill()  # SIGKILL: no cleanup of its own
        holder.wait()
    lock = RunLock()
    lock.hold(run)  # the kernel dropped the killed process's lock
    lock.release()


# ------------------------------------------------------------------------------- 5. the settings a resume changes

RESUME = [*SMALL, "ppo.epochs=1", "eval.every=0", "log.progress=false", "log.tensorboard=false"]
RESUME += ["policy.overrides={llm: {layers: 1}, dino: {depth: 2}, siglip: {depth: 2}}"]


@pytest.fixture(scope="module")
def trainer(tmp_path_factory):
    from train_pointmass import PointMassEnv

    from train.run.trainer import Trainer

    return Trainer(
        load_config("cpu", [*RESUME, f"out_dir={tmp_path_factory.mktemp('unused')}"]), base_env_factory=PointMassEnv
    )


@pytest.mark.parametrize(
    "setting,named",
    [
        ("seed=1", "seed: checkpoint 0, config 1"),
        ("ppo.lr=0.001", "ppo.lr: checkpoint 0.0005, config 0.001"),
    ],
)
def test_a_resume_with_a_changed_setting_is_refused_by_name(trainer, tmp_path, setting, named):
    """Catches a resume with another seed or ppo.lr running on and rewriting config.json, so that the earlier
    updates' settings were recorded nowhere. A resume may still change how long the run goes on."""
    from train.run.config import ConfigError
    from train.run.loop import fit

    run = tmp_path / "run"

    def cfg(*extra):
        return load_config("cpu", [*RESUME, f"out_dir={run}", *extra])

    fit(cfg("num_updates=1"), quiet=True, trainer=trainer, final_eval=False)
    before = folder_tree(run)
    with pytest.raises(ConfigError, match=re.escape(named) + ".*--no-resume"):
        fit(cfg("num_updates=2", setting), quiet=True, trainer=trainer, final_eval=False)
    assert folder_tree(run) == before
    assert (
        fit(cfg("num_updates=2", "max_minutes=5", "checkpoint.keep=2"), quiet=True, trainer=trainer, final_eval=False)[
            "start"
        ]
        == 1
    )


# ------------------------------------------------------------------------------- 6. seeds


@pytest.mark.parametrize("key", ["seed", "policy.seed", "eval.seed"])
def test_a_seed_of_more_than_32_bits_is_refused_not_cut(key):
    """Catches seed=2**40 training seed 0's run (the PRNG key keeps the low 32 bits)."""
    from train.run.config import ConfigError

    for bad in (2**40, 2**32, -1):
        with pytest.raises(
            ConfigError, match=re.escape(f"config {key}={bad} is invalid: must be an int in [0, 2**32)")
        ):
            load_config("cpu", [*SMALL, f"{key}={bad}"])
    assert load_config("cpu", [*SMALL, f"{key}={2**32 - 1}"]) is not None


# ------------------------------------------------------------------------------- 10. YAML read as written


def test_a_number_in_exponent_form_without_a_dot_is_a_number(tmp_path):
    """Catches `env.reward.progress_weight=1e2` refused as "must be a finite number" (PyYAML reads 1e2 as a string),
    in an override and in a config file."""
    assert load_config("cpu", [*SMALL, "env.reward.progress_weight=1e2"]).env.reward.progress_weight == 100.0
    config = tmp_path / "exp.yaml"
    config.write_text("base: cpu\nppo:\n  lr: 3e-4\nenv:\n  reward:\n    progress_weight: 1E+2\n")
    cfg = load_config(str(config), SMALL)
    assert cfg.ppo.lr == 3e-4 and cfg.env.reward.progress_weight == 100.0


def test_a_key_given_twice_in_a_yaml_file_is_refused_naming_it_and_the_file(tmp_path):
    """Catches the last of two `lr:` winning silently."""
    from train.run.config import ConfigError

    config = tmp_path / "exp.yaml"
    config.write_text("base: cpu\nppo:\n  lr: 1e-4\n  epochs: 2\n  lr: 2e-4\n")
    with pytest.raises(
        ConfigError, match=re.escape(f"config file {config} is not valid YAML: key 'lr' is given twice")
    ):
        load_config(str(config))


def test_an_episode_of_millions_of_decisions_is_refused():
    """Catches env.episode_decisions=100000000 accepted (its evaluation never ends)."""
    from train.run.config import ConfigError

    with pytest.raises(
        ConfigError, match=re.escape("episode_decisions=100000000 is invalid: must be an int in [1, 1000]")
    ):
        load_config("cpu", [*SMALL, "env.episode_decisions=100000000"])
    assert load_config("cpu", [*SMALL, "env.episode_decisions=1000"]).env.episode_decisions == 1000


# ------------------------------------------------------------------------------- 3. bench keeps earlier results


def test_a_second_bench_on_the_same_day_keeps_the_first_ones_results(tmp_path, capsys):
    """Catches the second run's <device>-<date>.json / .md replacing the first's."""
    from train.bench.results import Results

    first = Results(tmp_path, "cpu", "")
    first.finalize()  # its .json and .md
    before = folder_tree(tmp_path)
    second = Results(tmp_path, "cpu", "")
    assert second.json_path.name == first.json_path.stem + "-2.json" and second.md_path.suffix == ".md"
    assert f"{first.json_path} exists (kept)" in capsys.readouterr().out
    second.flush()
    assert Results(tmp_path, "cpu", "").json_path.name == first.json_path.stem + "-3.json"
    assert {k: v for k, v in folder_tree(tmp_path).items() if k in before} == before


# ------------------------------------------------------------------------------- 9. train's --out is a path


@pytest.mark.parametrize("name", ["exp #2", "123", "2026-12-24"])
def test_train_out_is_the_path_as_given(tmp_path, monkeypatch, name):
    """Catches `--out "exp #2"` training into exp/ (read as YAML: a comment) and `--out 123` or `--out 2026-12-24`
    refused as "must be a string"."""
    import train.cli.train
    import train.run.loop

    taken = []
    monkeypatch.setattr(train.cli.train, "check_backend", lambda cpu: "cpu")
    monkeypatch.setattr(
        train.run.loop, "fit", lambda cfg, **kw: taken.append(cfg.out_dir) or {"records": [], "test": None}
    )
    monkeypatch.chdir(tmp_path)
    assert train.cli.train.main(["cpu", *SMALL, "--out", name]) == 0
    assert taken == [name]


# ------------------------------------------------------------------------------- 12. one line, naming the input


def test_a_config_file_that_is_not_utf8_is_named(tmp_path):
    """Catches the decoding error's one line not naming the file."""
    from train.run.config import ConfigError

    config = tmp_path / "exp.yaml"
    config.write_bytes(b"base: cpu\nseed: \xff\n")
    with pytest.raises(ConfigError, match=re.escape(f"config file {config} is not UTF-8 text (byte 16)")):
        load_config(str(config))


def test_curves_bad_inputs_are_one_line(tmp_path, capsys):
    """Catches tracebacks on a metrics.jsonl line that is not a record, `error: update` for one without its update
    (not naming the file or line), and negative tolerances taken."""
    from train.cli.curves import main as curves_main

    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "metrics.jsonl").write_text('{"update": 0, "episode_return": 0.5}\n')
    (tmp_path / "b" / "metrics.jsonl").write_text('{"update": 0}\n[1, 2]\n')
    argv = [str(tmp_path / "a"), str(tmp_path / "b")]
    assert_refused(curves_main, argv, tmp_path, f"{tmp_path / 'b' / 'metrics.jsonl'}:2: holds a JSON list")
    (tmp_path / "b" / "metrics.jsonl").write_text('{"loss": 1.0}\n')
    needles = [f'{tmp_path / "b" / "metrics.jsonl"}:1: has no "update" key', "move the file aside or fix the line"]
    assert_refused(curves_main, argv, tmp_path, *needles)
    (tmp_path / "b" / "metrics.jsonl").write_text('{"update": 0}\n{"update": "3"}\n')
    assert_refused(curves_main, argv, tmp_path, f"{tmp_path / 'b' / 'metrics.jsonl'}:2: has \"update\": '3'")
    with pytest.raises(SystemExit) as stop:
        curves_main([*argv, "--rtol", "-1"])
    assert stop.value.code == 2
    assert "argument --rtol: -1 is invalid: must be a finite number >= 0" in capsys.readouterr().err


# ------------------------------------------------------------------------------- 7. --init-from drops no weight


def _saved_policy(run: pathlib.Path, **sections):
    """A run folder holding one save of a freshly built tiny policy of train_test_config(**sections)."""
    import numpy as np
    from conftest import train_test_config

    from train.run import checkpoint as ckpt
    from train.run.trainer import build_policy

    cfg = train_test_config(run, **sections)
    _, trainable, frozen, _ = build_policy(cfg, cfg.env, value_head=cfg.stage == "ppo")
    saver = ckpt.Checkpointer(run / "checkpoints")
    saver.save(0, trainable, {"m": np.zeros(1)}, {"frozen_fingerprint": ckpt.fingerprint(frozen)})
    saver.close()
    return run


class _Stage:
    """What init_from_checkpoint needs of a Trainer: the model's trainable and frozen parameters."""

    def __init__(self, out_dir, **sections):
        from conftest import train_test_config

        from train.run.trainer import build_policy

        cfg = train_test_config(out_dir, **sections)
        _, self.trainable, self.frozen, _ = build_policy(cfg, cfg.env, value_head=cfg.stage == "ppo")

    def set_trainable(self, trainable, opt_state=None, as_reference=False):
        self.trainable = trainable


def test_init_from_a_run_with_weights_this_model_lacks_is_refused_naming_them(tmp_path):
    """Catches --init-from a proprio run into proprio_dim=0 dropping the four proprio_projector weights unseen;
    GRPO from PPO still drops the value head."""
    from conftest import TRAIN_TEST_POLICY

    from train.run import checkpoint as ckpt
    from train.run.config import ConfigError
    from train.run.loop import init_from_checkpoint

    ppo = _saved_policy(tmp_path / "ppo")  # proprio on (the env's proprio vector)
    grpo = _Stage(tmp_path / "grpo", stage="grpo")
    init_from_checkpoint(grpo, ppo)  # the value head goes: GRPO has none
    saved, _ = ckpt.load_params(ppo)
    assert set(ckpt.flat_params(grpo.trainable)) == {k for k in saved if not k.startswith("value_head")}
    blind = _Stage(tmp_path / "blind", stage="grpo", policy={"overrides": {**TRAIN_TEST_POLICY, "proprio_dim": 0}})
    with pytest.raises(ConfigError) as refused:
        init_from_checkpoint(blind, ppo)
    message = str(refused.value)
    assert "\n" not in message and "policy.overrides.proprio_dim" in message, message
    dropped = sorted(k for k in saved if k.startswith("proprio_projector"))
    assert len(dropped) == 4 and all(name in message for name in dropped), message


# ------------------------------------------------------------------------------- 8. Table 1 of a PPO and a GRPO run


def _tested_run(folder: pathlib.Path, stage: str, per_direction: int = 100, per_object: int = 50) -> pathlib.Path:
    """A run folder whose eval/test.json is a `stage` run's test table of the given episodes per instruction."""
    from mjx_cdpr.instructions import INSTRUCTIONS, MOVE_TO

    def cell(n):
        return {"successes": n // 2, "episodes": n, "rate": 50.0, "ci95": [40.0, 60.0]}

    rows = {name: cell(per_object if name.startswith(MOVE_TO) else per_direction) for name in INSTRUCTIONS}
    objects = sum(row["episodes"] for name, row in rows.items() if name.startswith(MOVE_TO))
    report = {
        "policy": "learned",
        "stage": stage,
        "run": str(folder),
        "split": "test",
        "per_instruction": rows,
        "direction_mean": 50.0,
        "move_to_object": cell(objects),
    }
    (folder / "eval").mkdir(parents=True)
    (folder / "eval" / "test.json").write_text(json.dumps(report))
    return folder


@pytest.mark.parametrize(
    "order, needles",
    [
        (("grpo", "grpo"), ["is of a GRPO run", "PPO column"]),
        (("ppo", "ppo"), ["is of a PPO run", "PPO->GRPO column"]),
        (("grpo", "ppo"), ["is a GRPO run and", "a PPO run: give the PPO run first"]),
        (("ppo", "same"), ["both are the test table of run"]),
    ],
)
def test_table1_of_runs_of_the_wrong_stages_is_refused(tmp_path, order, needles):
    """Catches a GRPO run as the PPO column, the two swapped or one run twice printing a Table 1."""
    from train.cli.eval import main as eval_main

    first = _tested_run(tmp_path / "a", order[0])
    second = first if order[1] == "same" else _tested_run(tmp_path / "b", order[1])
    out = tmp_path / "table"
    assert_refused(eval_main, ["--table", str(first), str(second), "--out", str(out)], tmp_path, *needles)


def test_table1_says_when_its_episodes_are_not_the_papers_protocol(tmp_path):
    """Catches a table of one episode per instruction standing as Table 1 with no word of it."""
    from train.eval.evaluate import write_table1

    write_table1(_tested_run(tmp_path / "ppo", "ppo"), _tested_run(tmp_path / "grpo", "grpo"), tmp_path / "paper")
    assert "Not the paper's protocol" not in (tmp_path / "paper" / "table1.md").read_text()
    small = _tested_run(tmp_path / "small", "grpo", per_direction=1, per_object=1)
    write_table1(tmp_path / "ppo", small, tmp_path / "small_table")
    md = (tmp_path / "small_table" / "table1.md").read_text()
    line = next(line for line in md.splitlines() if line.startswith("Not the paper's protocol"))
    assert "100 test episodes per direction, 50 per object, 400 in all" in line, line
    assert "ppo->grpo: 1 per direction, 1 per object (8 in all)" in line and "ppo:" not in line, line


# ------------------------------------------------------------------------------- 12. a damaged checkpoint: one line

DAMAGED_READS = """
import pathlib, sys, warnings
import jax.numpy as jnp
from train.cli.common import one_line_warning
from train.run import checkpoint as ckpt

warnings.formatwarning = one_line_warning  # as the commands print warnings
run = pathlib.Path(sys.argv[1])
like = {f"w{i}": jnp.ones((64, 64)) for i in range(24)}  # many arrays: reads still pending when one fails
saver = ckpt.Checkpointer(run / "checkpoints", keep=3)
for update in range(2):
    saver.save(update, like, {"m": jnp.zeros(1)}, {"update": update})
saver.close()
for file in (run / "checkpoints" / "latest" / "1" / "params" / "array_metadatas").rglob("*"):
    file.write_bytes(b"garbage")  # each array's read fails after orbax started reading the others
print("load", ckpt.load_params(run)[1]["update"])
print("resume", ckpt.restore_latest(run / "checkpoints", like, {"m": jnp.zeros(1)})[0])
"""


def test_a_damaged_checkpoint_is_one_line_not_orbaxs_tracebacks(tmp_path):
    """Catches the tracebacks of orbax's aborted array reads (each with its TensorStore spec: thousands of lines for
    a model) and its absl errors around a damaged save, printed by evaluation and by a resume; some of the reads
    outlive the restore and were printed when Python collected them, after the quieting had ended (130 lines here,
    3,000-7,000 for a model)."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, PYTHONPATH=str(pathlib.Path(__file__).parents[1]))
    done = subprocess.run(
        [sys.executable, "-c", DAMAGED_READS, str(tmp_path / "run")], capture_output=True, text=True, env=env
    )
    assert done.returncode == 0 and done.stdout.split() == ["load", "0", "resume", "0"], done.stderr[-3000:]
    lines = done.stderr.strip().splitlines()
    damaged = tmp_path / "run" / "checkpoints" / "latest" / "1"
    skipped = f"warning: skipping unreadable checkpoint {damaged}: JSONDecodeError: Expecting value: line 1 column 1"
    assert lines[:2] == [f"{skipped} (char 0)", f"{skipped} (char 0)"] and len(lines) == 3, done.stderr[-3000:]
    assert lines[2].startswith(f"warning: moved the unreadable checkpoint {damaged} to "), lines


def test_a_full_disk_while_saving_is_one_line_naming_the_checkpoint_folder(tmp_path, monkeypatch):
    """Catches a full disk ending the run in orbax's traceback: its save raises OSError(ENOSPC) naming no file (as
    measured on a 64 KiB tmpfs), which the trainer's one-line errors turned into `error: [Errno 28] ...` at best."""
    import errno

    import jax.numpy as jnp
    import orbax.checkpoint as ocp

    from train.cli.common import run_cli
    from train.run import checkpoint as ckpt

    def full_disk(self, step, *args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    saver = ckpt.Checkpointer(tmp_path / "run" / "checkpoints")
    monkeypatch.setattr(ocp.CheckpointManager, "save", full_disk)

    def train(args):
        saver.save(3, {"w": jnp.ones(2)}, (), {"update": 3})

    with pytest.raises(SystemExit) as stop:
        run_cli(train, None, (ckpt.CheckpointError,))
    saver.close()
    message = stop.value.code
    assert message == (
        f"error: checkpoint of update 3 could not be written to {tmp_path / 'run' / 'checkpoints'}: No space left on "
        "device; its half-written folder is skipped on resume: free space, then resume"
    ), message
