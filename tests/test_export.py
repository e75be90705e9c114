"""mjx-cdpr-export: a tiny trained run written in the OpenVLA-OFT layout, read back two ways.

Bugs caught: LoRA adapters dropped instead of merged into the exported base weights; a key, shard or side-file
name the authors' loaders do not find (no `module.` prefix, missing index entries); action statistics that
would re-scale actions the env already takes in [-1, 1]; an export that `policy.pretrained=DIR` cannot load
or loads to other actions; files the PyTorch reference composition (tests/test_policy_parity.py) reads to
other actions than the Flax model; errors that are tracebacks instead of one line with exit status 1 (as the other
commands' errors).
"""

import dataclasses
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import train_test_config
from safetensors import safe_open
from safetensors.numpy import load_file
from train_pointmass import PointMassEnv

from policies.weights import checkpoint_entries, expected_shapes
from train.cli.export import main as export_main
from train.run import export
from train.run.config import TrainConfig
from train.run.trainer import build_policy

torch = pytest.importorskip("torch")
from test_policy_parity import TorchOFT, rel_err  # noqa: E402  (the PyTorch reference composition)

TOL = 1e-5


class _PointMass(PointMassEnv):
    """PointMassEnv with the `nan_actions` metric the trainer's rollout reads (added when absent)."""

    def reset_with(self, *args, **kwargs):
        state = super().reset_with(*args, **kwargs)
        return state.replace(metrics={"nan_actions": jnp.zeros(()), **state.metrics})

    def advance(self, *args, **kwargs):
        state = super().advance(*args, **kwargs)
        return state.replace(metrics={"nan_actions": jnp.zeros(()), **state.metrics})


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One PPO update of the tiny policy on the point-mass env; a large lr so LoRA and heads move visibly."""
    from train.run.loop import fit

    cfg = train_test_config(tmp_path_factory.mktemp("export_run") / "run", num_updates=1, ppo={"lr": 1e-2})
    fit(cfg, resume=False, quiet=True, final_eval=False, base_env_factory=_PointMass)
    return cfg


@pytest.fixture(scope="module")
def trained(run):
    """(model, agent, params, policy config) of the run's checkpoint, as mjx-cdpr-eval builds them."""
    from train.run.checkpoint import load_params, unflat_params

    agent, trainable, frozen, pcfg = build_policy(run, run.env, value_head=True)
    flat, _ = load_params(os.path.join(run.out_dir, "checkpoints"), prefer="latest")
    params = (unflat_params(trainable, flat), frozen)
    return agent.model(params), agent, params, pcfg


@pytest.fixture(scope="module")
def exported(run, tmp_path_factory):
    out = tmp_path_factory.mktemp("exports") / "oft"
    export_main(["--run", run.out_dir, "--checkpoint", "latest", "--out", str(out), "--max-shard-size", "100kB"])
    return out


@pytest.fixture(scope="module")
def obs():
    """All four directions, random proprio (the run renders nothing: the policy sees blank images)."""
    proprio = np.random.default_rng(0).uniform(-0.4, 0.4, (4, 5)).astype(np.float32)
    return {"proprio": jnp.asarray(proprio), "instruction": jnp.arange(4, dtype=jnp.int32)}


