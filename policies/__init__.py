"""OpenVLA-OFT policy in Flax NNX (Contract 2 in docs/design.md)."""

from policies import distribution, prompts
from policies.configs import CONFIG_NAMES, PolicyConfig, get_config
from policies.init import random_init
from policies.lora import LoRAParam, merge_lora
from policies.model import OpenVLAOFT, PolicyOutput, trainable_filter
from policies.tokenizer import build_word_tokenizer, load_tokenizer, tokenizer_for

__all__ = [
    "CONFIG_NAMES",
    "LoRAParam",
    "OpenVLAOFT",
    "PolicyConfig",
    "PolicyOutput",
    "build_word_tokenizer",
    "distribution",
    "get_config",
    "load_tokenizer",
    "merge_lora",
    "prompts",
    "random_init",
    "tokenizer_for",
    "trainable_filter",
]
