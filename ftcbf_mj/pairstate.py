"""State kept per ordered pair (observer i, observed j) across control steps.

Pairs appear and disappear as neighbours enter and leave the sensing radius (or drop out),
so a per-step array indexed by "pair number" cannot carry memory.  A :class:`PairTable`
keys every stored row by ``key = (i << 32) | j`` (``pair_keys``), keeps the rows sorted by
key, and answers, for the pairs of one step, which of them have a stored row and where.

Layout: every field is float64 and component-major, a field of shape ``s`` is an array
``(*s, M)`` over the M stored rows (all fields packed in one matrix, so one gather serves
them all).

Contract:

* ``match(keys)`` -> ``(hit, row)``: ``hit[p]`` is True when pair ``p`` has a stored row;
  ``gather(row)[name][..., p]`` is then its state (meaningless where ``hit`` is False).
* ``retain(keep)`` drops the stored rows where ``keep`` is False (a step without pairs).
* ``store(keys, values, keep)`` replaces the table by the rows of this step's pairs (their new
  ``values``, each ``(*shape, P)``) plus the old rows that are *not* among ``keys`` and for
  which ``keep`` is True.  Keys given to ``store`` must be unique.

Pure numpy; no knowledge of what the state means.
"""

from __future__ import annotations

from math import prod
from typing import Mapping

import numpy as np

__all__ = ["pair_keys", "PairTable"]


def pair_keys(pair_i: np.ndarray, pair_j: np.ndarray) -> np.ndarray:
    """(P,) int64 key of each ordered pair: ``(i << 32) | j`` (indices below 2^31)."""
    i = np.asarray(pair_i, dtype=np.int64)
    j = np.asarray(pair_j, dtype=np.int64)
    return (i << 32) | j


class PairTable:
    """Rows of named float64 fields, one row per ordered pair, sorted by key (module doc)."""

    def __init__(self, fields: Mapping[str, tuple[int, ...]]):
        """``fields``: name -> shape of one row's value (``()`` for a scalar)."""
        self._slices: dict[str, tuple[slice, tuple[int, ...]]] = {}
        start = 0
        for name, shape in fields.items():
            size = prod(shape)
            self._slices[name] = (slice(start, start + size), tuple(shape))
            start += size
        self._width = start
        self.keys = np.zeros(0, dtype=np.int64)
        self._data = np.zeros((start, 0))

    def __len__(self) -> int:
        return int(self.keys.size)

    def _views(self, block: np.ndarray) -> dict[str, np.ndarray]:
        m = block.shape[1]
        return {name: block[sl].reshape(*shape, m) for name, (sl, shape) in self._slices.items()}

    def __getitem__(self, name: str) -> np.ndarray:
        """The field over every stored row, ``(*shape, M)``."""
        sl, shape = self._slices[name]
        return self._data[sl].reshape(*shape, self.keys.size)

    def match(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(hit, row) for this step's pair keys (see module doc)."""
        keys = np.asarray(keys, dtype=np.int64)
        if self.keys.size == 0 or keys.size == 0:
            return np.zeros(keys.size, dtype=bool), np.zeros(keys.size, dtype=np.int64)
        row = np.minimum(np.searchsorted(self.keys, keys), self.keys.size - 1)
        hit = self.keys[row] == keys
        return hit, row

    def gather(self, row: np.ndarray) -> dict[str, np.ndarray]:
        """Every field at the given rows, name -> ``(*shape, P)`` (zeros when the table is empty)."""
        row = np.asarray(row, dtype=np.int64)
        if self.keys.size == 0:
            return self._views(np.zeros((self._width, row.size)))
        return self._views(self._data[:, row])

    def retain(self, keep: np.ndarray) -> None:
        """Keep only the stored rows where ``keep`` is True (what ``store`` does for a step without pairs)."""
        if not bool(keep.all()):
            self.keys, self._data = self.keys[keep], self._data[:, keep]

    def store(self, keys: np.ndarray, values: Mapping[str, np.ndarray], keep: np.ndarray | None = None,
              replaced: np.ndarray | None = None) -> None:
        """New table: this step's rows ``values`` plus the kept old rows not among ``keys``.

        ``replaced``: the stored rows that ``keys`` match (``row[hit]`` from :meth:`match`), to
        spare a search; computed when not given."""
        keys = np.asarray(keys, dtype=np.int64)
        new = np.empty((self._width, keys.size))
        for name, (sl, _) in self._slices.items():
            new[sl] = np.asarray(values[name], dtype=float).reshape(sl.stop - sl.start, keys.size)
        old = np.ones(self.keys.size, dtype=bool) if keep is None else np.array(keep, dtype=bool)
        if self.keys.size and keys.size:
            if replaced is None:
                old &= ~np.isin(self.keys, keys, assume_unique=True)
            else:
                old[replaced] = False
        old_idx = np.flatnonzero(old)
        if old_idx.size == 0 and (keys.size < 2 or bool(np.all(keys[1:] > keys[:-1]))):
            self.keys, self._data = keys, new  # already sorted: no merge
            return
        all_keys = np.concatenate([keys, self.keys[old_idx]])
        order = np.argsort(all_keys, kind="stable")
        self.keys = all_keys[order]
        self._data = np.concatenate([new, self._data[:, old_idx]], axis=1)[:, order]
