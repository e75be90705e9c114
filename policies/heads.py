"""OFT heads (L1 MLPResNet action head, proprio projector) and the RL value head (spec §4, §8)."""

from __future__ import annotations

import jax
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


class AuxHead(nnx.Module):
    """The same placeholder states as the value head (cfg.aux_source "actions"), or the mean projected image token
    ("vision") -> LayerNorm -> Linear -> GELU -> Linear(aux_dim): a training-time prediction (the target's offset
    from the tool) whose loss reaches the shared trunk. With cfg.aux_to_action, `to_action` maps the prediction to
    what the action head adds to its first layer."""

    def __init__(self, cfg: PolicyConfig, *, rngs):
        kw = dict(dtype=cfg.compute_dtype, param_dtype=cfg.trainable_dtype, rngs=rngs)
        dense = dict(kw, kernel_init=DENSE_INIT)
        in_dim = cfg.llm.hidden if cfg.aux_source == "vision" else cfg.action_dim * cfg.llm.hidden
        self.norm = nnx.LayerNorm(in_dim, epsilon=1e-5, **kw)
        self.fc1 = nnx.Linear(in_dim, cfg.head_hidden, **dense)
        self.fc2 = nnx.Linear(cfg.head_hidden, cfg.aux_dim, **dense)
        self.to_action = nnx.Linear(cfg.aux_dim, cfg.head_hidden, **dense) if cfg.aux_to_action else None

    def __call__(self, states):
        """(B, action_dim * D) or (B, D) -> (B, aux_dim)."""
        return self.fc2(jax.nn.gelu(self.fc1(self.norm(states)), approximate=False))
