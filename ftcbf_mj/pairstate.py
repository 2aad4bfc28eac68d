"""State kept per ordered pair (observer i, observed j) across control steps.

Pairs appear and disappear as neighbours enter and leave the sensing radius (or drop out),
so a per-step array indexed by "pair number" cannot carry memory.  A :class:`PairTable`
keys every stored row by ``key = (i << 32) | j`` (``pair_keys``), keeps the rows sorted by
key, and answers, for the pairs of one step, which of them have a stored row and where.

Contract:

* ``match(keys)`` -> ``(hit, row)``: ``hit[p]`` is True when pair ``p`` has a stored row,
  and then ``table.take(name, row)[p]`` is its state (meaningless where ``hit`` is False).
* ``store(keys, values, keep)`` replaces the table by the rows of this step's pairs (their new
  ``values``) plus the old rows that are *not* among ``keys`` and for which ``keep`` is True.
  Keys given to ``store`` must be unique.

Pure numpy; no knowledge of what the state means.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

__all__ = ["pair_keys", "PairTable"]


def pair_keys(pair_i: np.ndarray, pair_j: np.ndarray) -> np.ndarray:
    """(P,) int64 key of each ordered pair: ``(i << 32) | j`` (indices below 2^31)."""
    i = np.asarray(pair_i, dtype=np.int64)
    j = np.asarray(pair_j, dtype=np.int64)
    return (i << 32) | j


class PairTable:
    """Rows of named float/int/bool arrays, one row per ordered pair, sorted by key."""

    def __init__(self, fields: Mapping[str, tuple[tuple[int, ...], type]]):
        """``fields``: name -> (trailing shape, dtype) of each state array."""
        self._spec = {k: (tuple(shape), dtype) for k, (shape, dtype) in fields.items()}
        self.keys = np.zeros(0, dtype=np.int64)
        self.data: dict[str, np.ndarray] = {
            k: np.zeros((0, *shape), dtype=dtype) for k, (shape, dtype) in self._spec.items()
        }

    def __len__(self) -> int:
        return int(self.keys.size)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[name]

    def match(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(hit, row) for this step's pair keys (see module doc)."""
        keys = np.asarray(keys, dtype=np.int64)
        if self.keys.size == 0 or keys.size == 0:
            return np.zeros(keys.size, dtype=bool), np.zeros(keys.size, dtype=np.int64)
        row = np.searchsorted(self.keys, keys)
        row = np.minimum(row, self.keys.size - 1)
        hit = self.keys[row] == keys
        return hit, np.where(hit, row, 0)

    def take(self, name: str, row: np.ndarray) -> np.ndarray:
        """``table[name][row]``, or zeros of the right shape when the table is empty."""
        arr = self.data[name]
        if arr.shape[0] == 0:
            shape, dtype = self._spec[name]
            return np.zeros((np.asarray(row).size, *shape), dtype=dtype)
        return arr[row]

    def store(self, keys: np.ndarray, values: Mapping[str, np.ndarray], keep: np.ndarray | None = None) -> None:
        """New table: this step's rows ``values`` plus the kept old rows not among ``keys``."""
        keys = np.asarray(keys, dtype=np.int64)
        if keep is None:
            keep = np.ones(self.keys.size, dtype=bool)
        old = keep & ~np.isin(self.keys, keys, assume_unique=True) if self.keys.size else keep
        all_keys = np.concatenate([keys, self.keys[old]])
        order = np.argsort(all_keys, kind="stable")
        self.keys = all_keys[order]
        for name, (shape, dtype) in self._spec.items():
            new = np.asarray(values[name], dtype=dtype).reshape((keys.size, *shape))
            self.data[name] = np.concatenate([new, self.data[name][old]])[order]
