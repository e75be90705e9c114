"""Checkpoint import/export in the openvla-7b / OpenVLA-OFT state-dict layout (spec §6).

Names: the published checkpoint's keys as they are; OFT side modules with their `module.` prefix replaced
by the module name (`action_head.model.fc1.weight`, `proprio_projector.fc1.weight`); FiLM as
`vision_backbone.<tower>.blocks.<i>.{scale,shift}.{weight,bias}`; this project's `value_head.*` and
`log_std`. Conversions: Linear [out, in] <-> kernel [in, out]; conv OIHW <-> HWIO; LayerNorm weight <-> scale.
Checkpoint tensors the port never runs (see `unused_checkpoint_names`) are skipped on import.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import glob
import json
import os
import re
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from policies.configs import PolicyConfig
from policies.init import random_state
from policies.lora import LoRALinear, LoRAParam
from policies.model import OpenVLAOFT

LINEAR, CONV, RAW = "linear", "conv", "raw"
GROUPS = ("base", "action_head", "proprio_projector", "film", "value_head", "aux_head", "log_std")


class CheckpointKeyError(KeyError, ValueError):
    """A checkpoint key missing, unexpected or unreadable; a KeyError and a ValueError (one-line CLI error),
    printed without KeyError's quotes."""

    def __str__(self):
        return str(self.args[0]) if self.args else ""


# The paragraphs torch wraps a weights_only refusal in (its advice: load the file with weights_only=False).
_TORCH_REFUSAL = ("Weights only load failed", "(1)", "(2)", "Please file an issue", "Check the documentation")


def _first_line(err: BaseException) -> str:
    text = str(err)
    if "Weights only load failed" in text:  # torch.load(weights_only=True) refused a pickled object
        found = re.search(r"GLOBAL ([\w.]+)", text)
        if found:
            return f"it holds a pickled {found.group(1)}, which torch.load(weights_only=True) refuses: tensors only"
        lines = (line.strip() for line in text.splitlines())
        reason = next((line for line in lines if line and not line.startswith(_TORCH_REFUSAL)), "")
        return f"torch.load(weights_only=True) refused it: {reason.removeprefix('WeightsUnpickler error:').strip()}"
    lines = text.strip().splitlines()
    return f"{type(err).__name__}: {lines[0] if lines else ''}"


def read_json(path, kind=dict):
    """A JSON file's content, which must be a `kind` (a JSON object by default); a missing, unreadable or
    malformed file is a one-line error naming it (FileNotFoundError, ValueError)."""
    try:
        with open(path) as f:
            text = f.read()
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: cannot be read ({getattr(err, 'strerror', None) or err})") from None
    try:
        value = json.loads(text)
    except ValueError as err:
        raise ValueError(f"{path}: not valid JSON ({err})") from None
    if not isinstance(value, kind):
        want = {dict: "an object", list: "an array"}.get(kind, kind.__name__)
        raise ValueError(f"{path}: holds a JSON {type(value).__name__}, expected {want}")
    return value


@dataclasses.dataclass(frozen=True)
class Entry:
    name: str  # checkpoint name
    path: tuple  # path in the NNX state
    kind: str  # LINEAR | CONV | RAW
    group: str  # one of GROUPS


def _linear(entries, name, path, group, bias=True):
    entries.append(Entry(f"{name}.weight", path + ("kernel",), LINEAR, group))
    if bias:
        entries.append(Entry(f"{name}.bias", path + ("bias",), RAW, group))


def _layernorm(entries, name, path, group):
    entries.append(Entry(f"{name}.weight", path + ("scale",), RAW, group))
    entries.append(Entry(f"{name}.bias", path + ("bias",), RAW, group))


