"""Small vector helpers for (d, ...) arrays (component axis first).

Components are combined with explicit element-wise sums: on XLA's CPU backend a
``jnp.sum(..., axis=0)`` over a length-2 or 3 axis becomes a slow reduction, while the
unrolled form fuses with its neighbours (measured: 0.86 ms of a 1.9 ms force evaluation).
"""

from __future__ import annotations


def dot(a, b):
    """Component-wise dot product of two (d, ...) arrays -> (...)."""
    return sum(a[k] * b[k] for k in range(a.shape[0]))


def norm2(a):
    """Squared length of a (d, ...) array -> (...)."""
    return dot(a, a)