def test_layout_is_the_oft_one(exported, trained):
    _, _, _, pcfg = trained
    files = set(os.listdir(exported))
    index = json.loads((exported / "model.safetensors.index.json").read_text())
    shards = sorted(set(index["weight_map"].values()))
    assert len(shards) > 1 and shards == sorted(
        f for f in files if f.endswith(".safetensors") and f.startswith("model-")
    )
    assert shards[0] == f"model-00001-of-{len(shards):05d}.safetensors"
    base = {e.name for e in checkpoint_entries(pcfg) if e.group == "base"}
    assert set(index["weight_map"]) == base  # from scratch: no snapshot tensors to carry over
    total = 0
    for shard in shards:
        with safe_open(str(exported / shard), framework="numpy") as f:
            assert f.metadata() == {"format": "pt"}  # transformers refuses safetensors without it
            assert {k for k, s in index["weight_map"].items() if s == shard} == set(f.keys())
            total += sum(f.get_tensor(k).nbytes for k in f.keys())
    assert index["metadata"]["total_size"] == total

    shapes = expected_shapes(pcfg)
    for group, file in (
        ("action_head", "action_head--0_checkpoint.pt"),
        ("proprio_projector", "proprio_projector--0_checkpoint.pt"),
    ):
        side = torch.load(exported / file, weights_only=True)
        assert all(k.startswith("module.") for k in side), file  # torch.save of a DDP module, as OFT saves
        names = {f"{group}.{k[len('module.') :]}" for k in side}
        assert names == {n for n in shapes if n.startswith(group + ".")}
        for key, value in side.items():
            assert tuple(value.shape) == shapes[f"{group}.{key[len('module.') :]}"][0]

    stats = json.loads((exported / "dataset_statistics.json").read_text())
    action = stats[export.UNNORM_KEY]["action"]
    assert action["q01"] == [-1.0] * 5 and action["q99"] == [1.0] * 5 and action["mask"] == [True] * 5
    a = np.linspace(-1, 1, 11)  # OFT's BOUNDS_Q99 un-normalisation with these statistics is the identity
    q01, q99 = np.array(action["q01"][0]), np.array(action["q99"][0])
    np.testing.assert_allclose(0.5 * (a + 1) * (q99 - q01 + 1e-8) + q01, a, atol=1e-7)
    assert stats[export.UNNORM_KEY]["proprio"]["mask"] == [False] * pcfg.proprio_dim

    config = json.loads((exported / "config.json").read_text())
    assert config["model_type"] == "openvla"
    assert config["text_config"]["num_hidden_layers"] == pcfg.llm.layers
    assert config["text_config"]["hidden_size"] == pcfg.llm.hidden
    assert config["norm_stats"][export.UNNORM_KEY] == stats[export.UNNORM_KEY]
    assert "tokenizer.json" in files and "tokenizer_config.json" in files
    manifest = json.loads((exported / export.MANIFEST).read_text())
    assert manifest["update"] == 0 and manifest["stage"] == "ppo"
    assert not [f for f in os.listdir(exported.parent) if ".export-tmp-" in f]


def test_lora_is_merged_into_the_exported_base(exported, trained):
    model, _, _, _ = trained
    layer = model.language_model.layers[0].q_proj
    assert layer.rank > 0
    delta = layer.scale * (np.asarray(layer.lora_a[...]) @ np.asarray(layer.lora_b[...]))
    assert np.abs(delta).max() > 1e-3  # the update trained the adapter: without the merge the test would see it
    index = json.loads((exported / "model.safetensors.index.json").read_text())
    name = "language_model.model.layers.0.self_attn.q_proj.weight"
    written = load_file(str(exported / index["weight_map"][name]))[name]
    np.testing.assert_allclose(written, (np.asarray(layer.kernel[...]) + delta).T, rtol=1e-6, atol=1e-6)


def test_policy_pretrained_loads_the_export_to_the_same_actions(run, exported, trained, obs):
    _, agent, params, _ = trained
    tree = run.to_dict()
    tree["policy"] = dict(tree["policy"], pretrained=str(exported))
    cfg = TrainConfig.from_dict(tree)
    agent2, trainable2, frozen2, _ = build_policy(cfg, cfg.env, value_head=True)
    ours = jax.jit(agent.act_deterministic)(params, obs)
    back = jax.jit(agent2.act_deterministic)((trainable2, frozen2), obs)
    assert rel_err(back, ours) < TOL
    assert float(jnp.abs(ours).max()) > 1e-3  # actions that are not ~0: the heads are in the comparison
    np.testing.assert_array_equal(agent2.token_table, agent.token_table)  # the exported tokenizer


def _put(param, array):
    with torch.no_grad():
        param.copy_(torch.from_numpy(np.array(array, np.float32)).reshape(param.shape))


def _qkv(att, state, prefix):
    for proj, w, b in zip(
        (att.q_proj, att.k_proj, att.v_proj),
        np.split(state[f"{prefix}.qkv.weight"], 3),
        np.split(state[f"{prefix}.qkv.bias"], 3),
    ):
        _put(proj.weight, w)
        _put(proj.bias, b)


def _linear(module, state, prefix):
    _put(module.weight, state[f"{prefix}.weight"])
    _put(module.bias, state[f"{prefix}.bias"])