def _tower_entries(entries, cfg: PolicyConfig, tower: str):
    vit = cfg.dino if tower == "featurizer" else cfg.siglip
    prefix, root = f"vision_backbone.{tower}", ("vision_backbone", tower)
    for token, present in (("cls_token", vit.has_cls), ("reg_token", vit.num_registers > 0), ("pos_embed", True)):
        if present:
            entries.append(Entry(f"{prefix}.{token}", root + (token,), RAW, "base"))
    entries.append(Entry(f"{prefix}.patch_embed.proj.weight", root + ("patch_embed", "kernel"), CONV, "base"))
    entries.append(Entry(f"{prefix}.patch_embed.proj.bias", root + ("patch_embed", "bias"), RAW, "base"))
    for i in range(vit.num_blocks_used):
        name, path = f"{prefix}.blocks.{i}", root + ("blocks", i)
        _layernorm(entries, f"{name}.norm1", path + ("norm1",), "base")
        _linear(entries, f"{name}.attn.qkv", path + ("qkv",), "base")
        _linear(entries, f"{name}.attn.proj", path + ("proj",), "base")
        _layernorm(entries, f"{name}.norm2", path + ("norm2",), "base")
        _linear(entries, f"{name}.mlp.fc1", path + ("fc1",), "base")
        _linear(entries, f"{name}.mlp.fc2", path + ("fc2",), "base")
        if vit.layer_scale:
            entries.append(Entry(f"{name}.ls1.scale_factor", path + ("ls1",), RAW, "base"))
            entries.append(Entry(f"{name}.ls2.scale_factor", path + ("ls2",), RAW, "base"))
        if cfg.use_film:
            _linear(entries, f"{name}.scale", path + ("film", "scale"), "film")
            _linear(entries, f"{name}.shift", path + ("film", "shift"), "film")


def checkpoint_entries(cfg: PolicyConfig) -> list[Entry]:
    """Every tensor the model holds, with its checkpoint name (LoRA adapters are not checkpoint tensors)."""
    entries: list[Entry] = []
    _tower_entries(entries, cfg, "featurizer")
    _tower_entries(entries, cfg, "fused_featurizer")
    for k in (1, 2, 3):
        _linear(entries, f"projector.fc{k}", ("projector", f"fc{k}"), "base")
    lm, lm_path = "language_model.model", ("language_model",)
    entries.append(Entry(f"{lm}.embed_tokens.weight", lm_path + ("embed_tokens", "embedding"), RAW, "base"))
    for i in range(cfg.llm.layers):
        name, path = f"{lm}.layers.{i}", lm_path + ("layers", i)
        for proj in ("q_proj", "k_proj", "v_proj", "o_proj"):
            _linear(entries, f"{name}.self_attn.{proj}", path + (proj,), "base", bias=False)
        for proj in ("gate_proj", "up_proj", "down_proj"):
            _linear(entries, f"{name}.mlp.{proj}", path + (proj,), "base", bias=False)
        for norm in ("input_layernorm", "post_attention_layernorm"):
            entries.append(Entry(f"{name}.{norm}.weight", path + (norm, "weight"), RAW, "base"))
    entries.append(Entry(f"{lm}.norm.weight", lm_path + ("norm", "weight"), RAW, "base"))

    head = ("action_head",)
    _layernorm(entries, "action_head.model.layer_norm1", head + ("layer_norm1",), "action_head")
    _linear(entries, "action_head.model.fc1", head + ("fc1",), "action_head")
    for k in range(cfg.head_blocks):
        block = head + ("blocks", k)
        _layernorm(entries, f"action_head.model.mlp_resnet_blocks.{k}.ffn.0", block + ("norm",), "action_head")
        _linear(entries, f"action_head.model.mlp_resnet_blocks.{k}.ffn.1", block + ("linear",), "action_head")
    _layernorm(entries, "action_head.model.layer_norm2", head + ("layer_norm2",), "action_head")
    _linear(entries, "action_head.model.fc2", head + ("fc2",), "action_head")
    if cfg.proprio_dim:
        for k in (1, 2):
            _linear(entries, f"proprio_projector.fc{k}", ("proprio_projector", f"fc{k}"), "proprio_projector")
    if cfg.value_head:
        _layernorm(entries, "value_head.norm", ("value_head", "norm"), "value_head")
        _linear(entries, "value_head.fc1", ("value_head", "fc1"), "value_head")
        _linear(entries, "value_head.fc2", ("value_head", "fc2"), "value_head")
        if cfg.critic_dim:
            _linear(entries, "value_head.critic", ("value_head", "critic"), "value_head")
    if cfg.aux_dim:
        if cfg.aux_source == "keypoints":
            _linear(entries, "aux_head.pool.keys", ("aux_head", "pool", "keys"), "aux_head")
            _linear(entries, "aux_head.pool.queries", ("aux_head", "pool", "queries"), "aux_head")
        _layernorm(entries, "aux_head.norm", ("aux_head", "norm"), "aux_head")
        _linear(entries, "aux_head.fc1", ("aux_head", "fc1"), "aux_head")
        _linear(entries, "aux_head.fc2", ("aux_head", "fc2"), "aux_head")
        if cfg.aux_to_action:
            _linear(entries, "aux_head.to_action", ("aux_head", "to_action"), "aux_head")
    entries.append(Entry("log_std", ("log_std",), RAW, "log_std"))
    return entries


