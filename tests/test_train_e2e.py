"""The shared tiny PPO run (conftest.py `ppo_run`: the real env, impl="warp" as every shipped recipe, no
rendering) and everything read from it: its outputs and learning, kill and resume, checkpoints, the GRPO
continuation, and the validator on scripted policies (oracle (privileged state) near 100%, random near chance),
its CLI, videos and Table 1. One file, so that pytest-xdist runs it on one worker and the run is trained once."""

import json
import pathlib
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import TRAIN_ENV_FACTORY, assert_records_match, train_test_config
from train_pointmass import PointMassEnv

from train.cli.eval import main as eval_main
from train.eval.evaluate import evaluate_run
from train.run import checkpoint as ckpt
from train.run.loop import fit, init_from_checkpoint
from train.run.metrics import read_metrics


class _OneDirection(PointMassEnv):
    """The stand-in env with every episode told "move right": a constant push earns the return, so a few PPO
    updates must raise it (the four directions need instruction conditioning, which takes far more updates)."""

    def reset(self, rng, stream=None, observe=True):
        return self.reset_with(rng, 1, stream)


def _returns(tmp_path, seed: int, lr: float) -> list[float]:
    cfg = train_test_config(
        tmp_path / f"seed{seed}-lr{lr:g}",
        seed=seed,
        num_updates=6,
        num_worlds=16,
        policy={"seed": seed, "overrides": {"log_std_init": -0.5}},
        ppo={"lr": lr, "epochs": 2, "minibatches": 2, "ent_coef": 0.0},
        checkpoint={"every": 100, "keep": 1},
        log={"tensorboard": False},
    )
    records = fit(cfg, resume=False, quiet=True, base_env_factory=_OneDirection, final_eval=False)["records"]
    return [r["episode_return"] for r in records]


def test_ppo_run_improves_mean_return(ppo_run, tmp_path):
    """Two seeds of PPO raise the return; the same run with lr ~ 0 (the control: same seed, same rollouts'
    randomness) does not. The learning runs are on the stand-in env; the shared real-env run is checked for its
    outputs and a finite, non-falling return."""
    records = ppo_run["records"]
    assert len(records) == 4
    assert all(np.isfinite(r["loss"]) for r in records)
    first, last = records[0]["episode_return"], np.mean([r["episode_return"] for r in records[-2:]])
    assert last > first, [r["episode_return"] for r in records]
    run = pathlib.Path(ppo_run["run_dir"])
    lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert [x["update"] for x in lines] == [0, 1, 2, 3]
    assert list((run / "tensorboard").iterdir())
    assert sorted(int(p.name) for p in (run / "checkpoints" / "latest").iterdir() if p.name.isdigit()) == [2, 3]

    curves = {(seed, lr): _returns(tmp_path, seed, lr) for seed, lr in ((0, 2e-3), (1, 2e-3), (0, 1e-12))}
    gain = {key: np.mean(returns[-2:]) - returns[0] for key, returns in curves.items()}
    for seed in (0, 1):
        assert gain[seed, 2e-3] > 1.0, curves  # from ~0 (random pushes) to most of the 2.5 progress reward
    assert abs(gain[0, 1e-12]) < 0.25 * gain[0, 2e-3], curves
    assert curves[0, 1e-12][0] == pytest.approx(curves[0, 2e-3][0])  # same first rollout: only learning differs


