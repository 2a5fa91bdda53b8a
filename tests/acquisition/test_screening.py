"""The certified low-rank approximation that screening uses: its residual bound against eigvalsh."""

from __future__ import annotations

import numpy as np
import pytest

from alignpref.acquisition.precision import weights_toward_zero
from alignpref.acquisition.screening import LowRankForm, ScreeningPlan


@pytest.mark.parametrize("symmetric", [True, False])
@pytest.mark.parametrize(("rank", "oversampling", "power_iterations"), [(8, 16, 2), (3, 0, 0), (20, 4, 1)])
def test_the_certified_sigma_bounds_the_residuals_largest_eigenvalue(
    rng, symmetric, rank, oversampling, power_iterations
):
    n_samples = 120
    basis = rng.standard_normal((n_samples, 30))
    F = basis @ np.diag(np.linspace(-3.0, 10.0, 30)) @ basis.T / n_samples + 0.05 * rng.standard_normal(
        (n_samples,) * 2
    )
    if symmetric:
        F = 0.5 * (F + F.T)
    weights = rng.dirichlet(np.ones(n_samples))
    plan = ScreeningPlan(rank=rank, oversampling=oversampling, power_iterations=power_iterations)
    form = LowRankForm.certify(F.copy(), weights, weights_toward_zero(weights), plan)
    U = form.matrix[:, :rank].astype(np.float64)
    residual = 0.5 * (F + F.T) - form.mean - U @ np.diag(form.eigenvalues) @ U.T
    largest = np.linalg.eigvalsh(residual)[-1]
    assert largest <= form.sigma
    if oversampling:  # the dropped Ritz values estimate sigma: the certified one is not far above it
        assert form.sigma <= 4.0 * max(largest, 1e-3)
    np.testing.assert_allclose(form.matrix[:, rank + 1], weights, rtol=1e-7)