def unused_checkpoint_patterns(cfg: PolicyConfig) -> dict[str, str]:
    """Regexes of checkpoint keys the forward never uses, each with the reason."""
    dino_last, siglip_last = cfg.dino.depth - 1, cfg.siglip.depth - 1
    return {
        rf"vision_backbone\.featurizer\.blocks\.{dino_last}\..+": (
            "last DINOv2 block: features are the output of block depth-2"
        ),
        rf"vision_backbone\.fused_featurizer\.blocks\.{siglip_last}\..+": (
            "last SigLIP block: features are the output of block depth-2"
        ),
        r"vision_backbone\.(fused_)?featurizer\.norm\..+": "final ViT norm: features are taken before it",
        r"vision_backbone\.fused_featurizer\.attn_pool\..+": "SigLIP attention-pool head: unused by OpenVLA",
        r"language_model\.lm_head\.weight": "LM head: OFT regresses actions from hidden states, no logits",
    }


def is_unused(name: str, cfg: PolicyConfig) -> bool:
    return any(re.fullmatch(pattern, name) for pattern in unused_checkpoint_patterns(cfg))


def _checkpoint_shape(entry: Entry, shape: tuple) -> tuple:
    if entry.kind == LINEAR:
        return tuple(reversed(shape))
    if entry.kind == CONV:
        h, w, i, o = shape
        return (o, i, h, w)
    return tuple(shape)


def _to_model_layout(entry: Entry, array):
    if entry.kind == LINEAR:
        return array.T
    if entry.kind == CONV:
        return array.transpose(2, 3, 1, 0)
    return array


def _to_checkpoint_layout(entry: Entry, array):
    if entry.kind == LINEAR:
        return array.T
    if entry.kind == CONV:
        return array.transpose(3, 2, 0, 1)
    return array


def _abstract(cfg: PolicyConfig, seed: int = 0):
    return nnx.eval_shape(lambda: OpenVLAOFT(cfg, rngs=nnx.Rngs(seed)))


def _leaf(tree: dict, path: tuple):
    for key in path:
        tree = tree[key]
    return tree


def _set_leaf(tree: dict, path: tuple, value):
    for key in path[:-1]:
        tree = tree[key]
    tree[path[-1]] = value


def expected_shapes(cfg: PolicyConfig, groups=GROUPS) -> dict[str, tuple[tuple, str]]:
    """{checkpoint name: (checkpoint-layout shape, param dtype)} the converter expects for `cfg`."""
    pure = nnx.to_pure_dict(nnx.state(_abstract(cfg)))
    out = {}
    for entry in checkpoint_entries(cfg):
        if entry.group in groups:
            leaf = _leaf(pure, entry.path)
            out[entry.name] = (_checkpoint_shape(entry, leaf.shape), str(leaf.dtype))
    return out


def _non_base_filter():
    return nnx.Any(LoRAParam, *(nnx.PathContains(g) for g in GROUPS if g != "base"))


@functools.lru_cache(maxsize=8)
def _abstract_split(cfg: PolicyConfig, seed: int):
    return nnx.split(_abstract(cfg, seed))


