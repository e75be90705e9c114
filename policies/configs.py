"""Policy configurations: `tiny` (CPU tests), `small` (one GPU, from scratch), `openvla-7b` (exact shapes)."""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp

from mjx_cdpr.config import ACTION_DIM, CAMERAS, PROPRIO_DIM

DINO_MEAN = (0.485, 0.456, 0.406)
DINO_STD = (0.229, 0.224, 0.225)
SIGLIP_MEAN = (0.5, 0.5, 0.5)
SIGLIP_STD = (0.5, 0.5, 0.5)

AUX_SOURCES = ("actions", "vision", "keypoints")
POS_EMBEDS = ("learned", "sincos")
_DTYPES = {"float32": jnp.float32, "bfloat16": jnp.bfloat16, "float16": jnp.float16}
# The smallest value of each size field of the model's layers (every one an int); 0 turns a part off where it is
# allowed. (num_images, action_dim, chunk and camera_size: checked at the end of PolicyConfig.__post_init__.)
_VIT_SIZES = {"width": 1, "depth": 2, "heads": 1, "mlp_dim": 1, "num_registers": 0}
_LLM_SIZES = {"vocab_size": 1, "hidden": 1, "layers": 1, "heads": 1, "mlp_dim": 1}
_SIZES = {
    "tower_size": 1,
    "patch_size": 1,
    "projector_dim": 1,
    "proprio_dim": 0,
    "head_hidden": 1,
    "head_blocks": 0,
    "lora_rank": 0,
    "aux_keypoints": 1,
}


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check_kinds(owner: str, config) -> None:
    """Every field of the kind its annotation names (bool, int, float, str, a tuple of numbers), before anything
    compares or divides them: YAML's `use_film: "false"` or `1` is not a bool, `log_std_init: abc` not a number."""
    for field in dataclasses.fields(config):
        value, kind = getattr(config, field.name), field.type
        if kind == "bool":
            ok, allowed = isinstance(value, bool), "true or false"
        elif kind == "int":
            ok, allowed = isinstance(value, int) and not isinstance(value, bool), "an int"
        elif kind == "float":
            ok, allowed = _is_number(value), "a finite number"
        elif kind == "str":
            ok, allowed = isinstance(value, str), "a string"
        elif kind.startswith("tuple[float"):
            size = kind.count("float")
            ok = isinstance(value, (tuple, list)) and len(value) == size
            ok, allowed = ok and all(map(_is_number, value)), f"{size} finite numbers"
        else:  # a nested config: checked on its own
            continue
        if not ok:
            raise ValueError(f"{owner}.{field.name}={value!r} is invalid: must be {allowed}")


def _check_sizes(owner: str, config, sizes: dict) -> None:
    for name, lo in sizes.items():
        value = getattr(config, name)
        if not (isinstance(value, int) and not isinstance(value, bool) and value >= lo):
            why = " (features come from block depth-2)" if name == "depth" else ""
            raise ValueError(f"{owner}.{name}={value!r} is invalid: must be an int >= {lo}{why}")


@dataclasses.dataclass(frozen=True)
class ViTConfig:
    """One vision tower. `depth` counts the checkpoint's blocks; features come from block depth-2,
    so only the first depth-1 blocks are built and run."""

    width: int
    depth: int
    heads: int
    mlp_dim: int
    num_registers: int = 0
    has_cls: bool = False
    layer_scale: bool = False
    mean: tuple[float, float, float] = SIGLIP_MEAN
    std: tuple[float, float, float] = SIGLIP_STD
    ln_eps: float = 1e-6

    @property
    def num_blocks_used(self) -> int:
        return self.depth - 1

    @property
    def num_prefix_tokens(self) -> int:
        return int(self.has_cls) + self.num_registers


@dataclasses.dataclass(frozen=True)
class LlamaConfig:
    vocab_size: int
    hidden: int
    layers: int
    heads: int
    mlp_dim: int
    rope_theta: float = 10000.0
    rms_eps: float = 1e-6

    @property
    def head_dim(self) -> int:
        return self.hidden // self.heads