def load_reference(ref: TorchOFT, folder):
    """The exported files into the PyTorch reference (the inverse of test_policy_parity's renaming; the last
    block of each tower is not exported and is not used by the features)."""
    cfg = ref.cfg
    index = json.loads((folder / "model.safetensors.index.json").read_text())
    state = {}
    for shard in sorted(set(index["weight_map"].values())):
        state |= load_file(str(folder / shard))
    p = "vision_backbone.featurizer"
    emb = ref.dino.embeddings
    _put(emb.cls_token, state[f"{p}.cls_token"])  # timm folds the cls position into the token
    with torch.no_grad():
        emb.position_embeddings[:, :1] = 0.0
        emb.position_embeddings[:, 1:] = torch.from_numpy(state[f"{p}.pos_embed"])
    _put(emb.register_tokens, state[f"{p}.reg_token"])
    _linear(emb.patch_embeddings.projection, state, f"{p}.patch_embed.proj")
    for i in range(cfg.dino.num_blocks_used):
        layer, b = ref.dino.encoder.layer[i], f"{p}.blocks.{i}"
        _linear(layer.norm1, state, f"{b}.norm1")
        _linear(layer.norm2, state, f"{b}.norm2")
        _qkv(layer.attention, state, f"{b}.attn")
        _linear(layer.attention.o_proj, state, f"{b}.attn.proj")
        _linear(layer.mlp.fc1, state, f"{b}.mlp.fc1")
        _linear(layer.mlp.fc2, state, f"{b}.mlp.fc2")
        _put(layer.layer_scale1.lambda1, state[f"{b}.ls1.scale_factor"])
        _put(layer.layer_scale2.lambda1, state[f"{b}.ls2.scale_factor"])
    p = "vision_backbone.fused_featurizer"
    emb = ref.siglip.embeddings
    _put(emb.position_embedding.weight, state[f"{p}.pos_embed"][0])
    _linear(emb.patch_embedding, state, f"{p}.patch_embed.proj")
    for i in range(cfg.siglip.num_blocks_used):
        layer, b = ref.siglip.encoder.layers[i], f"{p}.blocks.{i}"
        _linear(layer.layer_norm1, state, f"{b}.norm1")
        _linear(layer.layer_norm2, state, f"{b}.norm2")
        _qkv(layer.self_attn, state, f"{b}.attn")
        _linear(layer.self_attn.out_proj, state, f"{b}.attn.proj")
        _linear(layer.mlp.fc1, state, f"{b}.mlp.fc1")
        _linear(layer.mlp.fc2, state, f"{b}.mlp.fc2")
    for k in ("fc1", "fc2", "fc3"):
        _linear(ref.projector[k], state, f"projector.{k}")
    llama = {
        k[len("language_model.model.") :]: torch.from_numpy(v)
        for k, v in state.items()
        if k.startswith("language_model.")
    }
    ref.llama.load_state_dict(llama, strict=True)
    # OFT's side files, read as OFT's load_component_state_dict does (strip the DDP `module.` prefix)
    head = torch.load(folder / "action_head--0_checkpoint.pt", weights_only=True)
    ref.head.load_state_dict({k[len("module.model.") :]: v for k, v in head.items()}, strict=True)
    proprio = torch.load(folder / "proprio_projector--0_checkpoint.pt", weights_only=True)
    ref.proprio.load_state_dict({k[len("module.") :]: v for k, v in proprio.items()}, strict=True)
    rl = load_file(str(folder / "rl_heads--0.safetensors"))
    ref.value.load_state_dict(
        {k[len("value_head.") :]: torch.from_numpy(v) for k, v in rl.items() if k.startswith("value_head.")},
        strict=True,
    )


def test_torch_reference_reads_the_export_to_the_flax_actions(exported, trained, obs):
    _, agent, params, pcfg = trained
    ref = TorchOFT(pcfg)
    load_reference(ref, exported)
    out = jax.jit(agent.forward)(params, obs)
    images = np.zeros((pcfg.num_images, pcfg.camera_size, pcfg.camera_size, 3), np.uint8)
    tokens, mask = np.asarray(agent.token_table), np.asarray(agent.mask_table).astype(bool)
    for b, instruction in enumerate(np.asarray(obs["instruction"])):
        ids = tokens[instruction][mask[instruction]].tolist()
        mean, value = ref.forward(images, ids, np.asarray(obs["proprio"][b]))
        assert rel_err(out.mean[b], mean) < TOL, b
        assert rel_err(np.tanh(out.mean[b]), np.tanh(mean)) < TOL, b  # the env's action: tanh(head output)
        assert abs(float(out.value[b]) - value) <= TOL * max(1.0, abs(value))


def _cli_error(capsys, argv):
    """The export's one-line error: SystemExit with it as the message (exit status 1, printed to stderr)."""
    with pytest.raises(SystemExit) as stop:
        export_main(argv)
    err = stop.value.code
    assert isinstance(err, str) and err.startswith("mjx-cdpr-export: error: ") and "\n" not in err, err
    return err


