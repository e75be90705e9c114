"""OpenVLA-OFT with RL heads: one bidirectional forward pass per action chunk (Contract 2)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import nnx, struct

from policies.configs import PolicyConfig
from policies.heads import AuxHead, L1ActionHead, ProprioProjector, ValueHead
from policies.keys import KeyStream
from policies.llama import Llama
from policies.lora import LoRAParam
from policies.projector import FusedGELUProjector
from policies.vision import FusedVisionBackbone

# Module attributes holding the fully trained (non-LoRA) parts; used by the filters below.
HEAD_MODULES = ("action_head", "value_head", "aux_head", "log_std")


@struct.dataclass
class PolicyOutput:
    mean: jax.Array  # (B, chunk, action_dim) pre-tanh
    log_std: jax.Array  # (chunk, action_dim)
    value: jax.Array  # (B,)
    aux: jax.Array | None = None  # (B, aux_dim) training-time prediction (cfg.aux_dim), else None


class OpenVLAOFT(nnx.Module):
    def __init__(self, cfg: PolicyConfig, *, rngs: nnx.Rngs):
        self.cfg = cfg
        rngs = KeyStream(rngs.params())
        self.vision_backbone = FusedVisionBackbone(cfg, rngs=rngs)
        self.projector = FusedGELUProjector(cfg, rngs=rngs)
        self.language_model = Llama(cfg, rngs=rngs)
        self.proprio_projector = ProprioProjector(cfg, rngs=rngs) if cfg.proprio_dim else None
        self.action_head = L1ActionHead(cfg, rngs=rngs)
        self.value_head = ValueHead(cfg, rngs=rngs) if cfg.value_head else None
        self.aux_head = AuxHead(cfg, rngs=rngs) if cfg.aux_dim else None
        self.log_std = nnx.Param(jnp.full((cfg.chunk, cfg.action_dim), cfg.log_std_init, cfg.trainable_dtype))

    def trainable_filter(self):
        """NNX filter of the state the optimiser updates: LoRA + action/value heads + log-std
        (+ proprio projector, FiLM when configured); every Param when cfg.train_base."""
        return trainable_filter(self.cfg)

    def __call__(self, images, tokens, token_mask, proprio=None, critic_obs=None) -> PolicyOutput:
        """critic_obs (B, cfg.critic_dim): simulator state for the value head only (the actions never see it)."""
        cfg = self.cfg
        check_inputs(cfg, images, tokens, token_mask, proprio)
        batch, prompt_len = tokens.shape
        token_mask = token_mask.astype(bool)
        embed = self.language_model.embed_tokens
        token_embeds = embed(tokens)

        weights = token_mask.astype(token_embeds.dtype)[..., None]
        instruction = (token_embeds * weights).sum(1) / jnp.maximum(weights.sum(1), 1.0)  # the prompt's mean token
        film_cond = jnp.repeat(instruction, images.shape[1], axis=0) if cfg.use_film else None

        flat_images = images.reshape((-1,) + images.shape[2:])
        patches = self.vision_backbone(flat_images, film_cond)
        image_tokens = self.projector(patches).reshape(batch, -1, cfg.llm.hidden)
        prefix = [image_tokens]
        if self.proprio_projector is not None:
            prefix.append(self.proprio_projector(proprio.astype(cfg.compute_dtype))[:, None, :])
        prefix = jnp.concatenate(prefix, axis=1).astype(token_embeds.dtype)
        n_prefix = prefix.shape[1]
        n_act = cfg.num_action_tokens
        placeholders = jnp.zeros((batch, n_act, cfg.llm.hidden), token_embeds.dtype)
        eos = embed(jnp.full((batch, 1), cfg.eos_id, jnp.int32))

        # [BOS] [image + proprio tokens] [prompt after BOS, right-padded] [placeholders] [EOS]
        embeds = jnp.concatenate([token_embeds[:, :1], prefix, token_embeds[:, 1:], placeholders, eos], axis=1)
        valid = jnp.concatenate(
            [
                token_mask[:, :1],
                jnp.ones((batch, n_prefix), bool),
                token_mask[:, 1:],
                jnp.ones((batch, n_act + 1), bool),
            ],
            axis=1,
        )
        # Positions count valid tokens only, so padding leaves every real token where it sits unpadded.
        positions = jnp.maximum(jnp.cumsum(valid, axis=1) - 1, 0)
        hidden = self.language_model(embeds, positions, valid)

        # Action states start one token early, at "▁" (the last valid prompt token).
        marker = n_prefix + token_mask.sum(axis=1) - 1
        first_placeholder = n_prefix + prompt_len
        index = jnp.concatenate(
            [marker[:, None], jnp.broadcast_to(first_placeholder + jnp.arange(n_act - 1), (batch, n_act - 1))], axis=1
        )
        action_states = jnp.take_along_axis(hidden, index[..., None], axis=1)
        head_states = hidden[:, first_placeholder : first_placeholder + cfg.action_dim].reshape(batch, -1)
        aux = None
        if self.aux_head is not None:
            aux = self.aux_head(head_states, image_tokens, instruction)
        extra = None
        if cfg.aux_to_action:
            extra = self.aux_head.to_action(jax.lax.stop_gradient(aux))
        mean = self.action_head(action_states.reshape(batch, cfg.chunk, cfg.action_dim * cfg.llm.hidden), extra)

        if self.value_head is not None:
            # value_detach: the value loss trains the value head only, not the shared trunk
            value_states = jax.lax.stop_gradient(head_states) if cfg.value_detach else head_states
            value = self.value_head(value_states, critic_obs).astype(jnp.float32)
        else:
            value = jnp.zeros((batch,), jnp.float32)
        return PolicyOutput(
            mean=mean.astype(jnp.float32),
            log_std=self.log_std[...].astype(jnp.float32),
            value=value,
            aux=None if aux is None else aux.astype(jnp.float32),
        )


def trainable_filter(cfg: PolicyConfig):
    if cfg.train_base:
        return nnx.Param
    parts = [LoRAParam] + [nnx.PathContains(name) for name in HEAD_MODULES]
    if cfg.train_proprio:
        parts.append(nnx.PathContains("proprio_projector"))
    if cfg.use_film:
        parts.append(nnx.PathContains("film"))
    return nnx.All(nnx.Param, nnx.Any(*parts))


def check_inputs(cfg: PolicyConfig, images, tokens, token_mask, proprio) -> None:
    """Shape/dtype checks at trace time, with errors naming the offending input."""
    if images.ndim != 5:
        raise ValueError(f"images must be uint8 (B, n_images, H, W, 3), got shape {images.shape}")
    batch, n_images, height, width, channels = images.shape
    if images.dtype != jnp.uint8:
        raise ValueError(f"images must be uint8, got {images.dtype}")
    if channels != 3:
        raise ValueError(f"images must have 3 channels (RGB), got {channels} (shape {images.shape})")
    if (height, width) != (cfg.camera_size, cfg.camera_size):
        raise ValueError(
            f"images are {height}x{width}, config {cfg.name!r} expects "
            f"{cfg.camera_size}x{cfg.camera_size} (set camera_size)"
        )
    if n_images != cfg.num_images:
        raise ValueError(f"got {n_images} images per sample, config expects num_images={cfg.num_images}")
    if tokens.ndim != 2 or tokens.shape[0] != batch:
        raise ValueError(f"tokens must be (B={batch}, L), got {tokens.shape}")
    if token_mask.shape != tokens.shape:
        raise ValueError(f"token_mask shape {token_mask.shape} != tokens shape {tokens.shape}")
    if not jnp.issubdtype(tokens.dtype, jnp.integer):
        raise ValueError(f"tokens must be integer ids, got {tokens.dtype}")
    if cfg.proprio_dim:
        if proprio is None or proprio.shape != (batch, cfg.proprio_dim):
            got = None if proprio is None else proprio.shape
            raise ValueError(f"proprio must be (B={batch}, {cfg.proprio_dim}), got {got}")
