"""OFT heads (L1 MLPResNet action head, proprio projector) and the RL value head (spec §4, §8)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from policies.configs import PolicyConfig
from policies.lora import DENSE_INIT

# RL policy output layer: small init so the pre-tanh mean starts near 0 (unsaturated, high entropy) whatever
# the instruction; pretrained OFT weights loaded over it (from_state_dict) are unaffected.
ACTION_OUT_INIT = nnx.initializers.variance_scaling(1e-4, "fan_in", "normal")  # std 0.01x DENSE_INIT's


class MLPResNetBlock(nnx.Module):
    """x + ReLU(Linear(LayerNorm(x))); checkpoint names ffn.0 (LayerNorm), ffn.1 (Linear)."""

    def __init__(self, dim: int, *, dtype, param_dtype, rngs):
        self.norm = nnx.LayerNorm(dim, epsilon=1e-5, dtype=dtype, param_dtype=param_dtype, rngs=rngs)
        self.linear = nnx.Linear(dim, dim, dtype=dtype, param_dtype=param_dtype, kernel_init=DENSE_INIT, rngs=rngs)

    def __call__(self, x):
        return x + jax.nn.relu(self.linear(self.norm(x)))


class L1ActionHead(nnx.Module):
    """MLPResNet: LayerNorm(action_dim*D) -> Linear(head_hidden) -> ReLU -> blocks -> LayerNorm
    -> Linear(action_dim)."""

    def __init__(self, cfg: PolicyConfig, *, rngs):
        kw = dict(dtype=cfg.compute_dtype, param_dtype=cfg.trainable_dtype, rngs=rngs)
        dense = dict(kw, kernel_init=DENSE_INIT)
        in_dim = cfg.action_dim * cfg.llm.hidden
        self.layer_norm1 = nnx.LayerNorm(in_dim, epsilon=1e-5, **kw)
        self.fc1 = nnx.Linear(in_dim, cfg.head_hidden, **dense)
        self.blocks = nnx.List([MLPResNetBlock(cfg.head_hidden, **kw) for _ in range(cfg.head_blocks)])
        self.layer_norm2 = nnx.LayerNorm(cfg.head_hidden, epsilon=1e-5, **kw)
        self.fc2 = nnx.Linear(cfg.head_hidden, cfg.action_dim, **kw, kernel_init=ACTION_OUT_INIT)

    def __call__(self, action_states, extra=None):
        """(B, chunk, action_dim * D) [, (B, head_hidden) added to the first layer] -> (B, chunk, action_dim)."""
        x = self.fc1(self.layer_norm1(action_states))
        if extra is not None:
            x = x + extra[:, None, :]
        x = jax.nn.relu(x)
        for block in self.blocks:
            x = block(x)
        return self.fc2(self.layer_norm2(x))


class ProprioProjector(nnx.Module):
    """Linear(P -> D), GELU, Linear(D -> D): one LLM token."""

    def __init__(self, cfg: PolicyConfig, *, rngs):
        kw = dict(dtype=cfg.compute_dtype, param_dtype=cfg.trainable_dtype, rngs=rngs, kernel_init=DENSE_INIT)
        self.fc1 = nnx.Linear(cfg.proprio_dim, cfg.llm.hidden, **kw)
        self.fc2 = nnx.Linear(cfg.llm.hidden, cfg.llm.hidden, **kw)

    def __call__(self, proprio):
        return self.fc2(jax.nn.gelu(self.fc1(proprio), approximate=False))


class ValueHead(nnx.Module):
    """Final states of the first action_dim placeholders (flattened) -> LayerNorm -> Linear -> GELU -> Linear(1).
    With cfg.critic_dim, a Linear of the simulator-state vector is added before the GELU (asymmetric critic)."""

    def __init__(self, cfg: PolicyConfig, *, rngs):
        kw = dict(dtype=cfg.compute_dtype, param_dtype=cfg.trainable_dtype, rngs=rngs)
        dense = dict(kw, kernel_init=DENSE_INIT)
        in_dim = cfg.action_dim * cfg.llm.hidden
        self.norm = nnx.LayerNorm(in_dim, epsilon=1e-5, **kw)
        self.fc1 = nnx.Linear(in_dim, cfg.head_hidden, **dense)
        self.critic = nnx.Linear(cfg.critic_dim, cfg.head_hidden, **dense) if cfg.critic_dim else None
        self.fc2 = nnx.Linear(cfg.head_hidden, 1, **dense)

    def __call__(self, states, critic_obs=None):
        """(B, action_dim * D) [, (B, critic_dim)] -> (B,)."""
        h = self.fc1(self.norm(states))
        if self.critic is not None:
            if critic_obs is None:
                raise ValueError("this value head reads simulator state (critic_dim > 0): pass critic_obs")
            h = h + self.critic(critic_obs.astype(h.dtype))
        return self.fc2(jax.nn.gelu(h, approximate=False))[:, 0]


def patch_centres(grid: int) -> np.ndarray:
    """(grid * grid, 2) (column, row) centres of the row-major patches, in [-1, 1] (the image's edges at +-1)."""
    centre = (np.arange(grid) + 0.5) / grid * 2.0 - 1.0
    rows, cols = np.meshgrid(centre, centre, indexing="ij")
    return np.stack([cols.reshape(-1), rows.reshape(-1)], axis=-1).astype(np.float32)


class KeypointPool(nnx.Module):
    """Instruction-queried spatial softmax over each camera's projected image tokens (cfg.aux_source "keypoints"):
    each of cfg.aux_keypoints queries, a Linear of the prompt's mean token embedding, scores every patch of a
    camera against a Linear key of its token; the softmax over the camera's patches gives the expected patch centre
    (a point of the image, in [-1, 1]^2) and the attended token. Where a mean token dilutes the named object among
    every patch, a point that the instruction steers reads its position directly."""

    KEY_DIM = 32

    def __init__(self, cfg: PolicyConfig, *, rngs):
        self.cfg = cfg
        kw = dict(dtype=cfg.compute_dtype, param_dtype=cfg.trainable_dtype, rngs=rngs, kernel_init=DENSE_INIT)
        self.keys = nnx.Linear(cfg.llm.hidden, self.KEY_DIM, **kw)
        self.queries = nnx.Linear(cfg.llm.hidden, cfg.aux_keypoints * self.KEY_DIM, **kw)
        self.centres = nnx.data(patch_centres(cfg.tower_size // cfg.patch_size))

    @staticmethod
    def out_dim(cfg: PolicyConfig) -> int:
        points = cfg.num_images * cfg.aux_keypoints
        return points * (2 + cfg.llm.hidden) + cfg.llm.hidden

    def __call__(self, image_tokens, instruction):
        """(B, num_images * patches, D) tokens, (B, D) instruction embedding -> (B, out_dim): per camera and query
        the expected patch centre (2) and the attended token (D), then the mean token (D)."""
        cfg = self.cfg
        batch, _, width = image_tokens.shape
        tokens = image_tokens.reshape(batch, cfg.num_images, cfg.patches_per_image, width)
        keys = self.keys(tokens)
        queries = self.queries(instruction.astype(tokens.dtype)).reshape(batch, cfg.aux_keypoints, self.KEY_DIM)
        logits = jnp.einsum("bnpd,bkd->bnkp", keys, queries).astype(jnp.float32) / np.sqrt(self.KEY_DIM)
        weights = jax.nn.softmax(logits, axis=-1)
        points = jnp.einsum("bnkp,pc->bnkc", weights, jnp.asarray(self.centres))
        attended = jnp.einsum("bnkp,bnpd->bnkd", weights.astype(tokens.dtype), tokens)
        parts = [points.astype(tokens.dtype).reshape(batch, -1), attended.reshape(batch, -1), tokens.mean(axis=(1, 2))]
        return jnp.concatenate(parts, axis=-1)


class AuxHead(nnx.Module):
    """What cfg.aux_source names -> LayerNorm -> Linear -> GELU -> Linear(aux_dim): a training-time prediction (the
    target's offset from the tool) whose loss reaches the shared trunk. "actions": the same placeholder states as
    the value head; "vision": the mean projected image token; "keypoints": that token beside KeypointPool's points.
    With cfg.aux_to_action, `to_action` maps the prediction to what the action head adds to its first layer."""

    def __init__(self, cfg: PolicyConfig, *, rngs):
        kw = dict(dtype=cfg.compute_dtype, param_dtype=cfg.trainable_dtype, rngs=rngs)
        dense = dict(kw, kernel_init=DENSE_INIT)
        self.source = cfg.aux_source
        self.pool = KeypointPool(cfg, rngs=rngs) if cfg.aux_source == "keypoints" else None
        in_dim = {
            "actions": cfg.action_dim * cfg.llm.hidden,
            "vision": cfg.llm.hidden,
            "keypoints": KeypointPool.out_dim(cfg),
        }[cfg.aux_source]
        self.norm = nnx.LayerNorm(in_dim, epsilon=1e-5, **kw)
        self.fc1 = nnx.Linear(in_dim, cfg.head_hidden, **dense)
        self.fc2 = nnx.Linear(cfg.head_hidden, cfg.aux_dim, **dense)
        self.to_action = nnx.Linear(cfg.aux_dim, cfg.head_hidden, **dense) if cfg.aux_to_action else None

    def __call__(self, head_states, image_tokens, instruction):
        """(B, action_dim * D) action-token states, (B, tokens, D) projected image tokens, (B, D) the prompt's mean
        token embedding -> (B, aux_dim), from the part cfg.aux_source names."""
        if self.source == "actions":
            states = head_states
        elif self.source == "vision":
            states = image_tokens.mean(axis=1)
        else:
            states = self.pool(image_tokens, instruction)
        return self.fc2(jax.nn.gelu(self.fc1(self.norm(states)), approximate=False))