def test_errors_are_one_line_exit_1(run, exported, tmp_path, capsys):
    missing = tmp_path / "no_such_run"
    assert str(missing) in _cli_error(capsys, ["--run", str(missing), "--out", str(tmp_path / "a")])

    no_ckpt = tmp_path / "fresh_run"
    no_ckpt.mkdir()
    (no_ckpt / "config.json").write_text(json.dumps(run.to_dict()))
    err = _cli_error(capsys, ["--run", str(no_ckpt), "--out", str(tmp_path / "b")])
    assert str(no_ckpt) in err and "checkpoint" in err

    err = _cli_error(capsys, ["--run", run.out_dir, "--out", str(exported)])
    assert str(exported) in err and "empty" in err

    err = _cli_error(capsys, ["--run", run.out_dir, "--checkpoint", "999", "--out", str(tmp_path / "c")])
    assert "999" in err
    err = _cli_error(capsys, ["--run", run.out_dir, "--out", str(tmp_path / "d"), "--max-shard-size", "lots"])
    assert "lots" in err
    (tmp_path / "a_file").write_text("x")
    err = _cli_error(capsys, ["--run", run.out_dir, "--out", str(tmp_path / "a_file" / "e")])
    assert f"--out {tmp_path / 'a_file' / 'e'} cannot be created: {tmp_path / 'a_file'} is a file" in err
    assert not any((tmp_path / d).exists() for d in "abcd")


def test_an_export_prints_its_one_line_and_no_transformers_warning(run, tmp_path, capfd, caplog):
    """Bug: every export also printed transformers' "You are using a model of type `openvla` to instantiate a model
    of type ``..." (reading the exported tokenizer back: openvla is remote code, not one of its model types). Its
    handler writes to the stream pytest had at import, so the record is what is checked."""
    capfd.readouterr()
    export_main(["--run", run.out_dir, "--checkpoint", "latest", "--out", str(tmp_path / "quiet")])
    out, err = capfd.readouterr()
    assert not [r.getMessage() for r in caplog.records if "model of type" in r.getMessage()]
    assert "model of type" not in out + err, err
    assert [line for line in out.splitlines() if line.startswith("[mjx-cdpr-export]")], out


def test_film_policies_are_refused(trained, tmp_path):
    """OFT's FiLM loader wants peft LoRA pairs in vision_backbone--*.pt: refused rather than written wrong."""
    _, _, _, pcfg = trained
    film_model = type("FiLMModel", (), {"cfg": dataclasses.replace(pcfg, use_film=True)})()
    with pytest.raises(export.ExportError, match="FiLM"):
        export.write_export(film_model, tmp_path / "film", step=0, tokenizer=None)
    assert not (tmp_path / "film").exists()


def test_snapshot_started_policy_keeps_the_snapshot_files(tmp_path):
    """A policy loaded from an openvla snapshot (policy.pretrained): its config.json, tokenizer files and the
    tensors the port never holds (LM head, final ViT norm, last block) travel into the export unchanged."""
    from flax import nnx
    from test_policy_import import CFG, write_snapshot

    from policies import OpenVLAOFT, prompts
    from policies.weights import load_pretrained

    snapshot = tmp_path / "snapshot"
    write_snapshot(str(snapshot), OpenVLAOFT(CFG, rngs=nnx.Rngs(3)))
    (snapshot / "config.json").write_text(
        json.dumps(dict(json.loads((snapshot / "config.json").read_text()), arch_specifier="no-align+fused-gelu-mlp"))
    )
    loaded = load_pretrained(str(snapshot), CFG)
    out = tmp_path / "export"
    export.write_export(loaded.model, out, step=7, tokenizer=loaded.tokenizer, snapshot=str(snapshot))

    index = json.loads((out / "model.safetensors.index.json").read_text())
    source = json.loads((snapshot / "model.safetensors.index.json").read_text())["weight_map"]
    assert set(index["weight_map"]) == set(source)  # unused tensors included: the published key set
    for name in ("language_model.lm_head.weight", "vision_backbone.featurizer.norm.weight"):
        ours = load_file(str(out / index["weight_map"][name]))[name]
        np.testing.assert_array_equal(ours, load_file(str(snapshot / source[name]))[name])
    config = json.loads((out / "config.json").read_text())
    assert config["arch_specifier"] == "no-align+fused-gelu-mlp" and export.UNNORM_KEY in config["norm_stats"]
    assert (out / "tokenizer_config.json").read_text() == (snapshot / "tokenizer_config.json").read_text()
    assert {"action_head--7_checkpoint.pt", "proprio_projector--7_checkpoint.pt"} <= set(os.listdir(out))

    reloaded = load_pretrained(str(out), CFG)
    tokens, mask = prompts.tokenize_instructions(reloaded.tokenizer, ["move left", "move to mug"], 20)
    rng = np.random.default_rng(1)
    images = jnp.asarray(rng.integers(0, 256, (2, CFG.num_images, CFG.camera_size, CFG.camera_size, 3), np.uint8))
    proprio = jnp.asarray(rng.normal(size=(2, CFG.proprio_dim)).astype(np.float32))
    args = (images, jnp.asarray(tokens), jnp.asarray(mask), proprio)
    assert rel_err(reloaded.model(*args).mean, loaded.model(*args).mean) < TOL