class _Assembler:
    """Builds a model without materialising random base weights: non-base parts (LoRA, heads) come from
    policies.init's fast random draw (the jitted init of the whole 7B graph it replaces took 151 s on CPU),
    base tensors are converted on the host and placed on the device one by one (never two full copies)."""

    def __init__(self, cfg: PolicyConfig, seed: int):
        self.cfg = cfg
        self.graphdef, abstract_state = _abstract_split(cfg, seed)
        self.state = copy.deepcopy(abstract_state)
        self.pure = nnx.to_pure_dict(self.state)
        self.entries = {e.name: e for e in checkpoint_entries(cfg)}
        self.filled: set[str] = set()
        self._fill_from(nnx.to_pure_dict(random_state(cfg, seed, _non_base_filter())), ())

    def _fill_from(self, tree, prefix):
        for key, value in tree.items():
            if isinstance(value, dict):
                self._fill_from(value, prefix + (key,))
            else:
                _set_leaf(self.pure, prefix + (key,), value)

    def put(self, name: str, array, source: str):
        """Converts one checkpoint tensor to the model's layout and dtype and places it on the default device:
        a host array is converted on the host (one converted copy, then one device copy), a device array on
        its device."""
        if name not in self.entries:
            if is_unused(name, self.cfg):
                return
            raise CheckpointKeyError(f"{source}: unexpected key {name!r} (not part of config {self.cfg.name!r})")
        entry = self.entries[name]
        target = _leaf(self.pure, entry.path)
        expected = _checkpoint_shape(entry, target.shape)
        if tuple(array.shape) != expected:
            raise ValueError(
                f"{source}: key {name!r} has shape {tuple(array.shape)}, config {self.cfg.name!r} expects {expected}"
            )
        if isinstance(array, jax.Array):
            value = _to_model_layout(entry, array.astype(target.dtype))
        else:
            host = np.asarray(array)
            if not (np.issubdtype(host.dtype, np.floating) or host.dtype == jnp.bfloat16):
                raise ValueError(f"{source}: key {name!r} has dtype {host.dtype}, expected a floating-point tensor")
            value = jax.device_put(np.ascontiguousarray(_to_model_layout(entry, host), dtype=target.dtype))
        _set_leaf(self.pure, entry.path, value)
        self.filled.add(name)

    def finish(self, required_groups, source: str) -> OpenVLAOFT:
        missing = [n for n, e in self.entries.items() if e.group in required_groups and n not in self.filled]
        if missing:
            shown = ", ".join(missing[:8]) + (f" ... ({len(missing)} in all)" if len(missing) > 8 else "")
            raise CheckpointKeyError(f"{source}: missing key(s) {shown}")
        unset = [
            jax.tree_util.keystr(p)
            for p, leaf in jax.tree_util.tree_flatten_with_path(self.pure)[0]
            if isinstance(leaf, jax.ShapeDtypeStruct)
        ]
        if unset:
            raise CheckpointKeyError(f"{source}: no value for {unset[:8]}")
        nnx.replace_by_pure_dict(self.state, self.pure)
        return nnx.merge(self.graphdef, self.state)


def from_state_dict(
    state_dict: dict[str, Any], cfg: PolicyConfig, *, allow_missing=(), seed: int = 0, source: str = "state_dict"
) -> OpenVLAOFT:
    """Model from {checkpoint name: array}. Groups in `allow_missing` keep their fresh init; LoRA adapters
    always start fresh (B = 0), so the output is that of the given weights."""
    bad = set(allow_missing) - set(GROUPS)
    if bad:
        raise ValueError(f"allow_missing has unknown group(s) {sorted(bad)}; valid: {GROUPS}")
    assembler = _Assembler(cfg, seed)
    for name, array in state_dict.items():
        assembler.put(name, array, source)
    return assembler.finish([g for g in GROUPS if g not in allow_missing], source)


def _module_at(model, path):
    node = model
    for key in path:
        node = node[key] if isinstance(key, int) else getattr(node, key)
    return node


def export_state_dict(model: OpenVLAOFT, groups=GROUPS) -> dict[str, np.ndarray]:
    """{checkpoint name: float32 numpy} with every LoRA adapter merged into its base weight."""
    out = {}
    for entry in checkpoint_entries(model.cfg):
        if entry.group not in groups:
            continue
        owner = _module_at(model, entry.path[:-1])
        if isinstance(owner, LoRALinear) and entry.path[-1] == "kernel":
            value = owner.merged_kernel()
        else:
            value = _module_at(model, entry.path)[...]
        out[entry.name] = np.asarray(_to_checkpoint_layout(entry, jnp.asarray(value, jnp.float32)))
    return out


def export_safetensors(model: OpenVLAOFT, path: str | os.PathLike, groups=GROUPS) -> None:
    from safetensors.numpy import save_file

    save_file({k: np.ascontiguousarray(v) for k, v in export_state_dict(model, groups).items()}, os.fspath(path))


# ----------------------------------------------------------------------------------------------------------
# Hugging Face snapshot of openvla/openvla-7b (+ OFT side files)


