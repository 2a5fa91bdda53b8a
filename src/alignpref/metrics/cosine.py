"""Cosine similarity of parameter vectors: the traditional metric for linear rewards."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from alignpref._validation import as_float_array
from alignpref.errors import InvalidInputError
from alignpref.metrics.base import AlignmentMetric

FloatArray = NDArray[np.float64]


def cosine_matrix(params_a: Any, params_b: Any) -> FloatArray:
    """``(Ma, Mb)`` cosine similarities of ``params_a (Ma, p)`` and ``params_b (Mb, p)``."""
    a = as_float_array(params_a, "params_a", ndim=2, min_size=1)
    b = as_float_array(params_b, "params_b", ndim=2, min_size=1)
    if a.shape[1] != b.shape[1]:
        raise InvalidInputError("params_b", f"expected dimension {a.shape[1]} like params_a, got {b.shape[1]}")
    return _cosine(a, b)


def _cosine(a: FloatArray, b: FloatArray) -> FloatArray:
    return np.clip(_unit_rows(a) @ _unit_rows(b).T, -1.0, 1.0)


def _unit_rows(vectors: FloatArray) -> FloatArray:
    """Rows divided by their norms (zero rows stay zero), for any finite values.

    Each row is first scaled by a power of two that brings its largest entry
    into ``[0.5, 1)``: exact, so the result equals the plain ``v / |v|`` where
    that does not overflow (beyond about ``1e154``) or underflow (subnormal rows).
    """
    largest = np.abs(vectors).max(axis=1, keepdims=True)
    scaled = np.ldexp(vectors, -np.frexp(largest)[1])
    norms = np.linalg.norm(scaled, axis=1, keepdims=True)
    units: FloatArray = scaled / np.where(norms > 0, norms, 1.0)
    return units


class CosineAlignment(AlignmentMetric):
    """Cosine similarity between parameter vectors (needs no target data)."""

    name = "cosine"

    def matrix(self, params_a: FloatArray, params_b: FloatArray) -> FloatArray:
        return _cosine(params_a, params_b)
