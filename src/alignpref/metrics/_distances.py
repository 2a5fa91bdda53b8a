"""Euclidean distances between the rows of two matrices: one matrix product, accurate down to 0.

``|x - y|^2 = |x|^2 + |y|^2 - 2 x.y`` needs a single ``(Ma, n) @ (n, Mb)``
product, but it cancels when ``x`` and ``y`` are close: its rounding error is
about ``n u (|x|^2 + |y|^2)`` (``u = 2^-53``), so the distance of two equal
rows comes out near ``sqrt(n u) |x|`` (1e-8) instead of 0. Two steps remove
that without giving up the product:

1. Both matrices are centred on one common point (the mean row), which changes
   no distance and makes ``|x|^2 + |y|^2`` the spread of the rows, not their
   distance from the origin.
2. The rounding error of each squared distance is bounded,
   ``E = (2 gamma_n + 5u) (|x|^2 + |y|^2)`` with ``gamma_n = n u / (1 - n u)``
   (Higham's bound for dot products of ``n`` terms, and the three additions),
   and every pair whose
   computed square is below ``E / RELATIVE_ERROR`` is recomputed directly as
   ``sqrt(sum (x_i - y_i)^2)``, whose error is relative (the test takes
   ``|y|^2 <= max |y|^2``, so it may recompute a few more). Rows that are
   bitwise equal (resampled particles) are at distance exactly 0.

Every distance then has relative error below :data:`RELATIVE_ERROR` (the
bound is rigorous; typical errors are near ``u``). The pairs recomputed are
those closer than about ``2e-3`` times the spread of the rows (``n = 100``),
few unless many rows coincide, and coinciding rows are found by their bytes
rather than recomputed.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Bound on the relative error of every distance.
RELATIVE_ERROR = 1e-8

_UNIT_ROUNDOFF = 2.0**-53
#: Entries of the ``(pairs, n)`` differences recomputed at once.
_BLOCK_ENTRIES = 1 << 20


def row_distances(x: FloatArray, y: FloatArray) -> FloatArray:
    """``D[i, j] = ||x_i - y_j||_2`` of shape ``(Ma, Mb)`` for ``x (Ma, n)``, ``y (Mb, n)`` (finite values).

    Pass the same array object twice for the distances among one set of rows
    (its diagonal is then exactly 0 without being recomputed).
    """
    same = y is x
    n = x.shape[1]
    centre = x.mean(axis=0) if same else np.concatenate([x, y]).mean(axis=0)
    centred_x = x - centre
    centred_y = centred_x if same else y - centre
    norms_x = np.einsum("ij,ij->i", centred_x, centred_x)
    norms_y = norms_x if same else np.einsum("ij,ij->i", centred_y, centred_y)
    squared = centred_x @ centred_y.T
    squared *= -2.0
    squared += norms_x[:, None]
    squared += norms_y[None, :]
    # Recompute where squared < E / RELATIVE_ERROR; |y_j|^2 <= max_j |y_j|^2 makes it a test against one
    # threshold per row (a superset of those pairs, no M x M array of bounds).
    gamma = n * _UNIT_ROUNDOFF / (1.0 - n * _UNIT_ROUNDOFF)
    threshold = (2.0 * gamma + 5.0 * _UNIT_ROUNDOFF) / RELATIVE_ERROR * (norms_x + norms_y.max())
    rows, cols = np.nonzero(squared < threshold[:, None])
    np.maximum(squared, 0.0, out=squared)
    distances = np.sqrt(squared, out=squared)
    if same:
        off_diagonal = rows != cols
        rows, cols = rows[off_diagonal], cols[off_diagonal]
        np.fill_diagonal(distances, 0.0)
    if rows.size > (x.shape[0] + y.shape[0]) // 2:
        # Many close pairs: most of them are usually copies of one row, at distance 0 without arithmetic.
        ids_x, ids_y = _row_ids(x, y, same)
        equal = ids_x[rows] == ids_y[cols]
        distances[rows[equal], cols[equal]] = 0.0
        rows, cols = rows[~equal], cols[~equal]
    step = max(1, _BLOCK_ENTRIES // max(n, 1))
    for start in range(0, rows.size, step):
        block_rows, block_cols = rows[start : start + step], cols[start : start + step]
        difference = x[block_rows] - y[block_cols]
        distances[block_rows, block_cols] = np.sqrt(np.einsum("ij,ij->i", difference, difference))
    result: FloatArray = distances
    return result


def _row_ids(x: FloatArray, y: FloatArray, same: bool) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Labels of the rows of ``x`` and ``y``, equal exactly for bitwise equal rows."""
    both = np.ascontiguousarray(x if same else np.concatenate([x, y]))
    as_bytes = both.view(np.dtype((np.void, both.dtype.itemsize * both.shape[1]))).ravel()
    _, labels = np.unique(as_bytes, return_inverse=True)
    labels = labels.reshape(-1)
    return (labels, labels) if same else (labels[: x.shape[0]], labels[x.shape[0] :])
