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
    norm_a = np.linalg.norm(a, axis=1, keepdims=True)
    norm_b = np.linalg.norm(b, axis=1, keepdims=True)
    return np.clip((a / np.where(norm_a > 0, norm_a, 1.0)) @ (b / np.where(norm_b > 0, norm_b, 1.0)).T, -1.0, 1.0)


class CosineAlignment(AlignmentMetric):
    """Cosine similarity between parameter vectors (needs no target data)."""

    name = "cosine"

    def matrix(self, params_a: FloatArray, params_b: FloatArray) -> FloatArray:
        return _cosine(params_a, params_b)
