"""Converter vs the published manifest, and load_pretrained on a tiny synthetic HF snapshot."""

import dataclasses
import json
import os
import re
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import nnx
from safetensors.numpy import load_file, save_file

from policies import OpenVLAOFT, get_config, prompts
from policies.tokenizer import build_word_tokenizer
from policies.weights import (
    expected_shapes,
    export_safetensors,
    export_state_dict,
    from_state_dict,
    is_unused,
    load_pretrained,
    unused_checkpoint_patterns,
)

torch = pytest.importorskip("torch")
# The published checkpoints' names, shapes and dtypes (openvla/openvla-7b and the OFT side files), shipped with
# the tests so that the converter is always checked against them.
MANIFEST = os.path.join(os.path.dirname(__file__), "data", "openvla-7b-manifest.json")


@pytest.fixture(scope="module")
def manifest():
    with open(MANIFEST) as f:
        return json.load(f)


def _shapes(section, rename=lambda k: k):
    return {rename(k): tuple(v["shape"]) for k, v in section.items()}


def _film_shapes(section):
    out = {}
    for pattern, v in section.items():
        lo, hi = v["i_range"]
        for i in range(lo, hi + 1):
            out[pattern.replace("{i}", str(i))] = tuple(v["shape"])
    return out


@pytest.mark.parametrize("suffix,action_dim,proprio_dim", [("d5", 5, 5), ("libero", 7, 8)])
def test_expected_names_and_shapes_equal_manifest(manifest, suffix, action_dim, proprio_dim):
    """jax.eval_shape of the openvla-7b config (the model is never materialised)."""
    cfg = get_config("openvla-7b", use_film=True, action_dim=action_dim, proprio_dim=proprio_dim)
    ours = expected_shapes(cfg)
    base = manifest["openvla-7b"]
    unused = {k for k in base if is_unused(k, cfg)}
    # unused by the forward, so not held by the port: last block of each tower (features come from block
    # depth-2), both final ViT norms, SigLIP's attention-pool head, and the LM head (no token logits in OFT)
    assert len(unused) == 14 + 12 + 4 + 13 + 1
    assert {k for k in unused if k.startswith("vision_backbone.featurizer.blocks.")} == {
        k for k in base if k.startswith("vision_backbone.featurizer.blocks.23.")
    }
    assert "language_model.lm_head.weight" in unused
    for pattern in unused_checkpoint_patterns(cfg):
        assert any(re.fullmatch(pattern, k) for k in unused), pattern
    ours_base = {
        k: v
        for k, v in ours.items()
        if k in base
        or not k.startswith(("action_head.", "proprio_projector.", "value_head.", "log_std"))
        and ".scale." not in k
        and ".shift." not in k
    }
    assert set(ours_base) == set(base) - unused
    for name, (shape, dtype) in ours_base.items():
        assert shape == tuple(base[name]["shape"]), name
        assert dtype == base[name]["dtype"], name  # bf16 base weights, as published

    head = _shapes(manifest[f"oft_action_head_{suffix}"], lambda k: "action_head." + k[len("module.") :])
    assert {k: v[0] for k, v in ours.items() if k.startswith("action_head.")} == head
    proprio = _shapes(manifest[f"oft_proprio_projector_{suffix}"], lambda k: "proprio_projector." + k[len("module.") :])
    assert {k: v[0] for k, v in ours.items() if k.startswith("proprio_projector.")} == proprio
    film = {k: v for k, v in _film_shapes(manifest["oft_film_extra"]).items() if not is_unused(k, cfg)}
    assert len(film) == 4 * (23 + 26)  # FiLM of the unused last blocks is skipped with them
    assert {k: v[0] for k, v in ours.items() if ".scale." in k or ".shift." in k} == film


# ---------------------------------------------------------------------------------- synthetic snapshot

CFG = get_config("tiny", llm={"layers": 1}, dino={"depth": 2}, siglip={"depth": 2})


@pytest.fixture(scope="module")
def source():
    return OpenVLAOFT(CFG, rngs=nnx.Rngs(7))


