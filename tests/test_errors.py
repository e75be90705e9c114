"""Issue 13, item 5: every user mistake gives one line naming the input and what would be valid, exit code 1
(2 for a usage mistake argparse finds), and no traceback unless --debug. mjx-cdpr-train, mjx-cdpr-eval and
mjx-cdpr-bench, in-process through each CLI's main (SystemExit) and, for a few, in a fresh process."""

import json
import os
import subprocess
import sys

import jax.numpy as jnp
import pytest

from train.cli.bench import main as bench_main
from train.cli.eval import main as eval_main
from train.cli.eval import parse_args as eval_parse_args
from train.cli.train import main as train_main
from train.cli.train import parse_args
from train.run import checkpoint as ckpt
from train.run.config import load_config

TINY = "policy.overrides={llm: {layers: 1}, dino: {depth: 2}, siglip: {depth: 2}}"
SMALL_RUN = ["env.impl=jax", "num_worlds=8", "decisions_per_update=4", "ppo.minibatches=2", TINY]


def _one_line(main, argv, *needles, code=None) -> str:
    """main(argv) must exit with one line (code 1 by default: SystemExit(str)) holding every needle."""
    with pytest.raises(SystemExit) as err:
        main(argv)
    value = err.value.code
    if code is None:
        assert isinstance(value, str), f"exit code {value!r}, expected a one-line message"
        message = value
    else:
        assert value == code
        message = ""
    assert "\n" not in message.strip(), message
    for needle in needles:
        assert needle in message, (needle, message)
    return message


def _argparse_line(main, argv, capsys, *needles):
    """A usage mistake: exit code 2 and one line on stderr (not argparse's whole usage block)."""
    _one_line(main, argv, code=2)
    err = capsys.readouterr().err
    lines = [x for x in err.splitlines() if x.strip()]
    assert len(lines) == 1, err
    for needle in needles:
        assert needle in lines[0], (needle, err)


# ------------------------------------------------------------------------------------- mjx-cdpr-train


@pytest.mark.parametrize(
    "override,needles",
    [
        ("env.camera_size=abc", ["env", "camera_size='abc'", "must be an int in [8, 1024]"]),
        ("env.render=3", ["env", "render=3", "must be a bool"]),
        ("env.impl=cuda", ["env", "impl", "cuda"]),
        ("env.nope=1", ["env", "nope"]),
        ("num_worlds=0", ["num_worlds=0", "an int >= 1"]),
        ("env.num_worlds=64", ["config env.num_worlds was renamed num_worlds: set num_worlds=64 instead"]),
        ("env=5", ["env=5", "a mapping"]),
        ("ppo.lr=-1", ["ppo.lr=-1", "a finite number in (0, 1]"]),
        ("ppo.nope=1", ["unknown config key", "ppo.nope", "known:"]),
        ("num_updates", ["at most one config name", "overrides look like num_updates=VALUE"]),
    ],
)
def test_train_bad_config_values(tmp_path, override, needles):
    _one_line(train_main, ["cpu", f"out_dir={tmp_path / 'run'}", override], "error: ", *needles)
    assert not (tmp_path / "run").exists()


def test_train_unknown_config_name_lists_the_known_ones(tmp_path):
    _one_line(train_main, ["nosuch", f"out_dir={tmp_path}/r"], "config 'nosuch' not found", "'cpu'", "'gpu'")
    _one_line(train_main, ["cpu", "gpu", f"out_dir={tmp_path}/r"], "give at most one config name")


def test_train_worlds_the_device_count_does_not_divide(tmp_path):
    """The test session sees 4 (forced host) devices."""
    _one_line(
        train_main,
        ["cpu", "num_worlds=6", f"out_dir={tmp_path / 'run'}"],
        "num_worlds=6 is invalid: must be a multiple of the number of devices (4), e.g. 4 or 8",
        "mesh.devices",
    )
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("devices", ["5", "-1", "true"])
def test_train_mesh_larger_than_the_machine(tmp_path, devices):
    needle = {"5": "mesh.devices=5 is invalid: must be an int from 0 (all) to 4", "-1": "an int >= 0"}.get(
        devices, "must be an integer"
    )
    _one_line(train_main, ["cpu", f"mesh.devices={devices}", f"out_dir={tmp_path / 'run'}"], "mesh.devices", needle)
    assert not (tmp_path / "run").exists()


