"""Random initialisation from abstract shapes and a few small jitted draws, not per-initialiser graphs.

`OpenVLAOFT(cfg, rngs=...)` runs every initialiser as its own threefry graph (eagerly, or all of them
inside one huge jit), which takes minutes for the 7B model (the jit of only its LoRA and head
initialisers took 151 s on a 2-core CPU). Here the shapes come from `nnx.eval_shape`
(no memory; about a second for the 7B) and each leaf is drawn straight onto the default device:

    kernels (LoRALinear, nnx.Linear, nnx.Conv)   std sqrt(1 / fan_in)      (lora.DENSE_INIT)
    the action head's output kernel              std sqrt(1e-4 / fan_in)   (heads.ACTION_OUT_INIT)
    LoRA A                                       std 1 / rank;  LoRA B zero
    token embedding                              std sqrt(1 / hidden)      (nnx.Embed's default)
    ViT cls / register tokens, position table    std 0.02
    biases                                       zero
    LayerNorm and RMSNorm scales, LayerScale     one
    log-std                                      cfg.log_std_init

Random leaves are zero-mean uniform with the std of the model's own (normal) initialiser: uniform costs
half of a normal's draw time on CPU, and the network is as sane (LoRA off at init, an unsaturated action
mean, unit norm scales), only not trained. A parameter without a rule here is an error naming its path.

Programs: one jitted uniform draw per distinct (shape, dtype), with seed, leaf index and std traced
(the 7B's 1807 leaves need 31), and no program for constant leaves (filled on the host, copied). A
single jit returning all 1807 leaves was measured at 55 s of XLA compile on CPU: XLA's compile time
grows with the number of outputs, not with their size. A leaf's key is fold_in(RBG key(seed), its
index among the model's leaves), so `random_state` of a subset draws the values `random_init` draws.

API:
    random_init(cfg, seed=0) -> OpenVLAOFT
    random_state(cfg, seed=0, only=nnx.Param) -> nnx.State of the leaves the NNX filter `only` selects
    init_rules(cfg) -> {state path: (kind, value)}: kind "random" (value: std) or "const" (value: fill)
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from policies.configs import PolicyConfig
from policies.llama import RMSNorm
from policies.lora import LoRALinear
from policies.model import OpenVLAOFT
from policies.vision import ViT, ViTBlock

RANDOM, CONST = "random", "const"
ACTION_OUT_VARIANCE = 1e-4  # heads.ACTION_OUT_INIT: variance_scaling(1e-4, "fan_in", "normal")
TOKEN_STD = 0.02  # vision.ViT: cls / register tokens and position table


def _abstract(cfg: PolicyConfig, seed: int = 0) -> OpenVLAOFT:
    return nnx.eval_shape(lambda: OpenVLAOFT(cfg, rngs=nnx.Rngs(seed)))


def _fan_in_std(shape, variance: float = 1.0) -> float:
    return math.sqrt(variance / math.prod(shape[:-1]))  # kernels are [in, out] or HWIO


def _module_rules(model: OpenVLAOFT) -> dict[tuple, tuple[str, float]]:
    rules: dict[tuple, tuple[str, float]] = {}
    for path, node in nnx.iter_graph(model):
        if not isinstance(node, nnx.Module):
            continue
        path = tuple(path)

        def put(name, kind, value):
            if getattr(node, name, None) is not None:
                rules[path + (name,)] = (kind, value)

        if isinstance(node, LoRALinear):
            put("kernel", RANDOM, _fan_in_std((node.in_features, node.out_features)))
            put("bias", CONST, 0.0)
            if node.rank:
                put("lora_a", RANDOM, 1.0 / node.rank)
                put("lora_b", CONST, 0.0)
        elif isinstance(node, (nnx.Linear, nnx.Conv)):
            variance = ACTION_OUT_VARIANCE if path == ("action_head", "fc2") else 1.0
            put("kernel", RANDOM, _fan_in_std(node.kernel.shape, variance))
            put("bias", CONST, 0.0)
        elif isinstance(node, nnx.LayerNorm):
            put("scale", CONST, 1.0)
            put("bias", CONST, 0.0)
        elif isinstance(node, RMSNorm):
            put("weight", CONST, 1.0)
        elif isinstance(node, nnx.Embed):
            put("embedding", RANDOM, 1.0 / math.sqrt(node.features))
        elif isinstance(node, ViT):
            for name in ("cls_token", "reg_token", "pos_embed"):
                put(name, RANDOM, TOKEN_STD)
        elif isinstance(node, ViTBlock):
            put("ls1", CONST, 1.0)
            put("ls2", CONST, 1.0)
        elif isinstance(node, OpenVLAOFT):
            put("log_std", CONST, float(node.cfg.log_std_init))
    return rules


def init_rules(cfg: PolicyConfig) -> dict[tuple, tuple[str, float]]:
    """{state path: (kind, value)} for every parameter of the model `cfg` builds."""
    return _module_rules(_abstract(cfg))


def _leaves(tree: dict, prefix=()):
    for key, value in tree.items():
        if isinstance(value, dict):
            yield from _leaves(value, prefix + (key,))
        else:
            yield prefix + (key,), value


def _set_leaf(tree: dict, path: tuple, value):
    for key in path[:-1]:
        tree = tree[key]
    tree[path[-1]] = value


@functools.partial(jax.jit, static_argnums=(0, 1))
def _uniform(shape: tuple, dtype: str, seed, index, std):
    """Zero-mean uniform leaf with standard deviation `std`; seed, index and std are traced, so one
    program serves every leaf of this shape and dtype."""
    key = jax.random.fold_in(jax.random.key(seed, impl="rbg"), index)
    return (jax.random.uniform(key, shape, jnp.float32, -1.0, 1.0) * (std * math.sqrt(3.0))).astype(dtype)


def _draw_leaf(spec: tuple, seed: int, index: int) -> jax.Array:
    shape, dtype, kind, value = spec
    if kind == CONST:  # no program: filled on the host and copied (biases, norm scales, LoRA B, log-std)
        return jax.device_put(np.full(shape, value, jnp.dtype(dtype)))
    return _uniform(shape, dtype, seed, index, value)


def leaf_specs(model: OpenVLAOFT, state: nnx.State) -> list[tuple[tuple, tuple]]:
    """[(state path, (shape, dtype name, kind, value))] for every leaf of `state`, in a fixed order."""
    rules = _module_rules(model)
    out = []
    for path, leaf in _leaves(nnx.to_pure_dict(state)):
        if path not in rules:
            name = ".".join(map(str, path))
            raise ValueError(f"random init: no rule for parameter {name} ({leaf.dtype}{tuple(leaf.shape)})")
        kind, value = rules[path]
        out.append((path, (tuple(leaf.shape), jnp.dtype(leaf.dtype).name, kind, value)))
    return out


def _fill(model: OpenVLAOFT, state: nnx.State, seed: int) -> nnx.State:
    # A leaf's key is fold_in(seed, its index among all the model's leaves), so a subset (random_state)
    # draws the same values as the whole model.
    index = {path: i for i, (path, _) in enumerate(_leaves(nnx.to_pure_dict(nnx.state(model))))}
    pure = nnx.to_pure_dict(state)
    for path, spec in leaf_specs(model, state):
        _set_leaf(pure, path, _draw_leaf(spec, seed, index[path]))
    nnx.replace_by_pure_dict(state, pure)
    return state


def random_state(cfg: PolicyConfig, seed: int = 0, only=nnx.Param) -> nnx.State:
    """The leaves selected by the NNX filter `only`, drawn as random_init draws them (same values)."""
    model = _abstract(cfg, seed)
    return _fill(model, nnx.state(model, only), seed)


def random_init(cfg: PolicyConfig, seed: int = 0) -> OpenVLAOFT:
    """The policy with every weight drawn on the default device (see the module docstring)."""
    model = _abstract(cfg, seed)
    graphdef, state = nnx.split(model)
    return nnx.merge(graphdef, _fill(model, state, seed))