class Pretrained(NamedTuple):
    model: OpenVLAOFT
    tokenizer: Any
    dataset_statistics: dict | None


def _require(path: str, what: str) -> str:
    if not os.path.exists(path):
        raise FileNotFoundError(f"{what} not found: {path}")
    return path


def read_weight_map(folder: str) -> tuple[str, dict[str, str]]:
    """(index path, {tensor name: shard file}) of a snapshot's model.safetensors.index.json."""
    index_path = _require(os.path.join(folder, "model.safetensors.index.json"), "model.safetensors.index.json")
    weight_map = read_json(index_path).get("weight_map")
    if not isinstance(weight_map, dict) or not all(isinstance(v, str) for v in weight_map.values()):
        raise ValueError(f"{index_path}: has no weight_map {{tensor name: shard file}} (not a safetensors index)")
    return index_path, weight_map


def _check_hf_config(path: str, cfg: PolicyConfig):
    config_path = _require(os.path.join(path, "config.json"), "config.json")
    hf = read_json(config_path)
    text = hf.get("text_config", {})
    if not isinstance(text, dict):
        raise ValueError(f"{config_path}: text_config={text!r} is invalid: must be an object")
    checks = {
        "text_config.hidden_size": (text.get("hidden_size"), cfg.llm.hidden),
        "text_config.num_hidden_layers": (text.get("num_hidden_layers"), cfg.llm.layers),
        "text_config.num_attention_heads": (text.get("num_attention_heads"), cfg.llm.heads),
        "text_config.intermediate_size": (text.get("intermediate_size"), cfg.llm.mlp_dim),
        "text_config.vocab_size": (text.get("vocab_size"), cfg.llm.vocab_size),
    }
    for field, (found, expected) in checks.items():
        if found is not None and found != expected:
            raise ValueError(f"{path}/config.json: {field}={found} but config {cfg.name!r} has {expected}")


def _torch_or_safetensors(path: str) -> dict[str, np.ndarray]:
    """An OFT side file (small: heads, projector, FiLM) as {key: numpy}; a file that is not a flat state dict
    of tensors is a one-line ValueError naming it (and the key, where one is at fault)."""
    _require(path, "side file")
    if path.endswith(".safetensors"):
        from safetensors.numpy import load_file

        try:
            return load_file(path)
        except Exception as err:  # safetensors' SafetensorError for a truncated or corrupt file
            raise ValueError(f"{path}: not a readable safetensors file ({_first_line(err)})") from None
    try:
        import torch
    except ImportError as err:
        raise ImportError(f"reading {path} needs torch (pip install torch)") from err
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # a truncated zip, a pickle with objects weights_only refuses, not a .pt at all
        raise ValueError(f"{path}: not a readable PyTorch state dict ({_first_line(err)})") from None
    if not isinstance(state, dict):
        raise ValueError(f"{path}: holds a {type(state).__name__}, expected a state dict {{name: tensor}}")
    out = {}
    for key, value in state.items():
        if not isinstance(value, torch.Tensor):
            raise ValueError(f"{path}: key {key!r} is a {type(value).__name__}, expected a tensor")
        out[key] = value.float().numpy() if value.is_floating_point() else value.numpy()
    return out


def _strip_prefix(state: dict, prefix: str) -> dict:
    return {k[len(prefix) :] if k.startswith(prefix) else k: v for k, v in state.items()}


def _film_backbone_state(state: dict, cfg: PolicyConfig) -> dict[str, np.ndarray]:
    """OFT's FiLM `vision_backbone--*.pt`: drop the `.block.` level and merge peft LoRA pairs
    (W = base + alpha/r * B A, conv adapters included)."""
    scale = cfg.lora_alpha / cfg.lora_rank if cfg.lora_rank else 0.0
    state = {k.replace(".block.", "."): v for k, v in state.items()}
    out = {}
    for key, value in state.items():
        if ".lora_A." in key or ".lora_B." in key:
            continue
        if ".base_layer." in key:
            layer, leaf = key.split(".base_layer.")
            lora_a, lora_b = state.get(f"{layer}.lora_A.default.weight"), state.get(f"{layer}.lora_B.default.weight")
            if leaf == "weight" and lora_a is not None and lora_b is not None:
                rank = lora_a.shape[0]
                delta = lora_b.reshape(lora_b.shape[0], rank) @ lora_a.reshape(rank, -1)
                value = value + scale * delta.reshape(value.shape)
            key = f"{layer}.{leaf}"
        out[key] = value
    return out


