"""A trained run's policy in the public OpenVLA-OFT layout, for the PyTorch stack.

    export_run(run_dir, out, checkpoint="best", max_shard_size="7GB") -> manifest
    write_export(model, out, *, step, tokenizer, snapshot=None, ...) -> manifest
    load_run_model(run_dir, checkpoint="best") -> (model, TrainConfig, meta, tokenizer)

Writes into `out` (a new or empty folder; written aside and renamed into place when complete):
    config.json                         OpenVLA HF config: the run's snapshot config when it started from one
                                        (policy.pretrained), else one built from the policy's shapes
    model.safetensors.index.json        weight_map + total_size, as save_pretrained writes it
    model-0000k-of-0000n.safetensors    the base (vision towers, projector, Llama) with every LoRA adapter
                                        merged in (W + alpha/r A B), in the policy's base dtype
    action_head--<update>_checkpoint.pt       the L1 MLPResNet head, keys `module.model.*` (float32)
    proprio_projector--<update>_checkpoint.pt the proprio projector, keys `module.fc1.*`, `module.fc2.*`
    dataset_statistics.json             {"cdpr": {"action": ..., "proprio": ...}}: actions are already in [-1, 1],
                                        so BOUNDS_Q99 q01 = -1, q99 = +1 (un-normalising is the identity); proprio
                                        passes through (mask false; OFT still clips it to [-1, 1])
    tokenizer files                     the run's tokenizer (the snapshot's files, or the word-level one)
    rl_heads--<update>.safetensors      this project's value head, auxiliary head and log-std (not read by OFT)
    mjx_cdpr_export.json                what was exported from where, and how to use it

Tensors the port never holds (the last block of each ViT, the final ViT norms, SigLIP's attention-pool head,
the LM head) are copied unchanged from the run's snapshot when it started from one (they are unused by the
action forward), so a 7B export has the published 982 keys; a from-scratch run has no values for them and
they are left out. The action head outputs the pre-tanh mean: this project's deterministic action is
tanh(head output). Load the export back with `policy.pretrained=DIR` (same policy.name and overrides).
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import re
import shutil

import numpy as np

UNNORM_KEY = "cdpr"  # dataset key of dataset_statistics.json / norm_stats (OFT's `unnorm_key`)
DEFAULT_MAX_SHARD = "7GB"  # openvla-7b's HF conversion (save_pretrained(max_shard_size="7GB"))
MANIFEST = "mjx_cdpr_export.json"
# Snapshot files that are not weights and travel with an export (tokenizer, processor, remote code).
_SNAPSHOT_AUX_SUFFIXES = (".json", ".py", ".model", ".txt", ".jinja")
_WRITTEN_HERE = ("config.json", "dataset_statistics.json", "model.safetensors.index.json", MANIFEST)
_OFT_7B_IDS = {
    "vision_backbone_id": "dinosiglip-vit-so-224px",
    "llm_backbone_id": "llama2-7b-pure",
    "timm_model_ids": ["vit_large_patch14_reg4_dinov2.lvd142m", "vit_so400m_patch14_siglip_224"],
    "timm_override_act_layers": [None, None],
    "hf_llm_id": "meta-llama/Llama-2-7b-hf",
    "llm_max_length": 2048,
    "pad_to_multiple_of": 64,
}


class ExportError(ValueError):
    """A bad input to the export: printed as one line."""


def parse_size(text: str) -> int:
    """'7GB', '500MB', '10kB' (powers of 1000, as save_pretrained counts) or a byte count."""
    m = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*([kKmMgGtT]?)[bB]?\s*", str(text))
    if not m:
        raise ExportError(f"--max-shard-size {text!r}: give bytes or a size such as 7GB or 500MB")
    scale = {"": 1, "k": 10**3, "m": 10**6, "g": 10**9, "t": 10**12}[m.group(2).lower()]
    size = int(float(m.group(1)) * scale)
    if size < 1:
        raise ExportError(f"--max-shard-size {text!r} must be at least one byte")
    return size


# ------------------------------------------------------------------------------------------------- content


def dataset_statistics(pcfg) -> dict:
    """OFT's dataset_statistics.json for this env: identity normalisation (BOUNDS_Q99 with q01 = -1,
    q99 = +1 for the actions, which the env takes in [-1, 1]; proprio passes through unnormalised)."""
    a, p = pcfg.action_dim, pcfg.proprio_dim
    stats = {
        "action": {
            "q01": [-1.0] * a,
            "q99": [1.0] * a,
            "min": [-1.0] * a,
            "max": [1.0] * a,
            "mask": [True] * a,
        }
    }
    if p:
        stats["proprio"] = {
            "q01": [-1.0] * p,
            "q99": [1.0] * p,
            "min": [-1.0] * p,
            "max": [1.0] * p,
            "mask": [False] * p,
        }
    return {UNNORM_KEY: stats}


def _same_architecture_as_7b(pcfg) -> bool:
    from policies import get_config

    ref = get_config("openvla-7b")
    fields = ("dino", "siglip", "llm", "tower_size", "patch_size", "projector_dim")
    return all(getattr(pcfg, f) == getattr(ref, f) for f in fields)


def hf_config(pcfg, snapshot_config: dict | None, stats: dict) -> dict:
    """config.json: the snapshot's (when the run started from one) or OpenVLA's fields for these shapes,
    with the run's action statistics added to norm_stats."""
    if snapshot_config is not None:
        conf = json.loads(json.dumps(snapshot_config))
    else:
        llm = pcfg.llm
        conf = {
            "architectures": ["OpenVLAForActionPrediction"],
            "auto_map": {
                "AutoConfig": "configuration_prismatic.OpenVLAConfig",
                "AutoModelForVision2Seq": "modeling_prismatic.OpenVLAForActionPrediction",
            },
            "model_type": "openvla",
            "arch_specifier": "no-align+fused-gelu-mlp",
            "use_fused_vision_backbone": True,
            "image_resize_strategy": "resize-naive",
            "image_sizes": [pcfg.tower_size, pcfg.tower_size],  # OpenVLA's name for the towers' resolution
            "n_action_bins": 256,
            "pad_token_id": pcfg.pad_id,
            "text_config": {
                "model_type": "llama",
                "vocab_size": llm.vocab_size,
                "hidden_size": llm.hidden,
                "intermediate_size": llm.mlp_dim,
                "num_hidden_layers": llm.layers,
                "num_attention_heads": llm.heads,
                "num_key_value_heads": llm.heads,
                "rms_norm_eps": llm.rms_eps,
                "rope_theta": llm.rope_theta,
                "hidden_act": "silu",
                "bos_token_id": pcfg.bos_id,
                "eos_token_id": pcfg.eos_id,
                "pad_token_id": pcfg.pad_id,
            },
        }
        if _same_architecture_as_7b(pcfg):
            conf.update(_OFT_7B_IDS)
    conf["norm_stats"] = {**(conf.get("norm_stats") or {}), **stats}
    conf["torch_dtype"] = pcfg.base_dtype
    return conf


