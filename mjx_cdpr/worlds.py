"""Per-world selection over batched env pytrees (auto-reset: finished worlds take a fresh reset)."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def select_where(mask, on_true, on_false):
    """Per-world select over two batched pytrees of the same structure.

    Leaves without a leading world axis (MJX-Warp's scratch buffers shared by all worlds, e.g.
    contacts, recomputed every step) keep `on_false`.
    """

    def pick(a, b):
        if a.ndim == 0 or a.shape[0] != mask.shape[0]:
            return b
        m = jnp.reshape(mask > 0, mask.shape + (1,) * (a.ndim - mask.ndim))
        return jnp.where(m, a, b)

    return jax.tree.map(pick, on_true, on_false)