def _find_side_file(folder: str, explicit, pattern: str):
    if explicit is not None:
        return _require(os.fspath(explicit), "side file")
    found = sorted(glob.glob(os.path.join(folder, pattern)))
    if len(found) > 1:
        raise ValueError(f"several {pattern} files in {folder}: {found}; pass the one to use")
    return found[0] if found else None


def load_pretrained(
    path: str | os.PathLike,
    cfg: PolicyConfig,
    *,
    action_head=None,
    proprio_projector=None,
    vision_backbone=None,
    seed: int = 0,
) -> Pretrained:
    """Load a local openvla-7b snapshot (config.json, model.safetensors.index.json + shards, tokenizer,
    optional dataset_statistics.json) shard by shard, each tensor straight to its param dtype; OFT side files
    (`action_head--*checkpoint.pt`, `proprio_projector--*checkpoint.pt`, FiLM `vision_backbone--*checkpoint.pt`)
    are found in the folder or passed explicitly. Parts without a file (heads, FiLM) keep a fresh init."""
    from safetensors import safe_open

    from policies.tokenizer import load_tokenizer

    path = os.fspath(path)
    _require(path, "snapshot folder")
    _check_hf_config(path, cfg)
    index_path, weight_map = read_weight_map(path)
    expected = {e.name for e in checkpoint_entries(cfg) if e.group == "base"}
    missing = sorted(expected - set(weight_map))
    if missing:
        raise CheckpointKeyError(
            f"{index_path}: missing key(s) {missing[:8]}" + (f" ({len(missing)} in all)" if len(missing) > 8 else "")
        )
    for shard in sorted(set(weight_map.values())):
        _require(os.path.join(path, shard), "checkpoint shard")

    # Streaming: one shard open at a time, one tensor read at a time (numpy, on the host), converted and put
    # on the device before the next is read; the model's tensors never exist twice in host memory.
    assembler = _Assembler(cfg, seed)
    for shard in sorted(set(weight_map.values())):
        shard_path = os.path.join(path, shard)
        try:
            handle = safe_open(shard_path, framework="numpy")
        except Exception as err:  # safetensors' SafetensorError: truncated file, corrupt header
            raise ValueError(f"{shard_path}: not a readable safetensors shard ({_first_line(err)})") from None
        with handle as f:
            for name in f.keys():
                if weight_map.get(name) != shard:
                    raise CheckpointKeyError(f"{shard_path}: key {name!r} is not mapped to this shard in the index")
                if name not in assembler.entries and is_unused(name, cfg):
                    continue
                try:
                    array = f.get_tensor(name)
                except Exception as err:
                    raise ValueError(f"{shard_path}: key {name!r} is unreadable ({_first_line(err)})") from None
                assembler.put(name, array, shard_path)
                del array
    required = ["base"]
    side_files = {
        "action_head": (_find_side_file(path, action_head, "action_head--*checkpoint.pt"), "module."),
        "proprio_projector": (_find_side_file(path, proprio_projector, "proprio_projector--*checkpoint.pt"), "module."),
    }
    for group, (file, prefix) in side_files.items():
        if file is None:
            continue
        if group == "proprio_projector" and not cfg.proprio_dim:
            raise ValueError(f"{file}: proprio projector given but config {cfg.name!r} has proprio_dim=0")
        for name, value in _strip_prefix(_torch_or_safetensors(file), prefix).items():
            assembler.put(f"{group}.{name}", value, file)
        required.append(group)
    film_file = _find_side_file(path, vision_backbone, "vision_backbone--*checkpoint.pt")
    if film_file is not None:
        if not cfg.use_film:
            raise ValueError(f"{film_file}: FiLM vision backbone given but config {cfg.name!r} has use_film=False")
        for name, value in _film_backbone_state(_torch_or_safetensors(film_file), cfg).items():
            assembler.put(name, value, film_file)
        required.append("film")
    model = assembler.finish(required, path)

    stats_path = os.path.join(path, "dataset_statistics.json")
    stats = read_json(stats_path) if os.path.exists(stats_path) else None
    return Pretrained(model=model, tokenizer=load_tokenizer(path), dataset_statistics=stats)
