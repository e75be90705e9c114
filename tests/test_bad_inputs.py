"""Issue 21, item 5: the bad inputs that still ended in a traceback or a vague line, across the four commands
(mjx-cdpr-train, -eval, -export, -bench). Each must give one line that names the input (and what is allowed),
exit with status 1 (SystemExit with the message) and leave every file as it was. In-process through each CLI's
main, in a scratch working directory; the run folders they point at are small hand-made ones, so every case
fails before a model is built or anything is compiled."""

import json
import pathlib

import pytest
from conftest import assert_refused

from train.cli.bench import main as bench_main
from train.cli.eval import main as eval_main
from train.cli.export import main as export_main
from train.cli.train import main as train_main
from train.run.config import load_config
from train.run.rundir import MARKER

# Fast to refuse: the pure-JAX physics and eight worlds.
SMALL = ["env.impl=jax", "num_worlds=8", "decisions_per_update=4", "ppo.minibatches=2"]


def _run(folder: pathlib.Path, metrics: str | None = None) -> pathlib.Path:
    """A mjx-cdpr-train run folder (marker, config.json, checkpoints/), with `metrics` as its metrics.jsonl."""
    (folder / "checkpoints").mkdir(parents=True)
    (folder / MARKER).touch()
    (folder / "config.json").write_text(json.dumps(load_config("cpu", [*SMALL, f"out_dir={folder}"]).to_dict()))
    if metrics is not None:
        (folder / "metrics.jsonl").write_text(metrics)
    return folder


def _snapshot(folder: pathlib.Path, index: str, config: str = "{}") -> pathlib.Path:
    """A policy.pretrained folder whose config.json and model.safetensors.index.json hold the given texts."""
    folder.mkdir()
    (folder / "config.json").write_text(config)
    (folder / "model.safetensors.index.json").write_text(index)
    return folder


BAD_METRICS = json.dumps({"update": 0, "success": 0.0}) + "\n[1, 2]\n"