@pytest.fixture(scope="module")
def batch():
    tokens, mask = prompts.tokenize_instructions(build_word_tokenizer(), ["move forward", "move to mug"], 20)
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (2, CFG.num_images, CFG.camera_size, CFG.camera_size, 3), dtype=np.uint8)
    return tuple(map(jnp.asarray, (images, tokens, mask, rng.normal(size=(2, CFG.proprio_dim)).astype(np.float32))))


@nnx.jit
def forward(model, *args):
    return model(*args)


def write_snapshot(folder, model, cfg=CFG):
    """An HF-layout openvla snapshot of `model` (built from `cfg`) with the word tokenizer and OFT side files."""
    os.makedirs(folder, exist_ok=True)
    state = export_state_dict(model)
    base = export_state_dict(model, groups=("base",))
    rng = np.random.default_rng(0)
    # keys the port skips must be accepted
    base["language_model.lm_head.weight"] = rng.normal(size=(cfg.llm.vocab_size, cfg.llm.hidden)).astype(np.float32)
    base["vision_backbone.featurizer.norm.weight"] = np.ones(cfg.dino.width, np.float32)
    base[f"vision_backbone.fused_featurizer.blocks.{cfg.siglip.depth - 1}.norm1.weight"] = np.ones(
        cfg.siglip.width, np.float32
    )
    names = sorted(base)
    shards = {"model-00001-of-00002.safetensors": names[::2], "model-00002-of-00002.safetensors": names[1::2]}
    weight_map = {}
    for shard, keys in shards.items():
        save_file({k: base[k] for k in keys}, os.path.join(folder, shard))
        weight_map |= {k: shard for k in keys}
    with open(os.path.join(folder, "model.safetensors.index.json"), "w") as f:
        json.dump({"metadata": {}, "weight_map": weight_map}, f)
    with open(os.path.join(folder, "config.json"), "w") as f:
        json.dump(
            {
                "model_type": "openvla",
                "text_config": {
                    "hidden_size": cfg.llm.hidden,
                    "num_hidden_layers": cfg.llm.layers,
                    "vocab_size": cfg.llm.vocab_size,
                    "num_attention_heads": cfg.llm.heads,
                    "intermediate_size": cfg.llm.mlp_dim,
                },
            },
            f,
        )
    with open(os.path.join(folder, "dataset_statistics.json"), "w") as f:
        json.dump({"cdpr": {"action": {"q01": [-1] * 5, "q99": [1] * 5}}}, f)
    build_word_tokenizer().save_pretrained(folder)
    for group, file in (
        ("action_head", "action_head--100_checkpoint.pt"),
        ("proprio_projector", "proprio_projector--100_checkpoint.pt"),
    ):
        side = {"module." + k[len(group) + 1 :]: torch.tensor(v) for k, v in state.items() if k.startswith(group + ".")}
        torch.save(side, os.path.join(folder, file))
    return weight_map


@pytest.fixture(scope="module")
def snapshot(tmp_path_factory, source):
    folder = str(tmp_path_factory.mktemp("openvla_tiny"))
    write_snapshot(folder, source)
    return folder


def test_load_pretrained_reproduces_source_model(snapshot, source, batch):
    loaded = load_pretrained(snapshot, CFG)
    assert loaded.dataset_statistics["cdpr"]["action"]["q99"] == [1] * 5
    tokens, mask = prompts.tokenize_instructions(loaded.tokenizer, ["move forward", "move to mug"], 20)
    np.testing.assert_array_equal(tokens, batch[1])
    ours, ref = forward(loaded.model, *batch), forward(source, *batch)
    np.testing.assert_allclose(ours.mean, ref.mean, rtol=1e-6, atol=1e-6)
    loaded_state = export_state_dict(loaded.model)
    source_state = export_state_dict(source, groups=("base", "action_head", "proprio_projector"))
    for name, value in source_state.items():
        np.testing.assert_array_equal(loaded_state[name], value, err_msg=name)


def test_load_pretrained_casts_to_base_dtype(snapshot):
    cfg = dataclasses.replace(CFG, base_dtype="bfloat16", dtype="bfloat16")
    model = load_pretrained(snapshot, cfg).model
    assert model.language_model.layers[0].q_proj.kernel[...].dtype == jnp.bfloat16
    assert model.action_head.fc1.kernel[...].dtype == jnp.float32


