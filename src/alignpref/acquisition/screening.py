"""Screening large pools of pairwise candidates with a certified low-rank approximation of ``F``.

pi^f's score of a pair is ``h(x) + h(v - x)`` with ``h(y) = y^T F y / sum(y)`` and ``x`` the
unlikely answer's weighted probabilities (:mod:`alignpref.acquisition.expected_alignment`); its
cost is the ``(N, M) @ (M, M)`` product. Screening replaces ``F`` by ``mu + G_r + E``: ``mu`` the
mean of ``F``, ``G_r = U diag(theta) U^T`` of rank ``r << M``, and a residual ``E`` whose largest
eigenvalue is *certified*: ``y^T E y <= sigma |y|^2`` for every ``y``. So

    h(y) <= mu sum(y) + (sum_k theta_k (y . u_k)^2 + sigma |y|^2) / sum(y),

and one ``(N, M) @ (M, r + 2)`` product gives an upper bound of every candidate's score (with the
float32 rounding of the pass and of the margins bounded as in :mod:`~alignpref.acquisition.precision`).
The best candidates by that bound are scored in float64; their best score ``L`` is a lower bound
of the best; every candidate whose upper bound reaches ``L`` (the *survivors*) is scored in
float64 (up to :attr:`ScreeningPlan.max_direct` of them; more take the full mixed-precision pass
first, and its contenders float64). The chosen query and its ties are
therefore exactly those of the float64 scores; a screened-out candidate's score is its upper
bound, which is below the best.

**The approximation.** ``U`` and ``theta`` come from a randomized range finder on ``G = F - mu``
(float32, a few power iterations, Halko, Martinsson and Tropp 2011) and a float32 Rayleigh-Ritz
step; they need not be accurate for the bound to hold, only for it to be tight. ``E = G - U
diag(theta) U^T`` is formed in float64 and ``sigma`` is certified by a Cholesky factorization of
``sigma' I - E`` (Gershgorin's bound when six tries fail): when it runs to completion, ``R^T R =
sigma' I - E + dA`` with ``|dA| <= gamma_{M+1} |R^T| |R|`` (Higham, *Accuracy and Stability of
Numerical Algorithms*, Thm 10.3), so ``lambda_max(E) <= sigma' + gamma_{M+1} ||R||_F^2`` plus the
rounding of forming ``E`` (``gamma_{r+3} (||G||_F + sum_k |theta_k| |u_k|^2)``); both doubled. A
failed factorization raises ``sigma'`` and tries again.

**When.** :meth:`ScreeningPlan.choose`: dense ``F`` (a metric without a factored form, such as
f^rho or f^EPIC), at least :attr:`ScreeningPlan.min_samples` samples and
:attr:`ScreeningPlan.min_queries_per_sample` candidates per sample, where the certification
(about ``M^3 / 3`` float64 flops) and the rank-``r`` pass cost a fraction of the full
``2 N M^2`` product. ``ExpectedAlignment(metric, screening="off")`` turns it off.

**The rank** ``r = M / 64`` within [32, 128] is a measured compromise, not a tightness
requirement (any ``r`` gives a valid bound): the rank-``r`` pass costs ``N M (c + 2r)`` flops
(``c``, its elementwise work, is about as large as ``2r`` at ``r = 64``) and every survivor
``2 M^2`` float64 flops. On f^rho of the synthetic problem (79,800 pairs, M = 4000, 1 BLAS
thread, CPU time on a 2-core Intel Xeon, family 6 model 167) ranks 250, 128, 64 and 32 took
5.1, 3.4, 2.5 and 2.6 s per selection with 1, 2, 19 and 304 survivors.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg.blas as blas
import scipy.linalg.lapack as lapack
from numpy.typing import NDArray

from alignpref.acquisition.precision import (
    FLOAT64_EPS,
    Float32Rewards,
    PairwiseForm32,
    float32_gamma,
    rescore_contenders,
    weights_toward_zero,
)

FloatArray = NDArray[np.float64]
Float32Array = NDArray[np.float32]
IndexArray = NDArray[np.intp]
#: ``(queries, form) -> (k, n)``: the per-row results of a float32 pairwise pass with ``form``.
Float32Pass = Callable[[IndexArray, "PairwiseForm32 | LowRankForm"], FloatArray]


def _gamma64(n: int) -> float:
    terms = n * FLOAT64_EPS / 2.0
    return terms / (1.0 - terms)


@dataclass(frozen=True)
class ScreeningPlan:
    """How to screen: the rank, the range finder's settings, how many candidates set the lower bound.

    Attributes:
        rank: ``r``, columns of ``U``.
        oversampling: extra columns of the range finder (their Ritz values estimate ``sigma``).
        power_iterations: products with ``G`` after the first.
        n_top: candidates of highest upper bound scored in float64 for the lower bound ``L``.
        max_direct: up to this many survivors are scored in float64 directly; more take the full
            float32 pass first (whose form costs about ``M^2`` memory passes to build).
        seed: seed of the range finder's random matrix (the bound holds for any).
    """

    rank: int
    oversampling: int = 32
    power_iterations: int = 2
    n_top: int = 32
    max_direct: int = 256
    seed: int = 0

    #: Fewest samples for screening: below, the full product is cheap.
    min_samples = 1000
    #: Fewest candidates per sample: the certification costs about ``M / 6`` full rows.
    min_queries_per_sample = 8

    @classmethod
    def choose(cls, n_queries: int, n_samples: int) -> ScreeningPlan | None:
        """The plan for ``N`` pairwise candidates and ``M`` samples, or ``None`` where screening does not pay."""
        if n_samples < cls.min_samples or n_queries < cls.min_queries_per_sample * n_samples:
            return None
        return cls(rank=int(min(128, max(32, n_samples // 64))), max_direct=max(32, n_samples // 16))


@dataclass(frozen=True)
class LowRankForm:
    """The certified approximation ``F <= mu + U diag(theta) U^T + sigma I`` (as quadratic forms on ``y >= 0``).

    Attributes:
        matrix: ``[U | 1 | v]`` ``(M, r + 2)`` in float32 (``U`` is defined as this rounding).
        eigenvalues: ``theta (r,)``.
        along_weights: ``U^T v (r,)`` in float64 (``(v - x) . u_k = along_weights_k - x . u_k``).
        column_norms: ``|u_k| (r,)``.
        sigma: the certified bound on the residual's largest eigenvalue.
        mean: ``mu``.
        spread: half the range of ``F`` (for the margins' perturbation).
        weights_norm: ``|v|^2``.
        weights32: the weights rounded toward zero.
    """

    matrix: Float32Array
    eigenvalues: FloatArray
    along_weights: FloatArray
    column_norms: FloatArray
    sigma: float
    mean: float
    spread: float
    weights_norm: float
    weights32: Float32Array

    @property
    def n_columns(self) -> int:
        return int(self.matrix.shape[1])

    @property
    def rank(self) -> int:
        return int(self.eigenvalues.shape[0])

    #: Rows of :meth:`products`' results.
    n_results = 8

    @classmethod
    def certify(cls, F: FloatArray, weights: FloatArray, weights32: Float32Array, plan: ScreeningPlan) -> LowRankForm:
        """The approximation of ``F (M, M)`` with its certified ``sigma``."""
        n_samples = F.shape[0]
        mean = float(F.mean())
        G = F + F.T  # the quadratic form sees only the symmetric part
        G *= 0.5
        G -= mean
        U32, theta, estimate = _range_finder(G, plan)
        U = U32.astype(np.float64)
        norms = np.sqrt(np.einsum("ij,ij->j", U, U))
        frobenius = float(np.sqrt(np.einsum("ij,ij->", G, G)))
        # E = G - U diag(theta) U^T in place of G (the Fortran routine sees G^T: E is symmetric).
        blas.dgemm(-1.0, U * theta, U, beta=1.0, c=G.T, trans_b=True, overwrite_c=True)
        forming = 2.0 * _gamma64(plan.rank + 4) * (frobenius + n_samples * abs(mean) + float(np.abs(theta) @ norms**2))
        sigma = _certify_largest_eigenvalue(G, max(estimate, 0.0), forming)
        matrix = np.empty((n_samples, plan.rank + 2), dtype=np.float32)
        matrix[:, : plan.rank] = U32
        matrix[:, plan.rank] = 1.0
        matrix[:, plan.rank + 1] = weights
        spread = 0.5 * (float(F.max()) - float(F.min()))
        return cls(matrix, theta, U.T @ weights, norms, sigma, mean, spread, float(weights @ weights), weights32)

    def products(self, x: Float32Array, out: Float32Array) -> tuple[FloatArray, ...]:
        """Per-row sums of the rows ``x (n, M)`` (``out (n, r + 2)`` a buffer) that :meth:`upper_bounds` takes."""
        np.matmul(x, self.matrix, out=out)
        rank = self.rank
        along = out[:, :rank].astype(np.float64)  # x . u_k
        other = self.along_weights - along  # (v - x) . u_k
        magnitudes = np.abs(self.eigenvalues)
        weighted_norms = magnitudes * self.column_norms
        norm_x = np.einsum("ij,ij->i", x, x).astype(np.float64)
        return (
            (along * along) @ self.eigenvalues,
            (other * other) @ self.eigenvalues,
            np.abs(along) @ weighted_norms,
            np.abs(other) @ weighted_norms,
            (along * along) @ magnitudes + (other * other) @ magnitudes,
            out[:, rank].astype(np.float64),
            out[:, rank + 1].astype(np.float64),
            norm_x,
        )

    def upper_bounds(self, results: FloatArray, probability_error: float, reference: float) -> FloatArray:
        """Upper bounds ``(n,)`` of the float64 scores from :meth:`products`' rows ``results (8, n)``.

        ``probability_error`` is ``D`` of the rows (:meth:`Float32Rewards.probability_error`),
        ``reference`` the rewards' scale ``sum_i v_i L_i`` (for the float64 reference's margins).
        """
        quadratic, quadratic_other, slope, slope_other, magnitude, mass, crossed, norm_x = results
        n_samples = self.matrix.shape[0]
        gamma = float32_gamma(n_samples + 1)
        # |x|^2 and |v - x|^2 from below and above (float32 sums of one sign: relative gamma).
        norm_x_high = norm_x * (1.0 + 1.01 * gamma)
        norm_other = self.weights_norm - 2.0 * crossed + norm_x
        norm_other_high = np.maximum(norm_other + 1.01 * gamma * (2.0 * crossed + norm_x), 0.0)
        norm_other_high += 4.0 * FLOAT64_EPS * self.weights_norm
        length_x = np.sqrt(norm_x_high)
        sum_terms = float(np.abs(self.eigenvalues) @ self.column_norms**2)
        # x . u_k is off by at most gamma |x| |u_k| (Cauchy-Schwarz); (v - x) . u_k also by the float64 v . u_k.
        shift_x = gamma * length_x
        shift_other = shift_x + _gamma64(n_samples) * np.sqrt(self.weights_norm)
        error_x = shift_x * (2.0 * slope + shift_x * sum_terms)
        error_other = shift_other * (2.0 * slope_other + shift_other * sum_terms)
        arithmetic = 4.0 * (self.rank + 2) * FLOAT64_EPS * magnitude
        sigma = max(self.sigma, 0.0)
        top_x = quadratic + 2.0 * error_x + arithmetic + sigma * norm_x_high
        top_other = quadratic_other + 2.0 * error_other + arithmetic + sigma * norm_other_high
        likely = 1.0 - mass
        # The masses are float32 sums of one sign, off by gamma (1 - s is off by gamma s).
        term_x = _ratio(top_x + 2.02 * gamma * np.abs(top_x), mass)
        term_other = _ratio(top_other, likely) + 2.02 * gamma * _ratio(np.abs(top_other) * mass, likely**2)
        perturbation = 2.0 * 6.0 * self.spread * probability_error
        float64_reference = FLOAT64_EPS * (
            (16 * n_samples + 64) * (self.spread + abs(self.mean)) + 6.0 * self.spread * (reference + 16.0)
        )
        upper: FloatArray = term_x + term_other + self.mean + perturbation + float64_reference + 1e-30
        upper[mass >= 1.0 - 2.0**-10] = np.inf
        return upper


def _ratio(numerator: FloatArray, denominator: FloatArray) -> FloatArray:
    """``numerator / denominator`` with 0 where the denominator is 0 (an answer of mass 0 has no term)."""
    return np.divide(numerator, denominator, out=np.zeros_like(numerator), where=denominator > 0)


def _range_finder(G: FloatArray, plan: ScreeningPlan) -> tuple[Float32Array, FloatArray, float]:
    """``U (M, r)``, ``theta (r,)`` of largest magnitude, and the largest dropped Ritz value (an estimate of sigma).

    All in float32: their accuracy makes the bound tight, not valid (the residual is formed exactly).
    """
    n_samples = G.shape[0]
    width = min(n_samples, plan.rank + plan.oversampling)
    G32 = G.astype(np.float32)
    basis = G32 @ np.random.default_rng(plan.seed).standard_normal((n_samples, width)).astype(np.float32)
    for _ in range(plan.power_iterations):
        basis = G32 @ np.linalg.qr(basis)[0]
    Q = np.linalg.qr(basis)[0]
    ritz, vectors = np.linalg.eigh(Q.T @ (G32 @ Q))
    order = np.argsort(-np.abs(ritz))
    kept, dropped = order[: plan.rank], order[plan.rank :]
    estimate = float(ritz[dropped].max()) if dropped.shape[0] else 0.0
    return Q @ vectors[:, kept], ritz[kept].astype(np.float64), estimate


def _certify_largest_eigenvalue(residual: FloatArray, estimate: float, forming: float) -> float:
    """A rigorous upper bound on ``lambda_max(residual)`` (symmetric, float64, overwritten).

    Tries ``sigma' = 1.25 estimate``, then 1.6 times more, six times in all: ``sigma' I - E`` is
    factored in place; when every try fails, Gershgorin's bound (valid, usually loose). LAPACK sees
    the transpose, so it factors the upper triangle (in C order) and leaves the strictly lower one,
    a copy of ``E`` for the next try.
    """
    n = residual.shape[0]
    diagonal = residual.diagonal().copy()
    scale = float(np.abs(diagonal).max(initial=0.0)) + forming
    trial = 1.25 * estimate + 1e-12 * scale + forming
    for _ in range(6):
        for row in range(n):
            np.negative(residual[row, row + 1 :], out=residual[row, row + 1 :])
        residual[np.diag_indices(n)] = trial - diagonal
        factor, info = lapack.dpotrf(residual.T, lower=1, clean=0, overwrite_a=1)
        if info == 0:
            size = float(lapack.dlantr("F", factor, uplo="L")) ** 2
            rounding = _gamma64(n + 1) * size + FLOAT64_EPS * (abs(trial) + scale)
            return trial + 2.0 * (rounding + forming)
        for row in range(n):
            residual[row, row + 1 :] = residual[row + 1 :, row]
        trial = 1.6 * trial + 1e-12 * scale
    # Gershgorin: lambda_max(E) <= max_i (E_ii + sum_{j != i} |E_ij|), sums of one sign off by gamma_n.
    residual[np.diag_indices(n)] = 0.0
    gershgorin = float(np.max(diagonal + np.abs(residual).sum(axis=1)))
    return gershgorin + 2.0 * (_gamma64(n + 1) * (abs(gershgorin) + scale) + forming)


def screen_pairs(
    F: FloatArray,
    weights: FloatArray,
    queries: IndexArray,
    rewards: Float32Rewards,
    full_form: Callable[[], PairwiseForm32 | None],
    plan: ScreeningPlan,
    rescore: Callable[[IndexArray], FloatArray],
    float32_pass: Float32Pass,
) -> FloatArray:
    """Scores ``(N,)`` of pairwise ``queries``: float64 for the best and its ties, upper bounds for the screened out.

    Args:
        F: ``(M, M)`` alignment matrix.
        weights: ``(M,)`` sample weights.
        queries: ``(N, 2)`` candidates.
        rewards: their float32 rewards.
        full_form: builds the full float32 form of ``F`` (for more than ``plan.max_direct`` survivors).
        plan: the screening plan.
        rescore: ``rows -> `` float64 scores of those candidates.
        float32_pass: ``(queries, form) -> (k, n)`` per-row results of a float32 pass with ``form``.
    """
    approximation = LowRankForm.certify(F, weights, weights_toward_zero(weights), plan)
    probability_error = rewards.probability_error(weights)
    reference = float(weights @ rewards.half_ranges)
    upper = approximation.upper_bounds(float32_pass(queries, approximation), probability_error, reference)
    top = np.argsort(-upper, kind="stable")[: plan.n_top]
    lower = float(np.max(rescore(top)))
    survivors = np.flatnonzero(upper >= lower)
    form = full_form() if survivors.shape[0] > plan.max_direct else None
    if form is None:
        upper[survivors] = rescore(survivors)
        return upper
    q, s, c = float32_pass(queries[survivors], form)
    upper[survivors] = rescore_contenders(
        form.scores(q, s, c),
        form.bound(q, s, c, probability_error, reference),
        lambda rows: rescore(survivors[rows]),
    )
    return upper