def test_kill_and_resume_reproduces_the_uninterrupted_run(ppo_run, tmp_path, monkeypatch):
    """Killed inside update 1's save (its files written, not yet renamed into place: a `*.orbax-checkpoint-tmp*`
    folder is all it leaves, and update 1's metrics line is already written), resumed: the half-written save is
    skipped, update 1 is redone, and updates 0-3 match the uninterrupted run. Reuses the shared run's compiled
    Trainer; its in-memory params are scrambled before resuming, so only the checkpoint can carry the state over.
    (tests/test_soak.py kills real processes with SIGKILL at random points, mid-save included.)"""
    from orbax.checkpoint._src.handlers import composite_checkpoint_handler as composite

    cfg = train_test_config(tmp_path / "run")
    trainer = ppo_run["trainer"]
    finalize, saves = composite.CompositeCheckpointHandler.finalize, []

    def killed_in_the_second_save(self, directory):
        saves.append(directory)
        if len(saves) == 2:
            raise KeyboardInterrupt("simulated kill mid-save")
        return finalize(self, directory)

    monkeypatch.setattr(composite.CompositeCheckpointHandler, "finalize", killed_in_the_second_save)
    with pytest.raises(KeyboardInterrupt):
        fit(cfg, resume=False, quiet=True, trainer=trainer, final_eval=False)
    monkeypatch.setattr(composite.CompositeCheckpointHandler, "finalize", finalize)
    latest = tmp_path / "run" / "checkpoints" / "latest"
    assert [p.name for p in latest.iterdir() if p.name.isdigit()] == ["0"], list(latest.iterdir())
    assert list(latest.glob("1.orbax-checkpoint-tmp*")) and len(read_metrics(tmp_path / "run")) == 2
    trainer.set_trainable(jax.tree.map(lambda x: x + 1.0, trainer.trainable))
    with pytest.warns(RuntimeWarning, match="half-written"):
        resumed = fit(cfg, resume=True, quiet=True, trainer=trainer, final_eval=False)
    assert resumed["start"] == 1
    got = read_metrics(tmp_path / "run")
    assert [r["update"] for r in got] == [0, 1, 2, 3]
    assert_records_match(ppo_run["records"], got, rtol=1e-5, atol=1e-6)


def test_unreadable_checkpoint_is_moved_aside_and_cannot_block_later_saves(ppo_run, tmp_path):
    """A half-written save is skipped; an unreadable newest save is moved to checkpoints/unreadable/ (left in
    place, orbax would silently refuse every later save at or below its step) and its step saves again."""
    source = pathlib.Path(ppo_run["run_dir"]) / "checkpoints"
    shutil.copytree(source, tmp_path / "checkpoints")
    latest = tmp_path / "checkpoints" / "latest"
    (latest / "4.orbax-checkpoint-tmp-1234567").mkdir()  # a save killed before its rename
    (latest / "4.orbax-checkpoint-tmp-1234567" / "partial").write_bytes(b"\0" * 10)
    for f in (latest / "3").rglob("*"):  # newest finished save made unreadable
        if f.is_file() and "params" in f.parts:
            f.write_bytes(b"garbage")
    trainer = ppo_run["trainer"]
    with pytest.warns(RuntimeWarning) as caught:
        restored = ckpt.restore_latest(tmp_path / "checkpoints", trainer.trainable, trainer.opt_state)
    messages = " ".join(str(w.message) for w in caught)
    assert "half-written" in messages and "unreadable" in messages and "moved" in messages
    assert restored is not None and restored[0] == 2
    assert not (latest / "3").exists() and list((tmp_path / "checkpoints" / "unreadable").glob("latest-3-*"))
    saver = ckpt.Checkpointer(tmp_path / "checkpoints", keep=3)
    saver.save(3, restored[1], restored[2], {"update": 3})  # raises CheckpointError if orbax dropped it
    saver.close()
    assert ckpt.load_params(tmp_path / "checkpoints")[1]["update"] == 3


def test_a_dropped_save_is_an_error(ppo_run, tmp_path):
    """orbax refuses a step at or below one on disk without raising: the Checkpointer must."""
    saver = ckpt.Checkpointer(tmp_path / "checkpoints", keep=3)
    trainer = ppo_run["trainer"]
    saver.save(5, trainer.trainable, trainer.opt_state, {})
    with pytest.raises(ckpt.CheckpointError, match="update 4 was not written"):
        saver.save(4, trainer.trainable, trainer.opt_state, {})
    saver.close()