def _copy(snapshot, tmp_path):
    folder = str(tmp_path / "snap")
    shutil.copytree(snapshot, folder)
    with open(os.path.join(folder, "model.safetensors.index.json")) as f:
        return folder, json.load(f)["weight_map"]


def test_missing_key_names_it(snapshot, tmp_path):
    folder, weight_map = _copy(snapshot, tmp_path)
    victim = "language_model.model.layers.0.mlp.up_proj.weight"
    shard = os.path.join(folder, weight_map[victim])
    tensors = load_file(shard)
    del tensors[victim]
    save_file(tensors, shard)
    del weight_map[victim]
    with open(os.path.join(folder, "model.safetensors.index.json"), "w") as f:
        json.dump({"weight_map": weight_map}, f)
    with pytest.raises(KeyError, match=re.escape(victim)):
        load_pretrained(folder, CFG)


def test_key_missing_from_shard_names_it(snapshot, tmp_path):
    folder, weight_map = _copy(snapshot, tmp_path)
    victim = "projector.fc2.bias"
    shard = os.path.join(folder, weight_map[victim])
    tensors = load_file(shard)
    del tensors[victim]
    save_file(tensors, shard)
    with pytest.raises(KeyError, match=re.escape(victim)):
        load_pretrained(folder, CFG)


def test_wrong_shape_names_key_and_shapes(snapshot, tmp_path):
    folder, weight_map = _copy(snapshot, tmp_path)
    victim = "vision_backbone.featurizer.blocks.0.attn.qkv.weight"
    shard = os.path.join(folder, weight_map[victim])
    tensors = load_file(shard)
    tensors[victim] = np.zeros((3 * CFG.dino.width, CFG.dino.width + 1), np.float32)
    save_file(tensors, shard)
    with pytest.raises(ValueError, match=re.escape(victim) + r".*\(96, 33\).*\(96, 32\)"):
        load_pretrained(folder, CFG)


def test_missing_files_and_config_mismatch(snapshot, tmp_path):
    folder, weight_map = _copy(snapshot, tmp_path)
    os.remove(os.path.join(folder, "model-00002-of-00002.safetensors"))
    with pytest.raises(FileNotFoundError, match="model-00002-of-00002.safetensors"):
        load_pretrained(folder, CFG)
    with pytest.raises(ValueError, match=f"text_config.num_hidden_layers={CFG.llm.layers}.*has 3"):
        load_pretrained(snapshot, dataclasses.replace(CFG, llm=dataclasses.replace(CFG.llm, layers=3)))
    with pytest.raises(FileNotFoundError, match="no_such_head.pt"):
        load_pretrained(snapshot, CFG, action_head=os.path.join(snapshot, "no_such_head.pt"))
    with pytest.raises(FileNotFoundError, match="snapshot folder"):
        load_pretrained(str(tmp_path / "nowhere"), CFG)


def test_side_file_with_wrong_shape_is_named(snapshot, tmp_path):
    folder, _ = _copy(snapshot, tmp_path)
    path = os.path.join(folder, "action_head--100_checkpoint.pt")
    side = torch.load(path, weights_only=True)
    side["module.model.fc2.weight"] = torch.zeros(7, CFG.head_hidden)
    torch.save(side, path)
    with pytest.raises(ValueError, match=r"action_head--100_checkpoint.pt.*action_head.model.fc2.weight"):
        load_pretrained(folder, CFG)


def test_export_safetensors_round_trip(source, tmp_path):
    path = str(tmp_path / "export.safetensors")
    export_safetensors(source, path)
    written = load_file(path)
    state = export_state_dict(source)
    assert set(written) == set(state)
    assert written["projector.fc1.weight"].shape == (CFG.projector_dim, CFG.vision_dim)  # [out, in]
    assert written["vision_backbone.featurizer.patch_embed.proj.weight"].shape == (CFG.dino.width, 3, 8, 8)  # OIHW
    reloaded = from_state_dict(written, CFG)
    np.testing.assert_array_equal(export_state_dict(reloaded)["log_std"], state["log_std"])


