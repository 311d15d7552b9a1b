"""Sparse matrices with a fixed pattern, filled from COO values block by block: how every
subproblem of a run keeps its sparsity (and its factorisation's symbolic analysis) fixed."""

from __future__ import annotations

from collections import OrderedDict
from typing import ClassVar

import numpy as np
import scipy.sparse as sp

from .types import Array

__all__ = ["Ints", "Pattern", "Triplets"]

Ints = np.ndarray  # integer index arrays (rows, columns, node numbers)


class Pattern:
    """A CSC matrix with a fixed sparsity pattern filled from COO values (duplicates summed).

    The pattern's index arrays (the sort behind them is most of a QP's set-up on long grids) are
    kept per process for the most recent patterns (up to ``_CACHE_BYTES``): every SCP run of a
    search with the same structure shares them (read-only); each matrix has its own values."""

    _cache: ClassVar[OrderedDict[tuple[int, int, int, bytes], tuple[Ints, Ints, Ints, Ints]]] = OrderedDict()
    _CACHE_BYTES: ClassVar[int] = 32 * 2**20  # the six patterns of one N = 800 torque run take 5.8 MB

    def __init__(self, rows: Ints, cols: Ints, shape: tuple[int, int]) -> None:
        key = np.asarray(cols, dtype=np.int64) * shape[0] + np.asarray(rows, dtype=np.int64)
        # a cheap bucket (shape, size, every 64th entry); a hit is confirmed entry by entry
        ckey = (shape[0], shape[1], key.size, key[:: max(1, key.size // 64)].tobytes())
        hit = Pattern._cache.get(ckey)
        if hit is not None and np.array_equal(hit[0], key):
            Pattern._cache.move_to_end(ckey)
            _, self.idx, r, indptr = hit
        else:
            uniq, idx = np.unique(key, return_inverse=True)
            r, c = uniq % shape[0], uniq // shape[0]
            indptr = np.searchsorted(c, np.arange(shape[1] + 1))
            self.idx = idx
            for a in (key, idx, r, indptr):
                a.setflags(write=False)
            Pattern._cache[ckey] = (key, idx, r, indptr)
            while sum(sum(a.nbytes for a in v) for v in Pattern._cache.values()) > Pattern._CACHE_BYTES:
                Pattern._cache.popitem(last=False)
        self.nnz = r.size
        self.matrix = sp.csc_matrix((np.zeros(self.nnz), r, indptr), shape=shape)

    def fill(self, vals: Array) -> None:
        self.matrix.data[:] = np.bincount(self.idx, weights=vals, minlength=self.nnz)

    def clone(self) -> Pattern:
        """The same pattern with its own matrix (values zero, index arrays copied)."""
        out = object.__new__(Pattern)
        out.idx, out.nnz = self.idx, self.nnz
        m = self.matrix
        out.matrix = sp.csc_matrix((np.zeros(self.nnz), m.indices.copy(), m.indptr.copy()), shape=m.shape)
        return out


class Triplets:
    """COO entries added block by block; each block is a named slot of the value vector."""

    def __init__(self) -> None:
        self.rows: list[Ints] = []
        self.cols: list[Ints] = []
        self.consts: list[tuple[slice, float]] = []
        self.slots: dict[str, slice] = {}
        self.nnz = 0

    def add(self, name: str, r: Ints, c: Ints, const: float | None = None, mask: np.ndarray | None = None) -> None:
        """Entries (r, c) broadcast together; ``mask`` keeps only those of a per-stage Jacobian
        block (shape: the trailing dimensions) that can be nonzero."""
        r, c = np.broadcast_arrays(np.asarray(r, dtype=np.int64), np.asarray(c, dtype=np.int64))
        if mask is not None:
            r, c = r[..., mask], c[..., mask]
        self.rows.append(r.ravel())
        self.cols.append(c.ravel())
        self.slots[name] = slice(self.nnz, self.nnz + r.size)
        if const is not None:
            self.consts.append((self.slots[name], const))
        self.nnz += r.size

    def values(self) -> Array:
        vals = np.zeros(self.nnz)
        for slot, v in self.consts:
            vals[slot] = v
        return vals
