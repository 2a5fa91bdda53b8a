"""The alignment-metric contract: ``f(R_w, R_w')``, larger means more aligned."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alignpref._validation import as_float_array
from alignpref.errors import InvalidInputError

FloatArray = NDArray[np.float64]


class AlignmentMetric(ABC):
    """An alignment metric between rewards of one family, evaluated on target-domain data.

    Subclasses implement :meth:`matrix`; :meth:`evaluate` (posterior samples
    against the true parameters) and :meth:`expected` follow from it.
    """

    name: str = "metric"

    @abstractmethod
    def matrix(self, params_a: FloatArray, params_b: FloatArray) -> FloatArray:
        """``F[i, j] = f(R_{a_i}, R_{b_j})`` of shape ``(Ma, Mb)`` for ``params_a (Ma, p)``, ``params_b (Mb, p)``."""

    def factors(self, params: FloatArray) -> tuple[FloatArray, FloatArray] | None:
        """An exact low-rank form of ``matrix(params, params)``, or ``None``.

        ``(A, B)``, each ``(M, r)`` with ``A <= 0 <= B`` elementwise, such that
        ``matrix(params, params) = A B^T + B A^T``. The generalized acquisition
        then multiplies by ``(M, 2r)`` instead of ``(M, M)``. Metrics return
        ``None`` when they have no such form or when ``2r >= M`` (no saving).
        """
        return None

    def evaluate(self, params: Any, true_params: Any) -> FloatArray:
        """``f(R_{w_i}, R_true)`` for each sample: ``(M,)``, ``params (M, p)``, ``true_params (p,)``."""
        samples = self._params(params, "params")
        truth = self._params(true_params, "true_params")
        return self.matrix(samples, truth[:1])[:, 0]

    def expected(self, params: Any, weights: Any, true_params: Any) -> float:
        """Posterior expectation ``sum_i weights_i f(R_{w_i}, R_true)``; ``weights (M,)`` one per sample."""
        values = self.evaluate(params, true_params)
        checked = as_float_array(weights, "weights", ndim=1)
        if checked.shape != values.shape:
            raise InvalidInputError(
                "weights", f"expected {values.shape[0]} weights (one per sample), got {checked.shape[0]}"
            )
        return float(checked @ values)

    def _params(self, params: Any, name: str) -> FloatArray:
        array = as_float_array(params, name, ndim=(1, 2), min_size=1)
        return array[None, :] if array.ndim == 1 else array
