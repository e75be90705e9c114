"""The validator on scripted policies (real env): oracle (privileged state) near 100%, random near chance."""

import json
import pathlib

from conftest import TRAIN_ENV_FACTORY, train_test_config

from train.cli.eval import main as eval_main
from train.eval.evaluate import evaluate_run
from train.run.metrics import read_metrics

COUNTS = dict(directions=4, per_object=1, batch_size=12)  # 4 x 4 + 8 x 1 = 24 episodes, two batches


def test_validator_counts_oracle_and_random(ppo_run, tmp_path):
    cfg = train_test_config(tmp_path / "unused")
    records = read_metrics(ppo_run["run_dir"])
    oracle = evaluate_run(
        cfg,
        None,
        tmp_path / "oracle",
        policy_kind="oracle",
        records=records,
        base_env_factory=TRAIN_ENV_FACTORY,
        **COUNTS,
    )
    table = oracle["per_instruction"]
    assert len(table) == 12 and table["move left"]["episodes"] == 4 and table["move to apple"]["episodes"] == 1
    assert oracle["direction_mean"] >= 90.0, table
    assert oracle["move_to_object"]["rate"] >= 75.0, table
    rand = evaluate_run(
        cfg, None, tmp_path / "random", policy_kind="random", base_env_factory=TRAIN_ENV_FACTORY, **COUNTS
    )
    assert rand["direction_mean"] <= 30.0, rand["per_instruction"]
    assert rand["move_to_object"]["rate"] <= 40.0, rand["per_instruction"]
    for out, report in ((tmp_path / "oracle", oracle), (tmp_path / "random", rand)):
        assert json.loads((out / "test.json").read_text())["per_instruction"] == report["per_instruction"]
        lo, hi = report["per_instruction"]["move left"]["ci95"]
        assert lo <= report["per_instruction"]["move left"]["rate"] <= hi
        md = (out / "test.md").read_text()
        assert "| Move left |" in md and "Four-direction mean" in md and "Move to <object>" in md
    # every table reads its rates against the stay-put and random policies on the same scenes
    assert set(oracle["baselines"]) == {"stay", "random"} and rand["baselines"] is None
    assert oracle["baselines"]["random"]["per_instruction"] == rand["per_instruction"]
    assert "Against baselines on the same scenes" in (tmp_path / "oracle" / "test.md").read_text()
    assert (tmp_path / "oracle" / "learning_curve.png").stat().st_size > 1000


def test_validator_cli_writes_its_outputs(ppo_run, tmp_path):
    out = tmp_path / "eval"
    status = eval_main(
        [
            "--run",
            ppo_run["run_dir"],
            "--policy",
            "oracle",
            "--directions",
            "4",
            "--per-object",
            "1",
            "--videos",
            "0",
            "--batch-size",
            "12",
            "--no-baselines",  # the baselines' outputs: test_validator_counts_oracle_and_random
            "--out",
            str(out),
        ]
    )
    assert status == 0  # console scripts exit with main()'s return value
    report = json.loads((out / "test.json").read_text())
    assert sum(v["episodes"] for v in report["per_instruction"].values()) == 24
    for name in ("test.md", "test.json", "learning_curve.png"):
        assert (out / name).exists(), name


def test_eval_names_the_checkpoint_it_loaded_not_the_one_asked_for(ppo_run, tmp_path):
    """Catches the report saying "best" when nothing was validated and --checkpoint best fell back to latest."""
    import shutil

    run = tmp_path / "run"
    shutil.copytree(ppo_run["run_dir"], run)
    shutil.rmtree(run / "checkpoints" / "best")
    (run / "checkpoints" / "best").mkdir()  # what a run with eval.every = 0 leaves
    args = ["--run", str(run), "--directions", "1", "--per-object", "0", "--videos", "0", "--batch-size", "4"]
    args.append("--no-baselines")
    assert eval_main([*args, "--checkpoint", "best", "--out", str(tmp_path / "eval")]) == 0
    report = json.loads((tmp_path / "eval" / "test.json").read_text())
    assert report["checkpoint"].startswith("latest (update ")


def test_validator_videos_of_the_learned_policy(ppo_run, tmp_path):
    """write_videos: one mp4 per instruction and episode, both views side by side, one env compile for all."""
    import imageio.v2 as imageio

    from mjx_cdpr import video
    from train.eval.evaluate import write_videos

    trainer = ppo_run["trainer"]
    env_cfg = trainer.env_cfg.replace(camera_size=24, episode_decisions=1)
    video._one_world_env.cache_clear()
    written = write_videos(
        tmp_path,
        env_cfg,
        trainer.env.instructions[:2],
        trainer.agent,
        (trainer.trainable, trainer.frozen),
        count=2,
        seed=0,
    )
    assert [pathlib.Path(p).name for p in written] == [
        "move_left_0.mp4",
        "move_left_1.mp4",
        "move_right_0.mp4",
        "move_right_1.mp4",
    ]
    frames = [[frame for frame in imageio.get_reader(p)] for p in written]  # (list() asks len(): inf)
    assert all(len(f) > 1 and f[0].shape == (24, 48, 3) for f in frames)
    assert any(not (a[0] == b[0]).all() for a, b in zip(frames, frames[1:]))  # different scenes
    assert video._one_world_env.cache_info().misses == 1


def test_table1_from_a_ppo_run_and_its_grpo_continuation(ppo_run, tmp_path):
    """Two small real runs: the PPO run's test table and a GRPO run started from it (stand-in env) give one
    Table 1 whose sources name each checkpoint and what GRPO started from."""
    from train_pointmass import PointMassEnv

    from train.eval.evaluate import write_table1
    from train.run.loop import fit

    cfg = train_test_config(tmp_path / "grpo", stage="grpo", num_updates=1, grpo={"mode": "step"})
    grpo = fit(cfg, resume=False, quiet=True, init_from=ppo_run["run_dir"], base_env_factory=PointMassEnv)
    assert grpo["test"]["init_from"].startswith(str(pathlib.Path(ppo_run["run_dir"]).absolute()))
    table = write_table1(ppo_run["run_dir"], grpo["run_dir"], tmp_path / "table")
    rows = {r["instruction"]: r for r in table["rows"]}
    for stage in ("ppo", "ppo->grpo"):
        cell = rows["move left"][stage]
        assert cell["episodes"] == 2 and cell["ci95"][0] <= cell["rate"] <= cell["ci95"][1]
    assert table["sources"]["ppo"]["checkpoint"].startswith("latest (update 3")
    assert table["sources"]["ppo->grpo"]["init_from"] == grpo["test"]["init_from"]
    assert not table["paper_setting"]  # blank images + proprio: the paper's columns stay out
    md = (tmp_path / "table" / "table1.md").read_text()
    assert "| Move left |" in md and "paper PPO" not in md