# ---------------------------------------------------------------------------------------------- writing


def _plan_shards(names, sizes: dict, max_bytes: int) -> list[list[str]]:
    shards, current, used = [], [], 0
    for name in names:
        if current and used + sizes[name] > max_bytes:
            shards.append(current)
            current, used = [], 0
        current.append(name)
        used += sizes[name]
    if current:
        shards.append(current)
    return shards


def _snapshot_unused_tensors(snapshot: str, pcfg) -> dict:
    """{name: numpy} of the snapshot tensors the port skips (unused by the forward), in their stored dtype."""
    from safetensors import safe_open

    from policies.weights import is_unused, read_weight_map

    _, weight_map = read_weight_map(snapshot)
    out = {}
    for shard in sorted(set(weight_map.values())):
        names = [n for n, s in weight_map.items() if s == shard and is_unused(n, pcfg)]
        if not names:
            continue
        with safe_open(os.path.join(snapshot, shard), framework="numpy") as f:
            for name in names:
                out[name] = f.get_tensor(name)
    return out


def _write_base_shards(model, folder: pathlib.Path, max_bytes: int, snapshot: str | None) -> tuple[dict, int]:
    """Base tensors (LoRA merged, base dtype) as save_pretrained-style shards + index; returns
    (weight_map, number of shards)."""
    from safetensors.numpy import save_file

    from policies.weights import checkpoint_entries, export_state_dict

    pcfg = model.cfg
    dtype = np.dtype(pcfg.frozen_dtype)
    state = export_state_dict(model, groups=("base",))  # float32, every LoRA adapter merged
    order = [e.name for e in checkpoint_entries(pcfg) if e.group == "base"]
    extra = _snapshot_unused_tensors(snapshot, pcfg) if snapshot else {}
    sizes = {n: state[n].size * dtype.itemsize for n in order} | {n: v.nbytes for n, v in extra.items()}
    shards = _plan_shards(order + sorted(extra), sizes, max_bytes)
    weight_map = {}
    for k, names in enumerate(shards, start=1):
        file = f"model-{k:05d}-of-{len(shards):05d}.safetensors"
        tensors = {}
        for name in names:
            value = extra.pop(name) if name in extra else state.pop(name).astype(dtype)
            tensors[name] = np.ascontiguousarray(value)
        save_file(tensors, str(folder / file), metadata={"format": "pt"})  # transformers requires "format"
        weight_map |= {name: file for name in names}
        del tensors
    index = {"metadata": {"total_size": int(sum(sizes.values()))}, "weight_map": weight_map}
    (folder / "model.safetensors.index.json").write_text(json.dumps(index, indent=2) + "\n")
    return weight_map, len(shards)