def _cases(tmp: pathlib.Path) -> dict:
    """case -> (main, argv, needles the one line must hold). Writes the bad inputs under `tmp`."""
    (tmp / "bad.yaml").write_text("num_updates: [1,\n")
    (tmp / "itself.yaml").write_text(f"base: {tmp / 'itself.yaml'}\n")
    (tmp / "base_list.yaml").write_text("base: [cpu]\n")
    (tmp / "a_file").write_text("mine")
    out = f"out_dir={tmp / 'new_run'}"
    run = _run(tmp / "run", metrics=BAD_METRICS)
    broken = _run(tmp / "broken_config")
    (broken / "config.json").write_text('{"stage": "ppo",')
    (tmp / "tables" / "eval").mkdir(parents=True)
    (tmp / "tables" / "eval" / "test.json").write_text("[1, 2")
    no_map = _snapshot(tmp / "snap_no_map", '{"metadata": {"total_size": 0}}')
    listed = _snapshot(tmp / "snap_list", "[]")
    bad_config = _snapshot(tmp / "snap_config", '{"weight_map": {}}', config="{not json")

    def train(*argv):
        return train_main, ["cpu", *SMALL, *argv, out]

    return {
        "config YAML syntax": (train_main, [str(tmp / "bad.yaml"), out], ["bad.yaml", "not valid YAML", "line 2"]),
        "bench config YAML syntax": (
            bench_main,
            ["--parts", "iteration", "--iteration-configs", str(tmp / "bad.yaml"), "--out", str(tmp / "bench")],
            ["--iteration-configs", "bad.yaml", "not valid YAML"],
        ),
        "base names itself": (train_main, [str(tmp / "itself.yaml"), out], ["itself.yaml", "inherit from itself"]),
        "base not a string": (
            train_main,
            [str(tmp / "base_list.yaml"), out],
            ["base_list.yaml: base=['cpu'] is invalid", "a config name or a .yaml path"],
        ),
        "snapshot index without weight_map": (
            *train(f"policy.pretrained={no_map}"),
            ["snap_no_map/model.safetensors.index.json", "has no weight_map"],
        ),
        "snapshot index that is a list": (
            *train(f"policy.pretrained={listed}"),
            ["snap_list/model.safetensors.index.json", "holds a JSON list, expected an object"],
        ),
        "snapshot config.json not JSON": (
            *train(f"policy.pretrained={bad_config}"),
            ["snap_config/config.json: not valid JSON"],
        ),
        "llm overrides not a mapping": (
            *train("policy.overrides={llm: 5}"),
            ["llm=5 is invalid", "a mapping of llm fields", "layers"],
        ),
        "negative lora rank": (*train("policy.overrides={lora_rank: -1}"), ["lora_rank=-1 is invalid", "int >= 0"]),
        "zero-layer llm": (*train("policy.overrides={llm: {layers: 0}}"), ["llm.layers=0 is invalid", "int >= 1"]),
        "env pair of one": (
            *train("env.light_intensity_range=[1]"),
            ["light_intensity_range=(1,) is invalid", "a pair of numbers"],
        ),
        "env pair not a sequence": (
            *train("env.light_intensity_range=5"),
            ["light_intensity_range=5 is invalid", "a pair of numbers"],
        ),
        "env number a string": (*train("env.object_xy_bound=wide"), ["object_xy_bound='wide' is invalid", "number"]),
        "train metrics line not an object": (
            train_main,
            ["cpu", *SMALL, f"out_dir={run}"],
            ["run/metrics.jsonl:2", "holds a JSON list, not a record"],
        ),
        "eval metrics line not an object": (
            eval_main,
            ["--run", str(run), "--policy", "oracle"],
            ["run/metrics.jsonl:2", "holds a JSON list, not a record"],
        ),
        "eval --out a file": (
            eval_main,
            ["--run", str(run), "--policy", "oracle", "--out", str(tmp / "a_file")],
            [f"--out {tmp / 'a_file'} is a file, not a folder"],
        ),
        "eval config.json not JSON": (
            eval_main,
            ["--run", str(broken)],
            ["broken_config/config.json: not valid JSON"],
        ),
        "eval table test.json not JSON": (
            eval_main,
            ["--table", str(tmp / "tables"), "--out", str(tmp / "table1")],
            ["tables/eval/test.json: not valid JSON"],
        ),
        "export --out under a file": (
            export_main,
            ["--run", str(run), "--out", str(tmp / "a_file" / "export")],
            [f"--out {tmp / 'a_file' / 'export'} cannot be created", "a_file is a file, not a folder"],
        ),
        "export config.json not JSON": (
            export_main,
            ["--run", str(broken), "--out", str(tmp / "export")],
            ["broken_config/config.json: not valid JSON"],
        ),
        "bench --out under a file": (
            bench_main,
            ["--parts", "matmul", "--out", str(tmp / "a_file" / "bench")],
            ["--out", "cannot be created", "a_file is a file, not a folder"],
        ),
        "bench --out unwritable": (  # /proc/1 refuses even root (a chmod would not stop root)
            bench_main,
            ["--parts", "matmul", "--out", "/proc/1/bench"],
            ["--out /proc/1/bench cannot be written: no write permission on /proc/1"],
        ),
        "bench --tag with a slash": (
            bench_main,
            ["--parts", "matmul", "--tag", "a/b", "--out", str(tmp / "bench")],
            ["--tag 'a/b' is invalid", "no '/'"],
        ),
        # today's code ignored an empty --out: num_updates=0 makes it stop at that instead of training
        "train --out empty": (train_main, ["cpu", "--out", "", "num_updates=0"], ["--out '' is empty"]),
        "eval --out empty": (eval_main, ["--run", str(run), "--policy", "oracle", "--out", ""], ["--out '' is empty"]),
        "bench --out empty": (bench_main, ["--parts", "matmul", "--out", ""], ["--out '' is empty"]),
    }


CASE_IDS = [  # the keys of _cases (pytest needs them before a tmp_path exists; test_every_case_is_swept checks)
    "config YAML syntax",
    "bench config YAML syntax",
    "base names itself",
    "base not a string",
    "snapshot index without weight_map",
    "snapshot index that is a list",
    "snapshot config.json not JSON",
    "llm overrides not a mapping",
    "negative lora rank",
    "zero-layer llm",
    "env pair of one",
    "env pair not a sequence",
    "env number a string",
    "train metrics line not an object",
    "eval metrics line not an object",
    "eval --out a file",
    "eval config.json not JSON",
    "eval table test.json not JSON",
    "export --out under a file",
    "export config.json not JSON",
    "bench --out under a file",
    "bench --out unwritable",
    "bench --tag with a slash",
    "train --out empty",
    "eval --out empty",
    "bench --out empty",
]


@pytest.mark.parametrize("case", CASE_IDS)
def test_bad_input_is_one_line_exit_1_and_nothing_written(tmp_path, monkeypatch, case):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    main, argv, needles = _cases(tmp_path)[case]
    assert_refused(main, argv, tmp_path, *needles)  # the working directory (under tmp_path) included


def test_every_case_is_swept(tmp_path):
    assert sorted(_cases(tmp_path)) == sorted(CASE_IDS)