def test_grpo_continues_from_the_ppo_checkpoint(ppo_run, tmp_path):
    from train.run.trainer import Trainer

    """Loads the real-env PPO checkpoint into a GRPO trainer (stand-in env for the GRPO update itself)."""
    cfg = train_test_config(tmp_path / "grpo", stage="grpo", num_updates=1, grpo={"mode": "step"})
    trainer = Trainer(cfg, base_env_factory=PointMassEnv)
    fresh = jax.device_get(ckpt.flat_params(trainer.trainable))
    init_from_checkpoint(trainer, ppo_run["run_dir"])
    loaded = jax.device_get(ckpt.flat_params(trainer.trainable))
    saved, _ = ckpt.load_params(pathlib.Path(ppo_run["run_dir"]) / "checkpoints")
    assert not any(k.startswith("value_head") for k in loaded)  # GRPO has no value head
    assert set(loaded) <= set(saved)
    for name in loaded:  # nothing re-initialised
        np.testing.assert_array_equal(loaded[name], np.asarray(saved[name]), err_msg=name)
    assert any(not np.array_equal(fresh[n], loaded[n]) for n in loaded)
    metrics = trainer.step(0)
    assert np.isfinite(metrics["loss"]) and metrics["episodes"] > 0
    after = jax.device_get(ckpt.flat_params(trainer.trainable))
    moved = sum(float(np.abs(after[n] - loaded[n]).sum()) for n in loaded)
    from_fresh = sum(float(np.abs(after[n] - fresh[n]).sum()) for n in loaded)
    assert 0 < moved < from_fresh


def test_group_resets_and_branches_are_bit_identical(ppo_run):
    """Real env: episode groups (same key + instruction) reset identically; step-group branches are
    bit-identical copies of each world's state."""
    env = ppo_run["trainer"].env
    n = env.num_worlds
    keys = jnp.repeat(jax.random.split(jax.random.PRNGKey(5), n // 2), 2, axis=0)
    instructions = jnp.repeat(jnp.arange(n // 2) % 4, 2)
    state = jax.jit(env.reset_with)(keys, instructions)
    leaves = jax.tree.leaves(state)
    per_world = [i for i, leaf in enumerate(leaves) if np.ndim(leaf) and np.shape(leaf)[0] == n]
    assert len(per_world) > 0.9 * len(leaves)  # MJX-Warp's few shared buffers (contacts, counters) aside
    for i in per_world:
        np.testing.assert_array_equal(np.asarray(leaves[i])[0::2], np.asarray(leaves[i])[1::2])
    copies = jax.tree.leaves(env.branch(state, 3))
    for i in per_world:
        grouped = np.asarray(copies[i]).reshape((n, 3) + np.shape(leaves[i])[1:])
        for g in range(3):
            np.testing.assert_array_equal(grouped[:, g], np.asarray(leaves[i]))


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
    # per-episode outcomes beside each table, the same counts, paired by scene across policies
    from train.eval.paired import compare, read_episodes

    episodes = {name: read_episodes(tmp_path / name / "test_episodes.csv") for name in ("oracle", "random")}
    for name, report in (("oracle", oracle), ("random", rand)):
        rows = episodes[name]
        for instruction, row in report["per_instruction"].items():
            mine = rows["instruction"] == instruction
            assert int(rows["first_passage"][mine].sum()) == row["successes"], (name, instruction)
            assert int(rows["at_end"][mine].sum()) == row["final"]["successes"], (name, instruction)
    paired = compare(episodes["oracle"], episodes["random"], "first_passage")
    assert paired["episodes"] == 8 and paired["only_a"] - paired["only_b"] == round(
        (oracle["move_to_object"]["rate"] - rand["move_to_object"]["rate"]) * 8 / 100
    )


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


def test_restore_run_gives_the_saved_checkpoint(ppo_run):
    """train.run.trainer.restore_run (what bench/stop_traces.py and bench/direction_reach.py load): the run's config
    and the named save's trained weights, not a freshly built policy's."""
    from train.run.checkpoint import flat_params, load_selected
    from train.run.trainer import restore_run

    cfg, agent, params, meta = restore_run(ppo_run["run_dir"], "latest")
    flat, want = load_selected(ppo_run["run_dir"], "latest")
    assert cfg.stage == "ppo" and meta["update"] == want["update"]
    got = flat_params(params[0])
    assert set(got) == set(flat)
    assert all(np.array_equal(np.asarray(got[k]), np.asarray(flat[k])) for k in flat)
