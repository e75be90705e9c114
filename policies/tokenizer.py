"""Tokenizers: the checkpoint's Llama-2 tokenizer from a local folder, or a project-built word-level one.

The word-level tokenizer keeps the Llama conventions: BOS prepended, a pad token, and a "▁" token
that ends every prompt (see prompts.py).
"""

from __future__ import annotations

import os

import transformers
from tokenizers import Tokenizer, models, normalizers, pre_tokenizers, processors

from mjx_cdpr.instructions import DIRECTIONS, INSTRUCTIONS, OBJECT_NAMES

UNK, BOS, EOS, MARKER, PAD = "<unk>", "<s>", "</s>", "▁", "<pad>"
SPECIAL_TOKENS = (UNK, BOS, EOS, MARKER, PAD)  # ids 0..4: bos 1, eos 2, "▁" 3, pad 4

_PROMPT_WORDS = ("in", ":", "what", "action", "should", "the", "robot", "take", "to", "?", "out")
# The task's words (directions, object names) come from mjx_cdpr. The order fixes the token ids, which a
# trained tiny/small checkpoint depends on.
_VERBS = ("move", "go", "reach", "pick", "up", "place", "put", "push", "grasp", "lift", "touch", "on", "of", "a")
_DIRECTION_WORDS = tuple(direction.split()[-1] for direction in DIRECTIONS)
_PLACE_WORDS = ("down", "center", "centre", "front", "back", "towards", "near")
_OTHER_WORDS = ("object", "table", "gripper", "open", "close", "stop", "and", "then", ",", ".")
_INSTRUCTION_WORDS = _VERBS + _DIRECTION_WORDS + _PLACE_WORDS + OBJECT_NAMES + _OTHER_WORDS
WORD_VOCAB: tuple[str, ...] = SPECIAL_TOKENS + tuple(dict.fromkeys(_PROMPT_WORDS + _INSTRUCTION_WORDS))
WORD_VOCAB_SIZE = 64  # embedding rows for tiny/small (>= len(WORD_VOCAB), padded like the 7B's 32064)
assert len(WORD_VOCAB) <= WORD_VOCAB_SIZE
assert all(word in WORD_VOCAB for text in INSTRUCTIONS for word in text.split())  # every task word has a token


def build_word_tokenizer() -> transformers.PreTrainedTokenizerFast:
    """Lower-cased word-level tokenizer over WORD_VOCAB; words outside it map to <unk>."""
    vocab = {token: i for i, token in enumerate(WORD_VOCAB)}
    core = Tokenizer(models.WordLevel(vocab=vocab, unk_token=UNK))
    core.normalizer = normalizers.Lowercase()
    core.pre_tokenizer = pre_tokenizers.Whitespace()
    core.post_processor = processors.TemplateProcessing(single=f"{BOS} $A", special_tokens=[(BOS, vocab[BOS])])
    return transformers.PreTrainedTokenizerFast(
        tokenizer_object=core,
        bos_token=BOS,
        eos_token=EOS,
        unk_token=UNK,
        pad_token=PAD,
        additional_special_tokens=[MARKER],
    )


def load_tokenizer(path: str | os.PathLike):
    """A tokenizer saved in a local folder (e.g. the openvla-7b snapshot); never downloads."""
    path = os.fspath(path)
    if not os.path.isdir(path):
        raise FileNotFoundError(f"tokenizer folder {path!r} does not exist")
    try:
        return transformers.AutoTokenizer.from_pretrained(path, local_files_only=True)
    except (OSError, ValueError) as err:
        raise FileNotFoundError(f"no loadable tokenizer in {path!r}: {err}") from err


def tokenizer_for(config) -> transformers.PreTrainedTokenizerBase:
    """The built-in tokenizer matching a from-scratch config (tiny/small)."""
    ids = {BOS: config.bos_id, EOS: config.eos_id, PAD: config.pad_id}
    if config.llm.vocab_size != WORD_VOCAB_SIZE or any(WORD_VOCAB.index(t) != i for t, i in ids.items()):
        raise ValueError(
            f"config {config.name!r} (vocab {config.llm.vocab_size}) does not use the built-in "
            "word-level tokenizer; use load_tokenizer(<checkpoint folder>)"
        )
    return build_word_tokenizer()
