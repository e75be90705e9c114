"""A plain PRNG key stream standing in for nnx.Rngs during model construction.

nnx.Rngs keeps its counter in an nnx Variable; under a trace (nnx.eval_shape of the 7B model, jitted init)
every draw updates that Variable, which costs time linear in the trace so far, so building ~1000 layers
is quadratic (minutes). KeyStream counts in Python: each draw is one fold_in. It offers the `.params()`
call that nnx layers use, so it can be passed as their `rngs`.
"""

from __future__ import annotations

import jax


class KeyStream:
    def __init__(self, key: jax.Array):
        self.key = key
        self.count = 0

    def params(self) -> jax.Array:
        self.count += 1
        return jax.random.fold_in(self.key, self.count)

    __call__ = params