def _write_side_files(model, folder: pathlib.Path, step: int) -> list[str]:
    """OFT side files (torch.save of a DDP-wrapped module's state dict: `module.` prefix) and this
    project's RL heads."""
    try:
        import torch
    except ImportError:
        raise ExportError(
            "writing the OFT side files (.pt) needs torch: pip install -e '.[export]' (or '.[test]')"
        ) from None
    from safetensors.numpy import save_file

    from policies.weights import export_state_dict

    pcfg = model.cfg
    groups = ["action_head"] + (["proprio_projector"] if pcfg.proprio_dim else [])
    rl_groups = ("value_head", "log_std") + (("aux_head",) if pcfg.aux_dim else ())
    state = export_state_dict(model, groups=tuple(groups) + rl_groups)
    written = []
    for group in groups:
        prefix = group + "."
        side = {
            "module." + k[len(prefix) :]: torch.from_numpy(np.array(v, np.float32))
            for k, v in state.items()
            if k.startswith(prefix)
        }
        file = f"{group}--{step}_checkpoint.pt"
        torch.save(side, folder / file)
        written.append(file)
    rl = {k: np.ascontiguousarray(v) for k, v in state.items() if k.startswith(("value_head.", "aux_head.", "log_std"))}
    file = f"rl_heads--{step}.safetensors"
    save_file(rl, str(folder / file), metadata={"format": "mjx_cdpr"})
    written.append(file)
    return written


def _write_tokenizer(folder: pathlib.Path, tokenizer, snapshot: str | None) -> list[str]:
    """The snapshot's non-weight files (tokenizer, processor, remote code) as they are, else the run's
    tokenizer through save_pretrained."""
    if snapshot:
        copied = []
        for path in sorted(pathlib.Path(snapshot).iterdir()):
            if path.is_file() and path.suffix in _SNAPSHOT_AUX_SUFFIXES and path.name not in _WRITTEN_HERE:
                shutil.copy2(path, folder / path.name)
                copied.append(path.name)
        return copied
    before = set(os.listdir(folder))
    tokenizer.save_pretrained(str(folder))
    return sorted(set(os.listdir(folder)) - before)


def write_export(
    model,
    out,
    *,
    step: int,
    tokenizer,
    snapshot: str | None = None,
    max_shard_size=DEFAULT_MAX_SHARD,
    manifest: dict | None = None,
) -> dict:
    """Writes `model` (an OpenVLAOFT) into the new or empty folder `out` in the OFT layout; returns the
    manifest (also written as mjx_cdpr_export.json). `snapshot`: the local openvla snapshot the model started
    from (its config.json, unused tensors and tokenizer files are carried over)."""
    import transformers

    from policies import prompts
    from policies.weights import read_json

    pcfg = model.cfg
    if pcfg.use_film:
        raise ExportError(
            f"policy {pcfg.name!r} uses FiLM: exporting it is not supported (OFT's FiLM loader expects peft LoRA "
            "pairs in vision_backbone--*_checkpoint.pt)"
        )
    max_bytes = parse_size(max_shard_size) if isinstance(max_shard_size, str) else int(max_shard_size)
    out = pathlib.Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ExportError(f"--out {out}: exists and is not an empty folder (give a new or empty one)")
    snapshot_config = read_json(os.path.join(snapshot, "config.json")) if snapshot else None
    tmp = out.parent / f".{out.name}.export-tmp-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    try:
        weight_map, n_shards = _write_base_shards(model, tmp, max_bytes, snapshot)
        side = _write_side_files(model, tmp, step)
        stats = dataset_statistics(pcfg)
        (tmp / "dataset_statistics.json").write_text(json.dumps(stats, indent=2) + "\n")
        (tmp / "config.json").write_text(json.dumps(hf_config(pcfg, snapshot_config, stats), indent=2) + "\n")
        tokenizer_files = _write_tokenizer(tmp, tokenizer, snapshot)
        from mjx_cdpr import tasks

        # the exported tokenizer must give the token table the run trained with (trust_remote_code=False:
        # a snapshot config's auto_map would otherwise make transformers ask whether to run its code)
        instructions = list(tasks.INSTRUCTIONS)
        verbosity = transformers.logging.get_verbosity()
        transformers.logging.set_verbosity_error()  # else a warning on every export: openvla is not its model type
        try:
            written = transformers.AutoTokenizer.from_pretrained(
                str(tmp), local_files_only=True, trust_remote_code=False
            )
        finally:
            transformers.logging.set_verbosity(verbosity)
        want = prompts.tokenize_instructions(tokenizer, instructions, 256)
        got = prompts.tokenize_instructions(written, instructions, 256)
        if not all(np.array_equal(a, b) for a, b in zip(want, got)):
            raise ExportError(f"the tokenizer written to {out} does not reproduce the run's token ids")
        info = dict(manifest or {})
        info.update(
            {
                "format": "OpenVLA-OFT (HF openvla snapshot + OFT side files)",
                "update": int(step),
                "unnorm_key": UNNORM_KEY,
                "policy": dataclasses.asdict(pcfg),
                "shards": n_shards,
                "tensors": len(weight_map),
                "side_files": side,
                "tokenizer_files": tokenizer_files,
                "lora": f"merged into the base weights (W + {pcfg.lora_alpha}/{pcfg.lora_rank} A B)"
                if pcfg.lora_rank
                else "none (rank 0)",
                "notes": [
                    "action = tanh(action head output): the head outputs the pre-tanh mean of the policy",
                    "dataset_statistics.json: BOUNDS_Q99 with q01=-1, q99=+1 for the actions (identity: the env "
                    "takes actions in [-1, 1]); proprio mask false (passed through, but OFT's normalize_proprio "
                    "still clips it to [-1, 1])",
                    f"prompt: {prompts.build_prompt('<instruction>')!r}",
                    "load back here with policy.pretrained=<this folder> (same policy.name and overrides); "
                    "rl_heads--*.safetensors (value head, log-std) is this project's and is not read on load",
                ],
            }
        )
        (tmp / MANIFEST).write_text(json.dumps(info, indent=2) + "\n")
        _plain_file_modes(tmp)
        if out.exists():
            out.rmdir()  # empty (checked above)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return info