def test_film_backbone_file_merges_peft_lora(tmp_path, batch):
    """OFT FiLM run: vision_backbone--*.pt with a `.block.` level and peft LoRA pairs next to base weights."""
    cfg = dataclasses.replace(CFG, use_film=True)
    film_model = OpenVLAOFT(cfg, rngs=nnx.Rngs(3))
    state = export_state_dict(film_model)
    folder = str(tmp_path / "film")
    write_snapshot(folder, film_model)
    rng = np.random.default_rng(0)
    scale = cfg.lora_alpha / cfg.lora_rank
    side = {}
    for name, value in state.items():
        if not name.startswith("vision_backbone."):
            continue
        m = re.fullmatch(r"(vision_backbone\.\w+\.blocks\.\d+)\.(.+)", name)
        if m is None:
            side[name] = torch.tensor(value)
            continue
        inner = f"{m.group(1)}.block.{m.group(2)}" if not m.group(2).startswith(("scale.", "shift.")) else name
        if m.group(2) == "attn.qkv.weight":
            a = rng.normal(size=(cfg.lora_rank, value.shape[1])).astype(np.float32)
            b = rng.normal(size=(value.shape[0], cfg.lora_rank)).astype(np.float32)
            layer = inner[: -len(".weight")]
            side[f"{layer}.base_layer.weight"] = torch.tensor(value - scale * b @ a)
            side[f"{layer}.lora_A.default.weight"] = torch.tensor(a)
            side[f"{layer}.lora_B.default.weight"] = torch.tensor(b)
        else:
            side[inner] = torch.tensor(value)
    torch.save(side, os.path.join(folder, "vision_backbone--100_checkpoint.pt"))
    loaded = load_pretrained(folder, cfg).model
    got = export_state_dict(loaded)
    for name in (
        "vision_backbone.featurizer.blocks.0.attn.qkv.weight",
        "vision_backbone.fused_featurizer.blocks.0.scale.weight",
    ):
        np.testing.assert_allclose(got[name], state[name], rtol=1e-5, atol=1e-5, err_msg=name)
    with pytest.raises(ValueError, match="use_film=False"):
        load_pretrained(folder, CFG)


def test_openvla_7b_forward_shapes_and_trainable_size():
    """Abstract forward of the exact 7B shapes (bf16 compute, remat); trainable set ~ the paper's 309 M."""
    cfg = get_config("openvla-7b", train_proprio=False)
    abstract = nnx.eval_shape(lambda: OpenVLAOFT(cfg, rngs=nnx.Rngs(0)))
    graphdef, state = nnx.split(abstract)
    spec = jax.ShapeDtypeStruct
    out = jax.eval_shape(
        lambda s, *a: nnx.merge(graphdef, s)(*a),
        state,
        spec((2, cfg.num_images, 224, 224, 3), jnp.uint8),
        spec((2, 20), jnp.int32),
        spec((2, 20), bool),
        spec((2, cfg.proprio_dim), jnp.float32),
    )
    assert out.mean.shape == (2, cfg.chunk, cfg.action_dim) and out.value.shape == (2,)
    trainable = sum(x.size for x in jax.tree.leaves(nnx.state(abstract, abstract.trainable_filter())))
    assert abs(trainable / 309e6 - 1) < 0.01, trainable


# ------------------------------------------------------------------------------- streaming and broken files


