"""Arguments for the compiled (numba) kernels: a scalar or an array as a contiguous float64 vector.

The kernels loop over P pairs or sets and read one value per element; numpy callers pass either
one value for all or one per element, so every wrapper turns its argument into that form here.
"""

from __future__ import annotations

import numpy as np


def float_vector(a: float | np.ndarray, n: int) -> np.ndarray:
    """(n,) contiguous float64: ``a`` broadcast to n elements (a copy only where broadcasting needs one)."""
    return np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=float), (n,)))
