"""OpenVLA prompts and their token table (spec §4).

The prompt template is the task's (``mjx_cdpr.instructions.prompt``, re-exported here as ``build_prompt``);
this module adds the tokenizer conventions (BOS first, the "▁" marker last) and the padded table.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mjx_cdpr.instructions import prompt as build_prompt

__all__ = ["MARKER_TOKEN", "build_prompt", "prompt_token_ids", "tokenize_instructions"]

MARKER_TOKEN = "▁"  # Llama-2 id 29871; OFT appends it after "Out:" when the tokenizer does not


def prompt_token_ids(tokenizer, instruction: str) -> list[int]:
    """[BOS] + prompt tokens, ending with the "▁" token."""
    marker = tokenizer.convert_tokens_to_ids(MARKER_TOKEN)
    if marker is None or marker == tokenizer.unk_token_id:
        raise ValueError(f"tokenizer has no {MARKER_TOKEN!r} token")
    ids = list(tokenizer(build_prompt(instruction), add_special_tokens=True)["input_ids"])
    if tokenizer.bos_token_id is not None and (not ids or ids[0] != tokenizer.bos_token_id):
        ids = [tokenizer.bos_token_id] + ids
    if ids[-1] != marker:
        ids.append(marker)
    return ids


def tokenize_instructions(tokenizer, instructions: Sequence[str], max_len: int) -> tuple[np.ndarray, np.ndarray]:
    """Token table for a fixed instruction set: int32 (n, max_len) right-padded, and its bool mask."""
    if isinstance(instructions, str):
        instructions = [instructions]
    if not instructions:
        raise ValueError("no instructions to tokenize")
    pad = tokenizer.pad_token_id if tokenizer.pad_token_id is not None else 0
    tokens = np.full((len(instructions), max_len), pad, np.int32)
    mask = np.zeros((len(instructions), max_len), bool)
    for row, instruction in enumerate(instructions):
        ids = prompt_token_ids(tokenizer, instruction)
        if len(ids) > max_len:
            raise ValueError(
                f"prompt for instruction {instruction!r} is {len(ids)} tokens, longer than the "
                f"context max_len={max_len}"
            )
        tokens[row, : len(ids)] = ids
        mask[row, : len(ids)] = True
    return tokens, mask