def test_train_out_dir_that_is_a_file_or_cannot_be_written(tmp_path):
    (tmp_path / "a_file").write_text("mine")
    _one_line(train_main, ["cpu", f"out_dir={tmp_path / 'a_file'}"], "is a file, not a folder")
    _one_line(train_main, ["cpu", f"out_dir={tmp_path / 'a_file' / 'run'}"], "cannot be created", "is a file")
    # no write permission: /proc/1 refuses even root (CI and this machine run as root, so a chmod would not)
    _one_line(train_main, ["cpu", "out_dir=/proc/1/run"], "out_dir='/proc/1/run' cannot be written")
    if os.geteuid() != 0:
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        _one_line(train_main, ["cpu", f"out_dir={locked / 'run'}"], "cannot be written", "no write permission")
    assert (tmp_path / "a_file").read_text() == "mine"


def test_train_missing_init_from_and_grpo_without_it(tmp_path):
    _one_line(train_main, ["cpu", "--init-from", str(tmp_path / "missing")], "--init-from", "no such directory")
    _one_line(
        train_main,
        ["cpu", *SMALL_RUN, "--stage", "grpo", f"out_dir={tmp_path / 'g'}"],
        "stage grpo continues a PPO run: pass --init-from <ppo run dir>",
    )
    assert not (tmp_path / "g").exists()


def test_train_overrides_and_flags_in_any_order(tmp_path):
    args = parse_args(["--no-resume", "cpu", "out_dir=x", "--stage", "grpo", "ppo.lr=0.1", "--no-eval"])
    assert args.items == ["cpu", "out_dir=x", "ppo.lr=0.1"] and args.no_resume and args.stage == "grpo"
    # `--no-resume out_dir=x` (the report): the override after the flag reaches the config
    _one_line(train_main, ["cpu", "--no-resume", f"out_dir={tmp_path / 'r'}", "env.render=3"], "render=3")


def test_train_usage_mistakes_are_one_line(capsys):
    _argparse_line(train_main, ["cpu", "--bogus"], capsys, "mjx-cdpr-train: error:", "--bogus", "--help")
    _argparse_line(train_main, ["cpu", "--stage", "dpo"], capsys, "invalid choice: 'dpo'", "'ppo', 'grpo'")


@pytest.fixture(scope="module")
def snapshot(tmp_path_factory):
    """A local OpenVLA-OFT-layout snapshot of the tiny policy the SMALL_RUN config builds."""
    pytest.importorskip("torch")
    from flax import nnx
    from test_policy_import import write_snapshot

    from policies import OpenVLAOFT
    from train.run.trainer import policy_config

    cfg = load_config("cpu", SMALL_RUN)
    pcfg = policy_config(cfg, cfg.env, value_head=True)
    folder = tmp_path_factory.mktemp("snapshot")
    write_snapshot(str(folder), OpenVLAOFT(pcfg, rngs=nnx.Rngs(3)), pcfg)
    return folder


class _RunsCode:
    """What a pickle that runs code on load holds (torch.load(weights_only=True) must refuse it)."""

    def __reduce__(self):
        return (os.system, ("echo pwned",))


def _pickle_that_runs_code() -> bytes:
    import io

    import torch

    buffer = io.BytesIO()
    torch.save({"module.model.fc1.weight": _RunsCode()}, buffer)
    return buffer.getvalue()


GARBAGE = b"\x00garbage, not a weights file"


