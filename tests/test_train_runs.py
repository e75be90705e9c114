"""Trainer runs of their own (not the shared PPO run): the rendering smoke test on the 4-device mesh, one vs four
devices, the pretrained snapshot, bad policy folders and CLI input, the curve comparison."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import train_test_config
from train_pointmass import PointMassEnv

from train.cli.curves import main as metrics_log_main
from train.cli.train import main
from train.run import checkpoint as ckpt
from train.run.config import ConfigError
from train.run.loop import fit
from train.run.metrics import curve_mismatches, largest_differences, read_metrics
from train.run.sharding import make_mesh


def test_warp_rendering_trainer_smoke(tmp_path):
    """What every shipped GPU config runs: impl="warp" with both cameras rendered. One PPO update, then one
    GRPO step-group update from its checkpoint, at tiny sizes (16 px, 4 worlds, the tiny policy), one world on
    each of the 4 forced devices: the real env's sharded path.
    Over 60 s (2-core CPU, cold caches): two programs of the pixel policy, PPO's update and GRPO's (about 60 s of
    XLA compile), and where the run is the first to render, MJX-Warp compiles its renderer's kernels (about 30 s,
    then cached on disk); 16 px, 4 worlds and one update each are the least that renders through every device."""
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


def test_one_and_four_devices_give_the_same_learning_curve(tmp_path):
    """Same global batch on 1 and 4 devices (and 4 with the frozen base FSDP-sharded): the same metrics
    update after update, and the same parameters at the end. On the pure-JAX stand-in env (three more
    compiles of the real env would dominate the suite's time on 2 CPU cores; the rendering smoke test trains
    the real env on the 4-device mesh). About 60 s: three trainers, one compile each, are what it compares."""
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


def test_cli_fails_fast_on_bad_input(tmp_path, capsys):
    with pytest.raises(SystemExit, match="--init-from .*no such directory"):
        main(["cpu", "--init-from", str(tmp_path / "missing")])
    with pytest.raises(SystemExit, match="ppo.lr"):
        main(["cpu", "ppo.lr=-1", f"out_dir={tmp_path / 'x'}"])
    with pytest.raises(SystemExit, match="unknown config key"):
        main(["cpu", "ppo.nope=1", f"out_dir={tmp_path / 'x'}"])
    with pytest.raises(SystemExit, match="--init-from"):
        main(["gpu_grpo", "env.impl=jax", "env.render=false", "num_worlds=8", f"out_dir={tmp_path / 'g'}"])


def test_every_seed_runs_the_same_compiled_update(tmp_path):
    """Catches the training seed compiled into the update program as a constant: each seed of a sweep (and each
    seed of tests/test_train_e2e.py's learning check) would compile its own, minutes each on a GPU."""
    from train.run.trainer import Trainer

    programs = []
    for seed in (0, 1):
        trainer = Trainer(train_test_config(tmp_path / str(seed), seed=seed), base_env_factory=PointMassEnv)
        key, update = trainer.update_key(0), jnp.int32(0)
        args = (trainer.trainable, trainer.opt_state, trainer.frozen, trainer.ref_trainable, key, update)
        programs.append(trainer._step.lower(*args).as_text())
    assert programs[0] == programs[1]
