"""End-to-end trainer tests on the real env (impl="warp", as every shipped recipe; no rendering) and the tiny policy."""

import json
import pathlib
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_records_match, train_test_config
from train_pointmass import PointMassEnv

from train.cli.curves import main as metrics_log_main
from train.cli.train import main
from train.run import checkpoint as ckpt
from train.run.config import ConfigError
from train.run.loop import fit, init_from_checkpoint
from train.run.metrics import curve_mismatches, largest_differences, read_metrics
from train.run.sharding import make_mesh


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


def test_warp_rendering_trainer_smoke(tmp_path):
    """What every shipped GPU config runs: impl="warp" with both cameras rendered. One PPO update, then one
    GRPO step-group update from its checkpoint, at tiny sizes (16 px, 4 worlds, the tiny policy), one world on
    each of the 4 forced devices: the real env's sharded path."""
    env, mesh = {"impl": "warp", "render": True, "camera_size": 16}, {"devices": 4}
    ppo_cfg = train_test_config(
        tmp_path / "ppo", num_updates=1, num_worlds=4, env=env, mesh=mesh, log={"tensorboard": False}
    )
    (record,) = fit(ppo_cfg, resume=False, quiet=True, final_eval=False)["records"]
    assert np.isfinite(record["loss"]) and record["nan_actions"] == 0, record
    ppo_flat, meta = ckpt.load_params(tmp_path / "ppo")
    assert meta["render"] is True and meta["camera_size"] == 16

    grpo_cfg = train_test_config(
        tmp_path / "grpo",
        stage="grpo",
        num_updates=1,
        num_worlds=4,
        env=dict(env, instructions="all"),
        mesh=mesh,
        grpo={"mode": "step", "group_size": 2, "epochs": 1, "minibatches": 2},
        log={"tensorboard": False},
    )
    result = fit(grpo_cfg, init_from=tmp_path / "ppo", resume=False, quiet=True, final_eval=False)
    (record,) = result["records"]
    assert np.isfinite(record["loss"]) and record["nan_actions"] == 0, record
    assert record["env_steps"] == 4 * ppo_cfg.decisions_per_update * 2  # worlds x decisions x candidates
    grpo_flat, _ = ckpt.load_params(tmp_path / "grpo")
    assert set(grpo_flat) <= set(ppo_flat)
    assert any(not np.array_equal(grpo_flat[k], ppo_flat[k]) for k in grpo_flat)  # the GRPO update moved it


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


