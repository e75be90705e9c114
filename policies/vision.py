"""The fused DINOv2-with-registers + SigLIP vision backbone (spec §1), with in-graph preprocessing."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from policies.configs import PolicyConfig, ViTConfig
from policies.lora import DENSE_INIT, LoRALinear, dense_settings


def _gelu(x):
    return jax.nn.gelu(x, approximate=False)


class FiLM(nnx.Module):
    """x * (1 + gamma) + beta with gamma, beta = Linear(llm_dim -> width)(language embedding)."""

    def __init__(self, cond_dim: int, width: int, *, dtype, param_dtype, rngs):
        kw = dict(dtype=dtype, param_dtype=param_dtype, kernel_init=DENSE_INIT, rngs=rngs)
        self.scale = nnx.Linear(cond_dim, width, **kw)
        self.shift = nnx.Linear(cond_dim, width, **kw)

    def __call__(self, x, cond):
        gamma = self.scale(cond)[:, None, :]
        beta = self.shift(cond)[:, None, :]
        return x * (1 + gamma) + beta


class ViTBlock(nnx.Module):
    def __init__(self, vit: ViTConfig, cfg: PolicyConfig, *, rngs):
        dense = dense_settings(cfg, rngs=rngs)
        norm = dict(epsilon=vit.ln_eps, dtype=cfg.compute_dtype, param_dtype=cfg.frozen_dtype, rngs=rngs)
        self.heads = vit.heads
        self.norm1 = nnx.LayerNorm(vit.width, **norm)
        self.qkv = LoRALinear(vit.width, 3 * vit.width, **dense)
        self.proj = LoRALinear(vit.width, vit.width, **dense)
        self.norm2 = nnx.LayerNorm(vit.width, **norm)
        self.fc1 = LoRALinear(vit.width, vit.mlp_dim, **dense)
        self.fc2 = LoRALinear(vit.mlp_dim, vit.width, **dense)
        if vit.layer_scale:
            self.ls1 = nnx.Param(jnp.ones((vit.width,), cfg.frozen_dtype))
            self.ls2 = nnx.Param(jnp.ones((vit.width,), cfg.frozen_dtype))
        else:
            self.ls1 = self.ls2 = None
        self.film = (
            FiLM(cfg.llm.hidden, vit.width, dtype=cfg.compute_dtype, param_dtype=cfg.trainable_dtype, rngs=rngs)
            if cfg.use_film
            else None
        )

    def attention(self, x):
        batch, tokens, width = x.shape
        qkv = self.qkv(x).reshape(batch, tokens, 3, self.heads, width // self.heads)
        out = jax.nn.dot_product_attention(qkv[:, :, 0], qkv[:, :, 1], qkv[:, :, 2])
        return self.proj(out.reshape(batch, tokens, width))

    def __call__(self, x, film_cond=None):
        h = self.attention(self.norm1(x))
        x = x + (h * self.ls1[...].astype(h.dtype) if self.ls1 is not None else h)
        if self.film is not None:
            x = self.film(x, film_cond)
        h = self.fc2(_gelu(self.fc1(self.norm2(x))))
        return x + (h * self.ls2[...].astype(h.dtype) if self.ls2 is not None else h)


def sincos_2d(grid: int, width: int) -> np.ndarray:
    """(1, grid * grid, width) fixed 2D sine-cosine position features of the row-major patches (as the patch
    embedding flattens them): a quarter of the channels each sin and cos of the column and of the row, at MAE's
    geometric frequencies from half a period over the grid down; the rest zero. Entries in [-1, 1]."""
    quarter = width // 4
    freqs = np.pi / grid / 10000.0 ** (np.arange(quarter) / max(quarter, 1))
    rows, cols = np.meshgrid(np.arange(grid), np.arange(grid), indexing="ij")
    parts = []
    for coord in (cols.reshape(-1), rows.reshape(-1)):
        angle = coord[:, None] * freqs[None]
        parts += [np.sin(angle), np.cos(angle)]
    table = np.concatenate(parts, axis=1)
    return np.pad(table, ((0, 0), (0, width - table.shape[1]))).astype(np.float32)[None]


class ViT(nnx.Module):
    """timm-style ViT returning the raw output of block depth-2 without prefix tokens."""

    def __init__(self, vit: ViTConfig, cfg: PolicyConfig, *, rngs):
        self.vit, self.remat = vit, cfg.remat
        p, width, fdt = cfg.patch_size, vit.width, cfg.frozen_dtype
        self.patch_embed = nnx.Conv(
            3,
            width,
            kernel_size=(p, p),
            strides=(p, p),
            padding="VALID",
            dtype=cfg.compute_dtype,
            param_dtype=fdt,
            kernel_init=DENSE_INIT,
            rngs=rngs,
        )
        init = nnx.initializers.normal(0.02)
        self.cls_token = nnx.Param(init(rngs.params(), (1, 1, width), fdt)) if vit.has_cls else None
        self.reg_token = (
            nnx.Param(init(rngs.params(), (1, vit.num_registers, width), fdt)) if vit.num_registers else None
        )
        self.pos_embed = nnx.Param(init(rngs.params(), (1, cfg.patches_per_image, width), fdt))
        self.blocks = nnx.List([ViTBlock(vit, cfg, rngs=rngs) for _ in range(vit.num_blocks_used)])
        grid = cfg.tower_size // cfg.patch_size
        self.fixed_pos = nnx.data(sincos_2d(grid, width) if cfg.pos_embed == "sincos" else None)

    def __call__(self, pixels, film_cond=None):
        """pixels: normalised float (N, H, W, 3) -> (N, patches, width)."""
        x = self.patch_embed(pixels)
        n = x.shape[0]
        x = x.reshape(n, -1, x.shape[-1]) + self.pos_embed[...].astype(x.dtype)
        if self.fixed_pos is not None:
            x = x + self.fixed_pos.astype(x.dtype)
        prefix = [t[...].astype(x.dtype) for t in (self.cls_token, self.reg_token) if t is not None]
        if prefix:
            prefix = jnp.concatenate(prefix, axis=1)
            x = jnp.concatenate([jnp.broadcast_to(prefix, (n,) + prefix.shape[1:]), x], axis=1)
        call = nnx.remat(ViTBlock.__call__) if self.remat else ViTBlock.__call__
        for block in self.blocks:
            x = call(block, x, film_cond)
        return x[:, self.vit.num_prefix_tokens :]


def preprocess(images: jax.Array, size: int, mean, std) -> jax.Array:
    """uint8 (N, H, W, 3) -> resized (bicubic, antialiased), [0, 1], normalised float32 (N, size, size, 3)."""
    x = images.astype(jnp.float32) / 255.0
    if x.shape[1:3] != (size, size):
        x = jax.image.resize(x, (x.shape[0], size, size, 3), method="bicubic", antialias=True)
    return (x - jnp.asarray(mean, jnp.float32)) / jnp.asarray(std, jnp.float32)


class FusedVisionBackbone(nnx.Module):
    """featurizer = DINOv2 (channels 0:3 of the checkpoint's 6), fused_featurizer = SigLIP (3:6)."""

    def __init__(self, cfg: PolicyConfig, *, rngs):
        self.cfg = cfg
        self.featurizer = ViT(cfg.dino, cfg, rngs=rngs)
        self.fused_featurizer = ViT(cfg.siglip, cfg, rngs=rngs)

    def __call__(self, images: jax.Array, film_cond=None) -> jax.Array:
        """uint8 (N, H, W, 3) -> patch features (N, patches, dino.width + siglip.width)."""
        cfg = self.cfg
        dino = preprocess(images, cfg.tower_size, cfg.dino.mean, cfg.dino.std).astype(cfg.compute_dtype)
        siglip = preprocess(images, cfg.tower_size, cfg.siglip.mean, cfg.siglip.std).astype(cfg.compute_dtype)
        return jnp.concatenate([self.featurizer(dino, film_cond), self.fused_featurizer(siglip, film_cond)], axis=-1)
