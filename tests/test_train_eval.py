"""The validator on scripted policies: oracle (privileged state) near 100%, random near chance."""
import json

import numpy as np

from conftest import TRAIN_ENV_FACTORY, train_test_config
from train.evaluate import evaluate_run, main as eval_main


def test_validator_counts_oracle_and_random(ppo_run, tmp_path):
    cfg = train_test_config(tmp_path / "unused")
    oracle = evaluate_run(cfg, None, tmp_path / "oracle", policy_kind="oracle", directions=4, per_object=1,
                          batch_size=12, base_env_factory=TRAIN_ENV_FACTORY)
    table = oracle["per_instruction"]
    assert len(table) == 12 and table["move left"]["episodes"] == 4 and table["move to apple"]["episodes"] == 1
    assert oracle["direction_mean"] >= 90.0, table
    assert oracle["move_to_object"]["rate"] >= 75.0, table
    rand = evaluate_run(cfg, None, tmp_path / "random", policy_kind="random", directions=4, per_object=1,
                        batch_size=12, base_env_factory=TRAIN_ENV_FACTORY)
    assert rand["direction_mean"] <= 30.0, rand["per_instruction"]
    for out in (tmp_path / "oracle", tmp_path / "random"):
        report = json.loads((out / "eval.json").read_text())
        assert report["paper"]["ppo->grpo"]["move left"] == 52.0
        md = (out / "eval.md").read_text()
        assert "| Move left |" in md and "Four-direction mean" in md and "Move to <object>" in md


def test_validator_cli_on_a_trained_run(ppo_run, tmp_path):
    out = tmp_path / "eval"
    report = eval_main(["--run", ppo_run["run_dir"], "--checkpoint", "latest", "--directions", "2",
                        "--per-object", "0", "--videos", "0", "--batch-size", "8", "--out", str(out)])
    assert set(report["per_instruction"]) == {"move left", "move right", "move forward", "move backward"}
    assert all(v["episodes"] == 2 for v in report["per_instruction"].values())
    assert 0.0 <= report["direction_mean"] <= 100.0
    assert (out / "eval.md").exists() and (out / "eval.json").exists()
    assert (out / "learning_curve.png").stat().st_size > 1000