@pytest.mark.parametrize(
    "broken,content,needles",
    [
        (
            "model-00001-of-00002.safetensors",
            GARBAGE,
            ["model-00001-of-00002.safetensors", "not a readable safetensors shard"],
        ),
        ("action_head--100_checkpoint.pt", GARBAGE, ["action_head--100_checkpoint.pt", "not a readable PyTorch"]),
        # issue 21: what the refused pickle tried to load, not torch's advice to retry with weights_only=False
        (
            "action_head--100_checkpoint.pt",
            _pickle_that_runs_code,
            ["action_head--100_checkpoint.pt", "it holds a pickled posix.system", "refuses: tensors only"],
        ),
        ("model.safetensors.index.json", b"[]", ["model.safetensors.index.json: holds a JSON list"]),
        ("model.safetensors.index.json", b'{"metadata": {}}', ["model.safetensors.index.json: has no weight_map"]),
        ("config.json", b'{"text_config": ', ["snapshot/config.json: not valid JSON"]),
        ("dataset_statistics.json", b"{", ["snapshot/dataset_statistics.json: not valid JSON"]),
    ],
)
def test_train_broken_pretrained_snapshot(snapshot, tmp_path, broken, content, needles):
    copy = tmp_path / "snapshot"
    copy.mkdir()
    for f in snapshot.iterdir():
        (copy / f.name).write_bytes(f.read_bytes())
    (copy / broken).write_bytes(content() if callable(content) else content)
    argv = ["cpu", *SMALL_RUN, f"policy.pretrained={copy}", f"out_dir={tmp_path / 'run'}"]
    _one_line(train_main, argv, "error: ", *needles)
    assert not (tmp_path / "run").exists()


def _fresh_process(cwd, module, *args):
    """python -m <module> <args> in a new interpreter: (exit code, its non-blank stderr lines, stderr)."""
    out = subprocess.run([sys.executable, "-m", module, *args], cwd=cwd, capture_output=True, text=True, timeout=120)
    return out.returncode, [x for x in out.stderr.splitlines() if x.strip()], out.stderr


def test_train_errors_are_one_line_in_a_fresh_process_and_debug_shows_the_traceback(tmp_path):
    def cli(*args):
        return _fresh_process(tmp_path, "train.cli.train", *args)

    rc, lines, err = cli("cpu", "out_dir=r", "env.render=3")
    assert rc == 1 and lines == ["error: config env.render=3 is invalid: must be a bool"], err
    rc, lines, err = cli("cpu", "out_dir=r", "--bogus")
    assert rc == 2 and len(lines) == 1 and "unrecognized arguments: --bogus" in lines[0], err
    rc, lines, err = cli("cpu", "out_dir=r", "env.render=3", "--debug")
    assert rc == 1 and "Traceback" in err and "ConfigError" in err
    assert not (tmp_path / "r").exists()


# ------------------------------------------------------------------------------------- mjx-cdpr-eval


@pytest.fixture
def run_without_checkpoints(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps(load_config("cpu", [f"out_dir={run}"]).to_dict()))
    return run


def test_eval_of_a_run_without_checkpoints(run_without_checkpoints, tmp_path):
    run = run_without_checkpoints
    _one_line(eval_main, ["--run", str(run)], f"--run {run}: no checkpoints/", "train it first", "--policy oracle")
    (run / "checkpoints").mkdir()
    _one_line(eval_main, ["--run", str(run)], "no loadable best checkpoint", "valid: best, latest", "none saved")


def test_eval_checkpoint_names(run_without_checkpoints):
    run = run_without_checkpoints
    saver = ckpt.Checkpointer(run / "checkpoints", keep=2)
    saver.save(3, {"w": jnp.ones(2)}, (), {"update": 3})
    saver.close()
    _one_line(eval_main, ["--run", str(run), "--checkpoint", "newest"], "--checkpoint 'newest' is invalid", "best")
    _one_line(eval_main, ["--run", str(run), "--checkpoint", "9"], "no loadable step 9", "a saved step (3)")
    _one_line(
        eval_main,
        ["--run", str(run), "--checkpoint", "3", "--video", "move sideways"],
        "unknown instruction 'move sideways'",
        "move left",
    )