def test_load_pretrained_streams_tensor_by_tensor(snapshot, monkeypatch):
    """Catches a loader that reads whole shards (or the whole checkpoint) into a state dict before placing
    them: every tensor read must be on the device before the next one is read, one shard open at a time."""
    import safetensors

    from policies import weights

    events = []
    real_open, real_put = safetensors.safe_open, weights._Assembler.put

    class Handle:
        def __init__(self, path, framework, **kw):
            self.path, self.inner = os.path.basename(path), real_open(path, framework=framework, **kw)

        def __enter__(self):
            events.append(("open", self.path))
            self.file = self.inner.__enter__()
            return self

        def __exit__(self, *exc):
            events.append(("close", self.path))
            return self.inner.__exit__(*exc)

        def keys(self):
            return self.file.keys()

        def get_tensor(self, name):
            events.append(("read", name))
            return self.file.get_tensor(name)

    def put(self, name, array, source):
        if source.endswith(".safetensors"):
            events.append(("put", name))
        return real_put(self, name, array, source)

    monkeypatch.setattr(safetensors, "safe_open", Handle)
    monkeypatch.setattr(weights._Assembler, "put", put)
    model = load_pretrained(snapshot, dataclasses.replace(CFG, base_dtype="bfloat16")).model
    reads = [i for i, (kind, _) in enumerate(events) if kind == "read"]
    assert len(reads) > 10
    for i in reads:
        assert events[i + 1] == ("put", events[i][1]), events[i : i + 3]
    opened = [kind for kind, _ in events if kind in ("open", "close")]
    assert opened == ["open", "close"] * (len(opened) // 2) and len(opened) == 4  # two shards, one at a time
    # the host-side conversion rounds as XLA does
    name = "language_model.model.layers.0.self_attn.q_proj.weight"
    with open(os.path.join(snapshot, "model.safetensors.index.json")) as f:
        source = load_file(os.path.join(snapshot, json.load(f)["weight_map"][name]))[name]
    np.testing.assert_array_equal(
        np.asarray(model.language_model.layers[0].q_proj.kernel[...], np.float32),
        np.asarray(jnp.asarray(source.T).astype(jnp.bfloat16), np.float32),
    )


def _one_line_error(excinfo) -> str:
    message = str(excinfo.value)
    assert "\n" not in message and isinstance(excinfo.value, ValueError), repr(message)
    return message


def test_broken_shard_is_one_error_line_naming_the_file(snapshot, tmp_path):
    folder, weight_map = _copy(snapshot, tmp_path)
    shard = os.path.join(folder, "model-00002-of-00002.safetensors")
    with open(shard, "r+b") as f:  # truncated mid-tensor, as by an interrupted download
        f.truncate(os.path.getsize(shard) // 2)
    with pytest.raises(ValueError) as excinfo:
        load_pretrained(folder, CFG)
    assert "model-00002-of-00002.safetensors" in _one_line_error(excinfo)
    with open(shard, "wb") as f:
        f.write(b"\x00" * 64)
    with pytest.raises(ValueError) as excinfo:
        load_pretrained(folder, CFG)
    assert "model-00002-of-00002.safetensors: not a readable safetensors shard" in _one_line_error(excinfo)


def test_key_errors_are_one_line_value_errors_too(snapshot, tmp_path):
    """mjx-cdpr-train prints ValueError / FileNotFoundError as one line: a missing key must be one."""
    folder, weight_map = _copy(snapshot, tmp_path)
    victim = "projector.fc2.bias"
    shard = os.path.join(folder, weight_map[victim])
    tensors = load_file(shard)
    del tensors[victim]
    save_file(tensors, shard)
    with pytest.raises(ValueError) as excinfo:
        load_pretrained(folder, CFG)
    assert _one_line_error(excinfo).startswith(f"{folder}: missing key(s) {victim}")


def test_bad_side_file_is_one_error_line_naming_file_and_key(snapshot, tmp_path):
    folder, _ = _copy(snapshot, tmp_path)
    path = os.path.join(folder, "action_head--100_checkpoint.pt")
    side = torch.load(path, weights_only=True)
    side["module.model.fc2.weight"] = [1.0, 2.0]  # not a tensor
    torch.save(side, path)
    with pytest.raises(ValueError) as excinfo:
        load_pretrained(folder, CFG)
    message = _one_line_error(excinfo)
    assert "action_head--100_checkpoint.pt" in message and "'module.model.fc2.weight' is a list" in message
    with open(path, "wb") as f:  # not a torch file at all
        f.write(b"garbage" * 10)
    with pytest.raises(ValueError) as excinfo:
        load_pretrained(folder, CFG)
    assert "action_head--100_checkpoint.pt: not a readable PyTorch state dict" in _one_line_error(excinfo)
