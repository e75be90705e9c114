"""LoRA as in OpenVLA-OFT: y = x W + b + (alpha / r) * (x A) B, Gaussian A, zero B, base W frozen."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import nnx

# LeCun normal without truncation: same variance, and far cheaper to compile per shape on CPU.
DENSE_INIT = nnx.initializers.variance_scaling(1.0, "fan_in", "normal")


def dense_settings(cfg, *, rngs, **extra) -> dict:
    """LoRALinear keyword arguments of a policy config (adapter rank and alpha, compute, frozen and
    trainable dtypes): the one place the towers, projector and Llama take them from."""
    return dict(
        rank=cfg.lora_rank,
        alpha=cfg.lora_alpha,
        dtype=cfg.compute_dtype,
        param_dtype=cfg.frozen_dtype,
        lora_dtype=cfg.trainable_dtype,
        rngs=rngs,
        **extra,
    )


class LoRAParam(nnx.Param):
    """A low-rank adapter factor; the only variable type the LoRA optimiser updates inside base layers."""


class LoRALinear(nnx.Module):
    """Dense layer with an optional LoRA adapter (rank 0: plain dense). kernel is [in, out]."""

    def __init__(
        self,
        in_features: int,
        out_features: int,
        *,
        use_bias: bool = True,
        rank: int = 0,
        alpha: float = 16.0,
        dtype=jnp.float32,
        param_dtype=jnp.float32,
        lora_dtype=jnp.float32,
        rngs,
    ):
        self.in_features, self.out_features = in_features, out_features
        self.dtype = dtype
        kernel_key, lora_key = jax.random.split(rngs.params())
        self.kernel = nnx.Param(DENSE_INIT(kernel_key, (in_features, out_features), param_dtype))
        self.bias = nnx.Param(jnp.zeros((out_features,), param_dtype)) if use_bias else None
        self.rank = rank
        self.scale = alpha / rank if rank else 0.0
        if rank:
            self.lora_a = LoRAParam(jax.random.normal(lora_key, (in_features, rank), lora_dtype) / rank)
            self.lora_b = LoRAParam(jnp.zeros((rank, out_features), lora_dtype))

    def __call__(self, x: jax.Array) -> jax.Array:
        x = x.astype(self.dtype)
        y = x @ self.kernel[...].astype(self.dtype)
        if self.rank:
            y = y + ((x @ self.lora_a[...].astype(self.dtype)) @ self.lora_b[...].astype(self.dtype)) * self.scale
        if self.bias is not None:
            y = y + self.bias[...].astype(self.dtype)
        return y

    def merged_kernel(self) -> jax.Array:
        """Base kernel with the adapter folded in (float32)."""
        kernel = self.kernel[...].astype(jnp.float32)
        if self.rank:
            kernel = kernel + self.scale * (self.lora_a[...].astype(jnp.float32) @ self.lora_b[...].astype(jnp.float32))
        return kernel


def merge_lora(model: nnx.Module) -> None:
    """Fold every adapter into its base kernel in place and zero B (output unchanged)."""
    for _, module in nnx.iter_graph(model):
        if isinstance(module, LoRALinear) and module.rank:
            module.kernel[...] = module.merged_kernel().astype(module.kernel[...].dtype)
            module.lora_b[...] = jnp.zeros_like(module.lora_b[...])
