"""The CSR helpers the stages reading the relation share: rows of several pairs at once, the
dtype of the row pointers, the rows of cells, and the three arguments the C kernels take for
a relation."""

from __future__ import annotations

import ctypes

import numpy as np


def c_relation(indptr: np.ndarray, indices: np.ndarray) -> tuple[object, object, object]:
    """The C kernels' three arguments for a CSR relation: its row pointers as stored if int32
    or int64 (no copy of a large array), whether they are int64, and int32 successors."""
    if indptr.dtype != np.int32:
        indptr = indptr.astype(np.int64, copy=False)
    return (np.ascontiguousarray(indptr).ctypes, ctypes.c_int64(indptr.dtype == np.int64),
            np.ascontiguousarray(indices, np.int32).ctypes)


def concat_ranges(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """The index ranges [starts[i], starts[i] + counts[i]) concatenated: the entries of a set
    of CSR rows, in one array operation."""
    first = np.cumsum(counts) - counts
    return np.repeat(starts - first, counts) + np.arange(int(np.sum(counts)))


def pair_ids(cells: np.ndarray, n_inputs: int) -> np.ndarray:
    """The pair ids (rows) of cells, pair p = cell * n_inputs + input, cell by cell."""
    return (np.asarray(cells, np.int64)[:, None] * n_inputs + np.arange(n_inputs)).reshape(-1)


def index_type(total: int) -> type:
    """The dtype of ``indptr`` for a relation of ``total`` stored transitions."""
    return np.int32 if total < 2**31 - 1 else np.int64
