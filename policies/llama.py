"""Llama decoder run bidirectionally (OFT): RoPE over the whole sequence, float32 RMSNorm, SwiGLU, no biases."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import nnx

from policies.configs import PolicyConfig
from policies.lora import LoRALinear, dense_settings


class RMSNorm(nnx.Module):
    def __init__(self, dim: int, eps: float, *, param_dtype):
        self.eps = eps
        self.weight = nnx.Param(jnp.ones((dim,), param_dtype))

    def __call__(self, x):
        x32 = x.astype(jnp.float32)
        x32 = x32 * jax.lax.rsqrt(jnp.mean(x32 * x32, axis=-1, keepdims=True) + self.eps)
        return self.weight[...].astype(x.dtype) * x32.astype(x.dtype)


def rope(x: jax.Array, positions: jax.Array, theta: float) -> jax.Array:
    """Rotate-half RoPE. x (B, L, heads, head_dim), positions int (B, L)."""
    dim = x.shape[-1]
    inv_freq = 1.0 / (theta ** (jnp.arange(0, dim, 2, dtype=jnp.float32) / dim))
    freqs = positions.astype(jnp.float32)[..., None] * inv_freq
    emb = jnp.concatenate([freqs, freqs], axis=-1)[:, :, None, :]
    cos, sin = jnp.cos(emb), jnp.sin(emb)
    x32 = x.astype(jnp.float32)
    rotated = jnp.concatenate([-x32[..., dim // 2 :], x32[..., : dim // 2]], axis=-1)
    return (x32 * cos + rotated * sin).astype(x.dtype)


class LlamaBlock(nnx.Module):
    def __init__(self, cfg: PolicyConfig, *, rngs):
        llm = cfg.llm
        dense = dense_settings(cfg, rngs=rngs, use_bias=False)
        self.heads, self.theta = llm.heads, llm.rope_theta
        self.input_layernorm = RMSNorm(llm.hidden, llm.rms_eps, param_dtype=cfg.frozen_dtype)
        self.q_proj = LoRALinear(llm.hidden, llm.hidden, **dense)
        self.k_proj = LoRALinear(llm.hidden, llm.hidden, **dense)
        self.v_proj = LoRALinear(llm.hidden, llm.hidden, **dense)
        self.o_proj = LoRALinear(llm.hidden, llm.hidden, **dense)
        self.post_attention_layernorm = RMSNorm(llm.hidden, llm.rms_eps, param_dtype=cfg.frozen_dtype)
        self.gate_proj = LoRALinear(llm.hidden, llm.mlp_dim, **dense)
        self.up_proj = LoRALinear(llm.hidden, llm.mlp_dim, **dense)
        self.down_proj = LoRALinear(llm.mlp_dim, llm.hidden, **dense)

    def __call__(self, x, positions, attention_mask):
        batch, length, hidden = x.shape
        h = self.input_layernorm(x)
        split = lambda y: y.reshape(batch, length, self.heads, hidden // self.heads)  # noqa: E731
        q = rope(split(self.q_proj(h)), positions, self.theta)
        k = rope(split(self.k_proj(h)), positions, self.theta)
        v = split(self.v_proj(h))
        attn = jax.nn.dot_product_attention(q, k, v, mask=attention_mask)
        x = x + self.o_proj(attn.reshape(batch, length, hidden))
        h = self.post_attention_layernorm(x)
        return x + self.down_proj(jax.nn.silu(self.gate_proj(h)) * self.up_proj(h))


class Llama(nnx.Module):
    def __init__(self, cfg: PolicyConfig, *, rngs):
        llm = cfg.llm
        self.remat = cfg.remat
        self.embed_tokens = nnx.Embed(
            llm.vocab_size, llm.hidden, dtype=cfg.compute_dtype, param_dtype=cfg.frozen_dtype, rngs=rngs
        )
        self.layers = nnx.List([LlamaBlock(cfg, rngs=rngs) for _ in range(llm.layers)])
        self.norm = RMSNorm(llm.hidden, llm.rms_eps, param_dtype=cfg.frozen_dtype)

    def __call__(self, embeds, positions, valid):
        """embeds (B, L, D), positions int (B, L), valid bool (B, L) -> final post-norm states (B, L, D).

        Fully bidirectional: every query attends to every valid key (padding keys masked)."""
        mask = jnp.broadcast_to(valid[:, None, None, :], (valid.shape[0], 1, valid.shape[1], valid.shape[1]))
        call = nnx.remat(LlamaBlock.__call__) if self.remat else LlamaBlock.__call__
        x = embeds
        for layer in self.layers:
            x = call(layer, x, positions, mask)
        return self.norm(x)