def test_eval_bad_run_folders_and_values(tmp_path, run_without_checkpoints, capsys):
    _one_line(eval_main, ["--run", str(tmp_path / "missing")], "no config.json", "not a mjx-cdpr-train run")
    (run_without_checkpoints / "config.json").write_text('{"stage": "ppo",')
    _one_line(eval_main, ["--run", str(run_without_checkpoints)], "config.json: not valid JSON")
    (run_without_checkpoints / "config.json").write_text('{"stage": "dpo"}')
    _one_line(eval_main, ["--run", str(run_without_checkpoints)], "stage='dpo' is invalid", "'ppo', 'grpo'")
    _argparse_line(eval_main, ["--run", "x", "--directions", "-1"], capsys, "argument --directions: -1 is invalid")
    _one_line(eval_main, ["--table", str(tmp_path / "nope")], "--table", "no eval/test.json")
    _one_line(eval_main, ["--table", "a", "b", "c"], "--table takes PPO_RUN [PPO_GRPO_RUN], got 3")
    _argparse_line(eval_main, ["--split", "train"], capsys, "mjx-cdpr-eval: error:", "invalid choice: 'train'")
    _argparse_line(eval_main, ["--directions", "many"], capsys, "invalid int value: 'many'")


def test_eval_overrides_and_flags_in_any_order():
    args = eval_parse_args(["--run", "r", "env.camera_size=32", "--split", "val", "eval.seed=3"])
    assert args.overrides == ["env.camera_size=32", "eval.seed=3"] and args.split == "val"


# ------------------------------------------------------------------------------------- mjx-cdpr-bench


def test_bench_bad_inputs_fail_before_any_part_runs(tmp_path, capsys):
    out = ["--out", str(tmp_path / "results")]
    _argparse_line(bench_main, ["--parts", "physics,gpu"], capsys, "unknown ['gpu']", "choose from matmul")
    _argparse_line(bench_main, ["--worlds", "0"], capsys, "--worlds", "expected positive integers")
    _argparse_line(bench_main, ["--image-sizes", "big"], capsys, "expected comma-separated integers")
    _one_line(bench_main, ["--parts", "iteration", "--devices", "1,8", *out], "--devices 1,8", "sees 4 device")
    _one_line(
        bench_main,
        ["--parts", "iteration", "--iteration-configs", "nosuch", *out],
        "--iteration-configs nosuch",
        "not found",
        "'cpu'",
    )
    _one_line(bench_main, ["--parts", "iteration", "ppo.nope=1", *out], "--iteration-configs cpu", "ppo.nope")
    _one_line(bench_main, ["--parts", "matmul", "ppo.lr=1e-4", *out], "apply to the iteration part only")
    (tmp_path / "file").write_text("x")
    _one_line(bench_main, ["--parts", "matmul", "--out", str(tmp_path / "file")], "--out", "is a file")
    assert not (tmp_path / "results").exists()  # nothing measured, nothing written


def test_bench_combine_bad_files(tmp_path):
    _one_line(bench_main, ["--combine", str(tmp_path / "missing.json")], "--combine", "missing.json: no such file")
    (tmp_path / "bad.json").write_text("{not json")
    _one_line(bench_main, ["--combine", str(tmp_path / "bad.json")], "bad.json: not a readable JSON file")
    (tmp_path / "other.json").write_text('{"rows": []}')
    _one_line(bench_main, ["--combine", str(tmp_path / "other.json")], "not a mjx-cdpr-bench result file")


def test_bench_errors_are_one_line_in_a_fresh_process(tmp_path):
    rc, lines, err = _fresh_process(tmp_path, "train.cli.bench", "--combine", "missing.json")
    assert rc == 1 and len(lines) == 1 and "missing.json: no such file" in lines[0], err


def test_eval_errors_are_one_line_in_a_fresh_process(tmp_path):
    rc, lines, err = _fresh_process(tmp_path, "train.cli.eval", "--run", "missing")
    assert rc == 1 and lines == ["error: --run missing: no config.json (not a mjx-cdpr-train run directory)"], err
    assert list(tmp_path.iterdir()) == []  # nothing written in the working directory (no missing/eval/)