def _plain_file_modes(folder: pathlib.Path) -> None:
    """Every file in `folder` readable as open() makes one (0666 less the umask): safetensors writes 0600."""
    umask = os.umask(0)
    os.umask(umask)
    for path in folder.iterdir():
        if path.is_file():
            path.chmod(0o666 & ~umask)


# ------------------------------------------------------------------------------------------------- runs


def load_run_model(run_dir, checkpoint: str = "best"):
    """(model with the checkpoint's trainable params, TrainConfig, meta, tokenizer) of a mjx-cdpr-train run."""
    from train.run.checkpoint import fingerprint, load_params
    from train.run.rundir import run_config
    from train.run.trainer import policy_tokenizer, restore_policy

    run_dir = pathlib.Path(run_dir)
    if not run_dir.is_dir():
        raise ExportError(f"--run {run_dir}: no such directory")
    cfg = run_config(run_dir)
    if not (run_dir / "checkpoints").is_dir():
        raise ExportError(f"--run {run_dir}: no checkpoints/ folder (the run has saved no checkpoint)")
    try:
        flat, meta = load_params(run_dir / "checkpoints", prefer=checkpoint)
    except (FileNotFoundError, ValueError) as err:
        raise ExportError(f"--run {run_dir} --checkpoint {checkpoint}: {err}") from None
    agent, params, pcfg = restore_policy(cfg, flat)
    want = meta.get("frozen_fingerprint")
    have = fingerprint(params[1])
    if want is not None and not np.isclose(want, have, rtol=1e-5):
        raise ExportError(
            f"--run {run_dir}: the frozen base rebuilt from its config (fingerprint {have:.6g}) is not the one it "
            f"trained with ({want:.6g}): policy.pretrained's folder changed?"
        )
    model = agent.model(params)
    if cfg.policy.pretrained:
        from policies.tokenizer import load_tokenizer

        tokenizer = load_tokenizer(cfg.policy.pretrained)
    else:
        tokenizer = policy_tokenizer(cfg, pcfg)
    return model, cfg, meta, tokenizer


def export_run(run_dir, out, checkpoint: str = "best", max_shard_size=DEFAULT_MAX_SHARD) -> dict:
    from train.run.checkpoint import checkpoint_label
    from train.run.rundir import cannot_write

    out = pathlib.Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ExportError(f"--out {out}: exists and is not an empty folder (give a new or empty one)")
    why = cannot_write(out)  # before the model is built
    if why:
        raise ExportError(f"--out {out} {why}")
    model, cfg, meta, tokenizer = load_run_model(run_dir, checkpoint)
    manifest = {
        "run": str(pathlib.Path(run_dir).absolute()),
        "stage": cfg.stage,
        "checkpoint": checkpoint_label(meta),
        "asked": checkpoint,
        "policy_name": cfg.policy.name,
        "policy_overrides": cfg.policy.overrides,
        "pretrained": cfg.policy.pretrained or None,
    }
    return write_export(
        model,
        out,
        step=int(meta["update"]),
        tokenizer=tokenizer,
        snapshot=cfg.policy.pretrained or None,
        max_shard_size=max_shard_size,
        manifest=manifest,
    )
