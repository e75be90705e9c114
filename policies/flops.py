"""Analytic model FLOPs per forward sample (2 FLOPs per multiply-add of every matmul, attention included;
elementwise ops, norms and LoRA adapters excluded), for MFU."""

from __future__ import annotations

from policies.configs import PolicyConfig, ViTConfig


def _vit_flops(vit: ViTConfig, cfg: PolicyConfig) -> int:
    patches = cfg.patches_per_image
    tokens = patches + vit.num_prefix_tokens
    w = vit.width
    patch_embed = 2 * patches * (cfg.patch_size**2 * 3) * w
    per_block = (
        2 * tokens * w * 3 * w  # qkv
        + 2 * 2 * tokens * tokens * w  # scores + weighted sum
        + 2 * tokens * w * w  # proj
        + 2 * 2 * tokens * w * vit.mlp_dim
    )
    film = 2 * 2 * cfg.llm.hidden * w if cfg.use_film else 0
    return patch_embed + vit.num_blocks_used * (per_block + film)


def forward_flops_per_sample(cfg: PolicyConfig, prompt_len: int) -> int:
    """FLOPs of one model forward for one sample whose token table has width `prompt_len` (BOS included)."""
    if prompt_len < 2:
        raise ValueError(f"prompt_len must be >= 2 (BOS + '▁'), got {prompt_len}")
    d, llm = cfg.llm.hidden, cfg.llm
    patches = cfg.patches_per_image
    vision = cfg.num_images * (_vit_flops(cfg.dino, cfg) + _vit_flops(cfg.siglip, cfg))
    projector = cfg.num_images * patches * 2 * (cfg.vision_dim * cfg.projector_dim + cfg.projector_dim * d + d * d)
    proprio = 2 * (cfg.proprio_dim * d + d * d) if cfg.proprio_dim else 0
    seq = cfg.sequence_length(prompt_len)
    per_layer = 2 * seq * 4 * d * d + 2 * 2 * seq * seq * d + 2 * 3 * seq * d * llm.mlp_dim
    language = llm.layers * per_layer
    h, a = cfg.head_hidden, cfg.action_dim
    head = cfg.chunk * 2 * (a * d * h + cfg.head_blocks * h * h + h * a)
    value = 2 * (a * d * h + cfg.critic_dim * h + h) if cfg.value_head else 0
    aux = 2 * (a * d * h + h * cfg.aux_dim) if cfg.aux_dim else 0
    return int(vision + projector + proprio + language + head + value + aux)


def forward_flops(cfg: PolicyConfig, batch: int, prompt_len: int) -> int:
    """FLOPs of one forward over a batch of `batch` samples."""
    return batch * forward_flops_per_sample(cfg, prompt_len)
