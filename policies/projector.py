"""The fused GELU MLP projector from vision features to LLM embeddings (spec §2)."""

from __future__ import annotations

import jax
from flax import nnx

from policies.configs import PolicyConfig
from policies.lora import LoRALinear, dense_settings


class FusedGELUProjector(nnx.Module):
    """fc1 vision_dim -> projector_dim, GELU, fc2 -> hidden, GELU, fc3 -> hidden; all with bias."""

    def __init__(self, cfg: PolicyConfig, *, rngs):
        dense = dense_settings(cfg, rngs=rngs)
        hidden = cfg.llm.hidden
        self.fc1 = LoRALinear(cfg.vision_dim, cfg.projector_dim, **dense)
        self.fc2 = LoRALinear(cfg.projector_dim, hidden, **dense)
        self.fc3 = LoRALinear(hidden, hidden, **dense)

    def __call__(self, features):
        gelu = lambda x: jax.nn.gelu(x, approximate=False)  # noqa: E731
        return self.fc3(gelu(self.fc2(gelu(self.fc1(features)))))