@dataclasses.dataclass(frozen=True)
class PolicyConfig:
    name: str
    dino: ViTConfig
    siglip: ViTConfig
    llm: LlamaConfig
    tower_size: int = 224  # tower input resolution
    patch_size: int = 14
    camera_size: int = 224  # camera resolution the model accepts (resized in-graph to tower_size)
    num_images: int = len(CAMERAS)  # overview, then wrist
    projector_dim: int = 8704  # fc1 width of the fused GELU projector
    action_dim: int = ACTION_DIM
    chunk: int = 8
    proprio_dim: int = PROPRIO_DIM  # 0: no proprio token
    head_hidden: int = 4096  # MLPResNet and value-head width
    head_blocks: int = 2
    use_film: bool = False
    value_head: bool = True
    value_detach: bool = True  # value head on stop-gradient features (its loss leaves LoRA alone)
    critic_dim: int = 0  # > 0: the value head also reads a simulator-state vector of this size (training only)
    aux_dim: int = 0  # > 0: an auxiliary head predicts a vector of this size (the target's offset); its loss
    # shapes the shared trunk in training; the action head reads it only with aux_to_action
    # what the auxiliary head reads: "actions", the action-token states after the LLM (the whole trunk learns from
    # it), "vision", the mean of the projected image tokens (the towers and projector only, no LLM pass), or
    # "keypoints", the mean token beside aux_keypoints instruction-queried spatial-softmax points of each camera
    # (policies.heads.KeypointPool; no LLM pass either)
    aux_source: str = "actions"
    aux_keypoints: int = 4
    # True: the action head also reads the auxiliary head's prediction (a Linear of it is added to its first layer;
    # stop-gradient, so only the auxiliary loss shapes what it predicts). The prediction is computed from the
    # cameras and the instruction, as every actor input is. Needs aux_dim
    aux_to_action: bool = False
    # "learned": the towers' learned position embeddings only (the checkpoints'); "sincos": plus fixed 2D sine-cosine
    # features of unit scale, so a from-scratch tower can tell where a patch is before it has learned to
    pos_embed: str = "learned"
    lora_rank: int = 32  # 0: no LoRA adapters
    lora_alpha: float = 16.0
    train_proprio: bool = True
    train_base: bool = False  # True: every weight trains (from scratch), not only LoRA + heads
    log_std_init: float = -1.2
    bos_id: int = 1
    eos_id: int = 2
    pad_id: int = 32000
    dtype: str = "float32"  # compute dtype
    param_dtype: str = "float32"  # trainable params (LoRA, heads, log-std)
    base_dtype: str = "float32"  # frozen base weights
    remat: bool = False

    def __post_init__(self):
        _check_kinds("PolicyConfig", self)  # kinds first: the checks below compare, divide and look them up
        for tower in ("dino", "siglip", "llm"):
            _check_kinds(tower, getattr(self, tower))
        for field in ("dtype", "param_dtype", "base_dtype"):
            if getattr(self, field) not in _DTYPES:
                raise ValueError(f"PolicyConfig.{field}={getattr(self, field)!r}; valid: {sorted(_DTYPES)}")
        _check_sizes("PolicyConfig", self, _SIZES)  # sizes first: the checks below divide by them
        for tower in ("dino", "siglip"):
            _check_sizes(tower, getattr(self, tower), _VIT_SIZES)
        _check_sizes("llm", self.llm, _LLM_SIZES)
        for name in ("bos_id", "eos_id", "pad_id"):  # rows of the token table
            value = getattr(self, name)
            if not 0 <= value < self.llm.vocab_size:
                raise ValueError(
                    f"PolicyConfig.{name}={value!r} is invalid: must be an int in [0, llm.vocab_size="
                    f"{self.llm.vocab_size}) (a row of the token table)"
                )
        if self.tower_size % self.patch_size:
            raise ValueError(f"tower_size {self.tower_size} is not a multiple of patch_size {self.patch_size}")
        for tower in ("dino", "siglip"):
            vit = getattr(self, tower)
            if vit.width % vit.heads:
                raise ValueError(f"{tower}.width {vit.width} not divisible by heads {vit.heads}")
        if self.llm.hidden % self.llm.heads or self.llm.head_dim % 2:
            raise ValueError(f"llm.hidden {self.llm.hidden} / heads {self.llm.heads} must give an even head dim")
        for name in ("num_images", "action_dim", "chunk", "camera_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"PolicyConfig.{name} must be >= 1, got {getattr(self, name)}")
        for name, allowed in (("aux_source", AUX_SOURCES), ("pos_embed", POS_EMBEDS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"PolicyConfig.{name}={getattr(self, name)!r} is invalid: must be one of {allowed}")
        for name in ("critic_dim", "aux_dim"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise ValueError(f"PolicyConfig.{name} must be an int >= 0, got {value!r}")
        if self.aux_to_action and not self.aux_dim:
            raise ValueError("PolicyConfig.aux_to_action needs aux_dim > 0 (an auxiliary head to read)")
        if self.critic_dim and not self.value_head:
            raise ValueError(
                f"PolicyConfig.critic_dim={self.critic_dim} needs value_head=True (it feeds the value head)"
            )

    @property
    def compute_dtype(self):
        return _DTYPES[self.dtype]

    @property
    def trainable_dtype(self):
        return _DTYPES[self.param_dtype]

    @property
    def frozen_dtype(self):
        return _DTYPES[self.base_dtype]

    @property
    def patches_per_image(self) -> int:
        return (self.tower_size // self.patch_size) ** 2

    @property
    def vision_dim(self) -> int:
        return self.dino.width + self.siglip.width

    @property
    def num_action_tokens(self) -> int:
        return self.chunk * self.action_dim

    def sequence_length(self, prompt_len: int) -> int:
        """Multimodal sequence length for prompt tokens of length `prompt_len` (BOS included)."""
        return (
            prompt_len
            + self.num_images * self.patches_per_image
            + int(self.proprio_dim > 0)
            + self.num_action_tokens
            + 1
        )


def _openvla_7b() -> PolicyConfig:
    return PolicyConfig(
        name="openvla-7b",
        dino=ViTConfig(
            width=1024,
            depth=24,
            heads=16,
            mlp_dim=4096,
            num_registers=4,
            has_cls=True,
            layer_scale=True,
            mean=DINO_MEAN,
            std=DINO_STD,
        ),
        siglip=ViTConfig(width=1152, depth=27, heads=16, mlp_dim=4304),
        llm=LlamaConfig(vocab_size=32064, hidden=4096, layers=32, heads=32, mlp_dim=11008),
        tower_size=224,
        patch_size=14,
        camera_size=224,
        projector_dim=8704,
        head_hidden=4096,
        dtype="bfloat16",
        param_dtype="float32",
        base_dtype="bfloat16",
        remat=True,
    )


def _small() -> PolicyConfig:
    """From scratch on one GPU in minutes: OpenVLA-OFT's layout (two towers, fused projector, Llama,
    parallel decoding, heads) at about 1.1 GFLOP per decision with two 64 px cameras (8 px patches:
    64 tokens a camera), computed in bfloat16 with float32 weights."""
    from policies.tokenizer import WORD_VOCAB_SIZE

    return PolicyConfig(
        name="small",
        dino=ViTConfig(
            width=128,
            depth=3,
            heads=2,
            mlp_dim=512,
            num_registers=4,
            has_cls=True,
            layer_scale=True,
            mean=DINO_MEAN,
            std=DINO_STD,
        ),
        siglip=ViTConfig(width=128, depth=3, heads=2, mlp_dim=512),
        llm=LlamaConfig(vocab_size=WORD_VOCAB_SIZE, hidden=192, layers=4, heads=3, mlp_dim=576),
        tower_size=64,
        patch_size=8,
        camera_size=64,
        projector_dim=384,
        head_hidden=192,
        lora_rank=0,
        train_base=True,
        dtype="bfloat16",
        bos_id=1,
        eos_id=2,
        pad_id=4,
    )


def _tiny() -> PolicyConfig:
    from policies.tokenizer import WORD_VOCAB_SIZE

    return PolicyConfig(
        name="tiny",
        dino=ViTConfig(
            width=32,
            depth=3,
            heads=2,
            mlp_dim=64,
            num_registers=2,
            has_cls=True,
            layer_scale=True,
            mean=DINO_MEAN,
            std=DINO_STD,
        ),
        siglip=ViTConfig(width=32, depth=3, heads=2, mlp_dim=64),
        llm=LlamaConfig(vocab_size=WORD_VOCAB_SIZE, hidden=64, layers=2, heads=4, mlp_dim=128),
        tower_size=32,
        patch_size=8,
        camera_size=32,
        projector_dim=96,
        head_hidden=64,
        lora_rank=4,
        lora_alpha=8.0,
        bos_id=1,
        eos_id=2,
        pad_id=4,
    )


_FACTORIES = {"tiny": _tiny, "small": _small, "openvla-7b": _openvla_7b}
CONFIG_NAMES = tuple(_FACTORIES)


def get_config(name: str, **overrides) -> PolicyConfig:
    """A named config with field overrides; nested tower/LLM fields take `dino=dict(...)` etc."""
    if name not in _FACTORIES:
        raise ValueError(f"unknown policy config {name!r}; valid names: {', '.join(CONFIG_NAMES)}")
    cfg = _FACTORIES[name]()
    fields = {f.name for f in dataclasses.fields(PolicyConfig)}
    unknown = set(overrides) - fields
    if unknown:
        raise ValueError(f"unknown PolicyConfig field(s) {sorted(unknown)}; valid: {sorted(fields)}")
    for nested in ("dino", "siglip", "llm"):
        if nested not in overrides:
            continue
        current, value = getattr(cfg, nested), overrides[nested]
        valid = sorted(f.name for f in dataclasses.fields(current))
        if isinstance(value, dict):
            unknown = set(value) - set(valid)
            if unknown:
                raise ValueError(f"unknown {nested} field(s) {sorted(unknown)}; valid: {valid}")
            overrides[nested] = dataclasses.replace(current, **value)
        elif not isinstance(value, type(current)):
            raise ValueError(
                f"{nested}={value!r} is invalid: must be a mapping of {nested} fields ({', '.join(valid)})"
            )
    return dataclasses.replace(cfg, **overrides)