def test_one_and_four_devices_give_the_same_learning_curve(tmp_path):
    """Same global batch on 1 and 4 devices (and 4 with the frozen base FSDP-sharded): the same metrics
    update after update, and the same parameters at the end. On the pure-JAX stand-in env (three more
    compiles of the real env would dominate the suite's time on 2 CPU cores; the rendering smoke test trains
    the real env on the 4-device mesh)."""
    from train.run.trainer import Trainer

    runs = {}
    for name, n, fsdp in (("1 device", 1, False), ("4 devices", 4, False), ("4 devices, fsdp", 4, True)):
        cfg = train_test_config(tmp_path / name, mesh={"devices": n, "fsdp": fsdp})
        trainer = Trainer(cfg, mesh=make_mesh(n), base_env_factory=PointMassEnv)
        if fsdp:
            sharded = [x for x in jax.tree.leaves(trainer.frozen) if not x.sharding.is_fully_replicated]
            assert sharded, "fsdp left every frozen leaf replicated"
            big = max(sharded, key=lambda x: x.size)
            assert {s.data.size for s in big.addressable_shards} == {big.size // 4}
        fit(cfg, resume=False, quiet=True, trainer=trainer, final_eval=False)
        runs[name] = jax.device_get(ckpt.flat_params(trainer.trainable))
    want = runs["1 device"]
    for name in ("4 devices", "4 devices, fsdp"):
        assert runs[name].keys() == want.keys()
        for key in want:
            np.testing.assert_allclose(runs[name][key], want[key], rtol=5e-4, atol=5e-6, err_msg=f"{name}: {key}")
    assert (
        curve_mismatches(
            tmp_path / "1 device", [tmp_path / "4 devices", tmp_path / "4 devices, fsdp"], rtol=2e-3, atol=1e-6
        )
        == []
    )
    assert len(read_metrics(tmp_path / "4 devices, fsdp")) == cfg.num_updates


def test_trainer_trains_the_pretrained_snapshot(tmp_path):
    """policy.pretrained (a local HF-layout snapshot): the trainer's base and action head are the snapshot's,
    its tokenizer tokenises the prompts, the value head is fresh, and the loaded run trains."""
    from flax import nnx
    from test_policy_import import write_snapshot

    from policies import OpenVLAOFT
    from policies.weights import export_state_dict
    from train.run.trainer import Trainer, policy_config

    plain = train_test_config(tmp_path / "run", num_updates=1)
    pcfg = policy_config(plain, plain.env, value_head=True)
    source = OpenVLAOFT(pcfg, rngs=nnx.Rngs(11))
    write_snapshot(str(tmp_path / "snapshot"), source, pcfg)
    cfg = train_test_config(tmp_path / "run", num_updates=1, policy={"pretrained": str(tmp_path / "snapshot")})
    trainer = Trainer(cfg, base_env_factory=PointMassEnv)
    loaded = export_state_dict(trainer.agent.model((trainer.trainable, trainer.frozen)))
    want = export_state_dict(source, groups=("base", "action_head", "proprio_projector"))
    for name, value in want.items():
        np.testing.assert_array_equal(np.asarray(loaded[name]), value, err_msg=name)
    fresh = export_state_dict(OpenVLAOFT(pcfg, rngs=nnx.Rngs(0)), groups=("base",))
    assert any(not np.array_equal(fresh[n], want[n]) for n in want if n in fresh)  # not the random init
    reference = Trainer(plain, base_env_factory=PointMassEnv)
    np.testing.assert_array_equal(trainer.agent.token_table, reference.agent.token_table)
    before = jax.device_get(ckpt.flat_params(trainer.trainable))
    metrics = trainer.step(0)
    assert np.isfinite(metrics["loss"])
    after = jax.device_get(ckpt.flat_params(trainer.trainable))
    assert any(not np.array_equal(before[n], after[n]) for n in before)


def test_policy_folders_fail_fast(tmp_path):
    from train.run.trainer import Trainer

    with pytest.raises(ConfigError, match="policy.pretrained"):
        train_test_config(tmp_path / "run", policy={"pretrained": str(tmp_path / "no-such-snapshot")})
    with pytest.raises(ConfigError, match="policy.tokenizer"):
        train_test_config(tmp_path / "run", policy={"pretrained": str(tmp_path), "tokenizer": str(tmp_path)})
    with pytest.raises(ConfigError, match="no built-in tokenizer: set policy.pretrained"):
        Trainer(
            train_test_config(tmp_path / "run", policy={"name": "openvla-7b", "overrides": {}}),
            base_env_factory=PointMassEnv,
        )


def test_curve_comparison_flags_a_differing_run(tmp_path):
    for name, returns in (("a", [0.1, 0.5]), ("b", [0.1, 0.5 + 1e-7]), ("c", [0.1, 0.6])):
        (tmp_path / name).mkdir()
        (tmp_path / name / "metrics.jsonl").write_text(
            "".join(
                json.dumps({"update": u, "episode_return": r, "sps": 10.0 * u}) + "\n" for u, r in enumerate(returns)
            )
        )
    assert curve_mismatches(tmp_path / "a", [tmp_path / "b"]) == []
    (problem,) = curve_mismatches(tmp_path / "a", [tmp_path / "b", tmp_path / "c"])
    assert "update 1 episode_return" in problem and str(tmp_path / "c") in problem
    assert largest_differences(tmp_path / "a", tmp_path / "c") == {"episode_return": pytest.approx(0.2)}
    assert metrics_log_main([str(tmp_path / "a"), str(tmp_path / "c")]) == 1
    with pytest.raises(SystemExit):
        metrics_log_main([str(tmp_path / "a"), str(tmp_path / "missing")])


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


def test_cli_fails_fast_on_bad_input(tmp_path, capsys):
    with pytest.raises(SystemExit, match="--init-from .*no such directory"):
        main(["cpu", "--init-from", str(tmp_path / "missing")])
    with pytest.raises(SystemExit, match="ppo.lr"):
        main(["cpu", "ppo.lr=-1", f"out_dir={tmp_path / 'x'}"])
    with pytest.raises(SystemExit, match="unknown config key"):
        main(["cpu", "ppo.nope=1", f"out_dir={tmp_path / 'x'}"])
    with pytest.raises(SystemExit, match="--init-from"):
        main(["gpu_grpo", "env.impl=jax", "env.render=false", "num_worlds=8", f"out_dir={tmp_path / 'g'}"])
