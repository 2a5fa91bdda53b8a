"""Mixed precision: a float32 matrix product with a rigorous error bound, and float64 rescoring of the contenders.

An acquisition whose cost is one large matrix product per step can take it in float32 (twice
the throughput of float64 on the same cores), bound each score's rounding error rigorously,
and score again in float64 every candidate whose float32 score is within its bound of the best:
the best candidates' scores, hence the argmax and its ties, are the float64 ones, and every
other score is within its bound of its float64 value (:func:`rescore_contenders`).

The product here is a quadratic form ``x^T F x`` of many rows ``x`` with one fixed ``F``
(:class:`QuadraticForm`), dense or in the factored form ``F = A B^T + B A^T``. The generalized
acquisition pi^f is the one acquisition that benefits: its score is ``(N, M) @ (M, M)`` (or
``(M, 2r)``) work. Mutual information and volume removal are elementwise passes over ``(N, M)``
margins, limited by memory traffic and ``exp``, not by a product; max regret compares rewards;
none of them would gain from float32.

Rounding analysis (Higham, *Accuracy and Stability of Numerical Algorithms*, ch. 3): with
``u = 2^-24``, ``gamma_n = n u / (1 - n u)`` bounds the relative error of ``n`` float32
roundings in a product or a sum of terms of one sign.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IndexArray = NDArray[np.intp]

_FLOAT32_ROUNDOFF = 2.0**-24
_FLOAT64_EPS = float(np.finfo(np.float64).eps)


def float32_gamma(n_roundings: int) -> float:
    """Higham's ``gamma_n = n u / (1 - n u)`` for float32, ``u = 2^-24``."""
    terms = n_roundings * _FLOAT32_ROUNDOFF
    return terms / (1.0 - terms)


def _ratio(numerator: FloatArray, denominator: FloatArray) -> FloatArray:
    """``numerator / denominator`` with 0 where the denominator is 0."""
    return np.divide(numerator, denominator, out=np.zeros_like(numerator), where=denominator > 0)


@dataclass(frozen=True)
class QuadraticForm:
    """``x -> x^T F x`` for the rows of ``x``, with one matrix product, in float64 or float32.

    Attributes:
        matrix: ``F - shift`` ``(M, M)``, or ``[A | B]`` ``(M, 2r)`` when ``F = A B^T + B A^T``, in the
            dtype of the product.
        rank: ``r`` of the factored form; 0 for a dense ``F``.
        shift: the constant taken out of a dense ``F`` before rounding it (0 otherwise).
        spread: ``max |F - shift|`` of a rounded dense ``F`` (0 otherwise).
    """

    matrix: NDArray[np.floating[Any]]
    rank: int = 0
    shift: float = 0.0
    spread: float = 0.0

    @classmethod
    def dense(cls, F: FloatArray) -> QuadraticForm:
        """The float64 form of a dense ``F (M, M)``."""
        return cls(F)

    @classmethod
    def factored(cls, A: FloatArray, B: FloatArray) -> QuadraticForm:
        """The float64 form of ``F = A B^T + B A^T`` with ``A, B (M, r)``: the product is ``(M, 2r)`` wide."""
        return cls(np.concatenate([A, B], axis=1), A.shape[1])

    def to_float32(self) -> QuadraticForm:
        """The same form rounded to float32; a dense ``F`` minus its mid-range, so that its entries are small."""
        if self.rank:
            return replace(self, matrix=self.matrix.astype(np.float32))
        high, low = float(self.matrix.max()), float(self.matrix.min())
        shift = 0.5 * (high + low)
        return QuadraticForm((self.matrix - shift).astype(np.float32), 0, shift, 0.5 * (high - low))

    @property
    def dtype(self) -> np.dtype[Any]:
        """The dtype of the product (and of the rows ``x`` it takes)."""
        return self.matrix.dtype

    def __call__(self, x: NDArray[np.floating[Any]], mass: FloatArray) -> FloatArray:
        """``x^T F x`` ``(n,)`` of the rows of ``x (n, M)`` (in :attr:`dtype`); ``mass (n,)`` is their float64 sums."""
        product = x @ self.matrix
        if self.rank:
            values: FloatArray = 2.0 * np.einsum("ij,ij->i", product[:, : self.rank], product[:, self.rank :]).astype(
                np.float64
            )
        else:
            values = np.einsum("ij,ij->i", product, x).astype(np.float64)
        values += self.shift * mass**2
        return values

    def pairwise_score_bound(self, mass: FloatArray, values: FloatArray) -> FloatArray:
        """Bound on the error of ``q / s + (t + q) / (1 - s)`` computed with this (float32) form.

        That is pi^f's pairwise score (:mod:`alignpref.acquisition.expected_alignment`) with
        ``q = x^T F x`` of the less likely answer's ``x = v * p``, ``s = sum x = mass`` and ``t``
        computed in float64; an error in ``q`` reaches both terms.

        - Dense ``F``: rounding ``x`` and ``F - shift`` to float32 and the two sums of ``M`` terms
          give at most ``gamma_{2M+3}`` relative error on ``sum_ij x_i |F_ij - shift| x_j <=
          spread s^2``, so the score's error is at most ``gamma spread s / (1 - s)``.
        - Factored ``F`` with ``A <= 0 <= B``: every sum in ``2 (x A) . (x B)`` adds terms of one
          sign, so rounding ``x``, ``A``, ``B`` and the sums of ``M`` and of ``r`` terms give at most
          ``gamma_{2M+r+5}`` relative error on ``q`` itself, divided by ``s`` and by ``1 - s``.

        Both are doubled, with an absolute term for the float64 rounding of the reference and for
        float32 underflow.

        Args:
            mass: ``(n,)`` ``s`` of each row.
            values: ``(n,)`` ``q`` of each row as this form computed it.

        Returns:
            ``(n,)`` bounds on ``|score_float32 - score|``.
        """
        n_samples = self.matrix.shape[0]
        likely = 1.0 - mass
        if self.rank:
            gamma = float32_gamma(2 * n_samples + self.rank + 5)
            error = (2.0 * gamma / (1.0 - gamma) + 8.0 * n_samples * _FLOAT64_EPS) * np.abs(values)
            bound: FloatArray = (
                _ratio(error, mass) + np.divide(error, likely, out=np.zeros_like(error), where=likely > 0) + 1e-30
            )
            return bound
        gamma = float32_gamma(2 * n_samples + 3)
        relative = np.divide(mass, likely, out=np.zeros_like(mass), where=likely > 0)
        spread, shift = self.spread, self.shift
        bound = 2.0 * gamma * spread * relative + 8.0 * n_samples * _FLOAT64_EPS * (spread + abs(shift)) + 1e-30
        return bound


def rescore_contenders(
    scores: FloatArray, bound: FloatArray, rescore: Callable[[IndexArray], FloatArray]
) -> FloatArray:
    """Replace the scores of every candidate that might be the best by their float64 values.

    Args:
        scores: ``(N,)`` float32-product scores; overwritten.
        bound: ``(N,)`` rigorous bounds on ``|scores - float64 scores|``.
        rescore: ``rows (n,) -> (n,)`` float64 scores of the candidates ``rows``.

    Returns:
        ``scores``, with ``rescore`` values for every candidate whose interval reaches the best lower bound.
    """
    contenders = np.flatnonzero(scores + bound >= np.max(scores - bound))
    scores[contenders] = rescore(contenders)
    return scores
