"""Batches of queries chosen jointly: several questions out at once, each worth asking given the others.

A batch ``B = (Q_1, ..., Q_n)`` is answered as a whole before the posterior moves (a crowd answers
in parallel). Given ``w``, the answers are independent, so the probability of the joint answer
``a = (a_1, ..., a_n)`` under sample ``i`` is ``L_a[i] = prod_j P(a_j | Q_j, w_i)``, and with
``x_a = v * L_a`` (``v`` the sample weights):

- **pi^f** (expected alignment after all ``n`` answers):
  ``J(B) = sum_a x_a^T F x_a / sum_i x_a[i]``, the paper's greedy objective with the joint
  answer in place of one answer;
- **pi^MI** (information of the joint answer): ``J(B) = H(sum_i v_i L_a[i]) - sum_i v_i sum_j H(P(. | Q_j, w_i))``.

:func:`batch_objective` computes ``J`` exactly over the ``k^n`` joint answers
(:func:`joint_expected_alignment`, :func:`joint_mutual_information`). The strategies
(:data:`BATCH_STRATEGIES`, by name):

- ``"greedy"`` (:class:`GreedyBatch`, the default) adds one query at a time, scoring every
  candidate ``c`` *given the answers of the chosen set* ``S`` *in expectation*: the acquisition's
  own score of ``c`` under the posterior after each joint answer ``a_S``, averaged with weights
  ``P(a_S)`` (a posterior-weighted mixture over the chosen queries' answers). For pi^f that average
  is exactly ``J(S + c)``; for pi^MI it is ``J(S + c) - J(S)`` (the chain rule of information), so
  greedy maximizes the joint objective one query at a time. Any acquisition of the registry works
  this way (volume removal, max regret, random: their score under each conditional posterior).
  While ``k^|S|`` is at most ``max_answer_combinations`` the joint answers are enumerated (exact);
  beyond, ``n_answer_samples`` joint answers are drawn from the predictive distribution
  (draw a sample ``w_i`` by weight, then each answer from ``P(. | Q_j, w_i)``) and averaged, an
  unbiased estimate of the same mixture.
- ``"exhaustive"`` (:class:`ExhaustiveBatch`): the best batch by the exact ``J`` over every
  subset of candidates (``C(N, n) k^n`` terms: a reference for small problems).
- APReL's baselines (Biyik and Sadigh 2018, learned from APReL's query optimizers and re-derived
  here): ``"top"`` (:class:`TopScoresBatch`, the ``n`` best single scores), ``"medoids"``
  (:class:`MedoidsBatch`, the medoids of ``n`` clusters of the best ``reduced_size`` candidates)
  and ``"dpp"`` (:class:`DPPBatch`, the mode of a determinantal point process whose quality is the
  score and whose similarity is a Gaussian kernel of the distance between queries, by greedy MAP).
  Where APReL measures the distance between queries by their feature differences, which only
  linear rewards have, the distance here is between the queries' *answer profiles*: the
  probabilities of their answers under the posterior samples (any reward family; for a linear
  reward a smooth function of the feature difference under the posterior). A pair and its
  reverse are the same question: the distance of pairs takes the nearer of the two orders.

Every strategy accepts ``pending`` queries already out (asked, not yet answered): greedy and
exhaustive choose the new queries given the pending queries' answers in expectation, DPP
conditions on them as already selected, and no strategy returns a candidate that is pending.
The queries returned are distinct.

**Cost** (``N`` candidates, ``M`` samples, ``C`` conditioning answers per step, ``k`` answers
per query). Greedy makes ``sum_{j<n} min(k^j, n_answer_samples)`` acquisition calls at most (each
a full score of the ``N`` candidates under one conditional posterior; pi^f's ``F`` is computed
once per batch, not per call): for ``k = 2`` and the defaults (``max_answer_combinations = 32``,
``n_answer_samples = 32``), 1, 3, 7, 15, 31, 63 calls for ``n = 1..6`` and at most 32 more for
each further query (``n = 10``: at most 191, against the 10 of ten sequential asks). pi^MI needs
no call per joint answer: its information is linear in the posterior weights except for the
entropy of the mean answer, so a greedy step is one ``(N k, M) @ (M, C)`` product over its ``C``
joint answers; the candidates' answer probabilities and entropies it needs depend on the samples
only, and are computed once per sample set and kept (the steps of a batch, and a labeling session's
successive top-ups, reuse them until the samples move). The baselines cost one call plus
``O(reduced_size^2 min(M, 256))``. Exhaustive costs ``C(N, n)`` evaluations of ``k^n`` joint answers.

**Accuracy.** With enumeration (``k^(n-1) <= max_answer_combinations``, so ``n <= 6`` pairs by
default) greedy scores each step exactly. With sampling, each step's mixture carries Monte Carlo
error ``O(1/sqrt(n_answer_samples))`` relative to the spread of the conditional scores. For
pi^MI, whose ``J`` is monotone submodular in the batch (answers independent given ``w``), exact
greedy is within ``1 - 1/e`` of the best batch (Nemhauser, Wolsey and Fisher 1978); pi^f's ``J``
has no such guarantee. docs/batch.md gives measured ratios to the exhaustive optimum.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import math
import threading
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.special import logsumexp, xlogy

from alignpref._registry import Registry
from alignpref._validation import as_float_array, positive_int, positive_scalar
from alignpref.acquisition._threads import default_threads, run_workers
from alignpref.acquisition.base import (
    DEFAULT_CHUNK_ENTRIES,
    AcquisitionFunction,
    QueryContext,
    pick_best,
    row_slices,
    scores_of,
)
from alignpref.acquisition.expected_alignment import ExpectedAlignment
from alignpref.acquisition.mutual_information import MutualInformation, pair_answer_entropies
from alignpref.errors import InvalidInputError
from alignpref.metrics.base import AlignmentMetric
from alignpref.posterior import Belief
from alignpref.queries import query_codes

FloatArray = NDArray[np.float64]
IndexArray = NDArray[np.intp]

_FLOAT_MAX = float(np.finfo(np.float64).max)

#: Posterior samples in an answer profile (the distance between queries of the APReL baselines).
PROFILE_SAMPLES = 256


# ----------------------------------------------------------------- joint answers
def answer_combinations(n_queries: int, n_answers: int) -> IndexArray:
    """Every joint answer of ``n_queries`` queries of ``n_answers`` answers: ``(n_answers^n_queries, n_queries)``."""
    grid = itertools.product(range(n_answers), repeat=n_queries)
    return np.array(list(grid), dtype=np.intp).reshape(n_answers**n_queries, n_queries)


def joint_log_likelihoods(log_probabilities: FloatArray, combinations: IndexArray) -> FloatArray:
    """``log L_a[i] = sum_j log P(a_j | Q_j, w_i)``: ``(C, M)``.

    Args:
        log_probabilities: ``(n, k, M)`` answer log-probabilities of the batch's queries.
        combinations: ``(C, n)`` joint answers (an answer position per query).
    """
    n_queries = log_probabilities.shape[0]
    total = np.zeros((combinations.shape[0], log_probabilities.shape[2]))
    for j in range(n_queries):
        total += log_probabilities[j, combinations[:, j], :]
    return total


def _reweighted(log_weights: FloatArray, log_likelihoods: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Per joint answer: ``log P(a)`` ``(C,)`` and the normalized posterior weights after it ``(C, M)``."""
    joint = log_weights[None, :] + log_likelihoods
    log_mass = logsumexp(joint, axis=1)
    with np.errstate(invalid="ignore"):  # an answer of probability 0 (log mass -inf) gets weights NaN, never used
        posterior = np.exp(joint - log_mass[:, None])
    return log_mass, posterior


def _log(weights: FloatArray) -> FloatArray:
    with np.errstate(divide="ignore"):
        return np.log(weights)


def joint_expected_alignment(log_probabilities: Any, F: Any, weights: Any) -> float:
    """pi^f's ``J(B)``: the expected alignment of the posterior after every answer of the batch.

    Args:
        log_probabilities: ``(n, k, M)`` ``log P(a | Q_j, w_i)`` of the batch's queries.
        F: ``(M, M)`` alignment matrix.
        weights: ``(M,)`` sample weights summing to 1.
    """
    logs = as_float_array(log_probabilities, "log_probabilities", ndim=3, finite=False)
    matrix = as_float_array(F, "F", ndim=2)
    v = as_float_array(weights, "weights", ndim=1)
    log_likelihoods = joint_log_likelihoods(logs, answer_combinations(logs.shape[0], logs.shape[1]))
    x = v[None, :] * np.exp(log_likelihoods)
    mass = x.sum(axis=1)
    numerator = np.einsum("ci,ci->c", x @ matrix, x)
    return float(np.sum(np.divide(numerator, mass, out=np.zeros_like(mass), where=mass > 0)))


def joint_mutual_information(log_probabilities: Any, weights: Any) -> float:
    """pi^MI's ``J(B)``: the mutual information in nats between the batch's joint answer and ``w``.

    Args:
        log_probabilities: ``(n, k, M)`` ``log P(a | Q_j, w_i)``.
        weights: ``(M,)`` sample weights summing to 1.
    """
    logs = as_float_array(log_probabilities, "log_probabilities", ndim=3, finite=False)
    v = as_float_array(weights, "weights", ndim=1)
    log_likelihoods = joint_log_likelihoods(logs, answer_combinations(logs.shape[0], logs.shape[1]))
    predictive = np.exp(log_likelihoods) @ v
    marginal_entropy = -float(xlogy(predictive, predictive).sum())
    probabilities = np.exp(logs)
    conditional_entropy = -float((xlogy(probabilities, probabilities).sum(axis=(0, 1))) @ v)
    return max(marginal_entropy - conditional_entropy, 0.0)


def query_log_probabilities_of(context: QueryContext, queries: IndexArray) -> FloatArray:
    """``(n, k, M)`` answer log-probabilities of any ``queries`` (item indices) under ``context``'s samples."""
    if queries.shape[0] == 0:
        return np.zeros((0, context.feedback.n_answers(queries.shape[1]), context.item_rewards.shape[0]))
    return replace(context, queries=queries).answer_log_probabilities(slice(0, queries.shape[0]))


def batch_objective(acquisition: AcquisitionFunction, context: QueryContext, queries: Any) -> float:
    """The exact joint objective ``J`` of the batch ``queries (n, k)`` for pi^MI or pi^f (see the module doc).

    Raises:
        InvalidInputError: the acquisition is neither pi^MI nor pi^f (no joint objective is defined).
    """
    batch = np.asarray(queries, dtype=np.intp)
    logs = query_log_probabilities_of(context, batch)
    if isinstance(acquisition, MutualInformation):
        return joint_mutual_information(logs, context.belief.weights)
    if isinstance(acquisition, ExpectedAlignment):
        return joint_expected_alignment(logs, acquisition.alignment_matrix(context), context.belief.weights)
    raise InvalidInputError(
        "acquisition", f"the joint objective is defined for pi^MI and pi^f, not for {acquisition.name!r}"
    )


# ------------------------------------------------------------------ strategies
def _available(context: QueryContext, pending: IndexArray) -> NDArray[np.bool_]:
    """``(N,)`` whether each candidate is neither pending nor a repeat of an earlier candidate.

    A query's identity is its sorted items (a pair and its reverse are the same question). Vectorized:
    every top-up of a labeling session runs it over all the candidates.
    """
    candidates, taken = np.sort(context.queries, axis=1), np.sort(pending, axis=1)
    n_items = int(max(candidates.max(initial=0), taken.max(initial=0))) + 1
    codes = query_codes(candidates, n_items)
    available = np.zeros(candidates.shape[0], dtype=bool)
    if codes is not None:  # one number per query: a 1-D unique and lookup
        available[np.unique(codes, return_index=True)[1]] = True  # each distinct query's first occurrence
        pending_codes = query_codes(taken, n_items)
        assert pending_codes is not None  # the same radix as the candidates'
        return available & ~np.isin(codes, pending_codes)
    keys, first, inverse = np.unique(candidates, axis=0, return_index=True, return_inverse=True)
    available[first] = True
    if pending.shape[0]:
        matches = (keys[:, None, :] == taken[None, :, :]).all(axis=2).any(axis=1)  # (distinct,) pending
        available &= ~matches[inverse.reshape(-1)]
    return available


class BatchStrategy(ABC):
    """Chooses ``n`` distinct candidates to ask together, given the queries already pending."""

    name: str = "batch"

    def select(
        self, acquisition: AcquisitionFunction, context: QueryContext, n: int, pending: IndexArray
    ) -> IndexArray:
        """``(n,)`` rows of ``context.queries`` (distinct, none pending), best first.

        Args:
            acquisition: the policy's acquisition function.
            context: candidates, rewards, belief, beta and the generator of the learner.
            n: how many queries to add.
            pending: ``(P, k)`` queries already out whose answers have not come back.

        Raises:
            InvalidInputError: fewer than ``n`` candidates are distinct and not pending.
        """
        available = _available(context, pending)
        _check_room(n, available)
        return self._choose(acquisition, context, n, pending, available)

    @abstractmethod
    def _choose(
        self,
        acquisition: AcquisitionFunction,
        context: QueryContext,
        n: int,
        pending: IndexArray,
        available: NDArray[np.bool_],
    ) -> IndexArray:
        """:meth:`select` once ``available`` ``(N,)`` (distinct, not pending) is known to hold ``n`` candidates."""


def _check_room(n: int, available: NDArray[np.bool_]) -> None:
    if int(available.sum()) < n:
        raise InvalidInputError(
            "n", f"asks for {n} new queries, but only {int(available.sum())} candidates are distinct and not pending"
        )


class _CachedMetric(AlignmentMetric):
    """A metric whose matrix and factors among one fixed sample set are computed once (one batch selection)."""

    def __init__(self, metric: AlignmentMetric, samples: FloatArray) -> None:
        self.metric, self.samples, self.name = metric, samples, metric.name
        self._matrix: FloatArray | None = None
        self._factors: tuple[FloatArray, FloatArray] | str | None = "unset"

    def matrix(self, params_a: FloatArray, params_b: FloatArray) -> FloatArray:
        if params_a is self.samples and params_b is self.samples:
            if self._matrix is None:
                self._matrix = self.metric.matrix(params_a, params_b)
            return self._matrix
        return self.metric.matrix(params_a, params_b)

    def factors(self, params: FloatArray) -> tuple[FloatArray, FloatArray] | None:
        if params is not self.samples:
            return self.metric.factors(params)
        if isinstance(self._factors, str):
            self._factors = self.metric.factors(params)
        return self._factors


def _reusing_sample_work(acquisition: AcquisitionFunction, context: QueryContext) -> AcquisitionFunction:
    """pi^f with ``F`` computed once for the whole selection (it depends on the samples, not on the weights)."""
    if not isinstance(acquisition, ExpectedAlignment):
        return acquisition
    cached = copy.copy(acquisition)
    cached.metric = _CachedMetric(acquisition.metric, context.belief.samples)
    return cached


class GreedyBatch(BatchStrategy):
    """Add the query whose score, averaged over the chosen queries' joint answers, is the highest.

    Args:
        max_answer_combinations: enumerate the chosen queries' joint answers while there are at most this many.
        n_answer_samples: otherwise, average over this many joint answers drawn from the predictive distribution.
    """

    name = "greedy"

    def __init__(self, max_answer_combinations: int = 32, n_answer_samples: int = 32) -> None:
        self.max_answer_combinations = positive_int(max_answer_combinations, "max_answer_combinations")
        self.n_answer_samples = positive_int(n_answer_samples, "n_answer_samples")

    def _choose(
        self,
        acquisition: AcquisitionFunction,
        context: QueryContext,
        n: int,
        pending: IndexArray,
        available: NDArray[np.bool_],
    ) -> IndexArray:
        scorer = _reusing_sample_work(acquisition, context)
        chosen: list[int] = []
        for _ in range(n):
            given = np.concatenate([pending, context.queries[chosen]]) if chosen else pending
            scores = self.conditional_scores(scorer, context, given)
            choice = pick_best(scores, context.rng, available)
            chosen.append(choice)
            available[choice] = False
        return np.array(chosen, dtype=np.intp)

    def conditional_scores(
        self, acquisition: AcquisitionFunction, context: QueryContext, given: IndexArray
    ) -> FloatArray:
        """``(N,)`` ``sum_a P(a) score(c | posterior after a)`` over the joint answers ``a`` of ``given (n, k)``.

        With nothing given, the acquisition's own scores. Joint answers are enumerated while there
        are at most ``max_answer_combinations``, else drawn (``n_answer_samples``) with ``context.rng``.
        """
        n_candidates = context.queries.shape[0]
        if given.shape[0] == 0:
            return scores_of(acquisition, context)
        belief = context.belief
        logs = query_log_probabilities_of(context, given)
        n_answers = logs.shape[1]  # answers per query of the response model (k for choices)
        exact = n_answers ** given.shape[0] <= self.max_answer_combinations
        if exact:
            combinations = answer_combinations(given.shape[0], n_answers)
        else:
            combinations, counts = self._drawn_answers(logs, belief.weights, context.rng)
        log_likelihoods = joint_log_likelihoods(logs, combinations)
        log_mass, posteriors = _reweighted(_log(belief.weights), log_likelihoods)
        mixture = np.exp(log_mass) if exact else counts / counts.sum()
        if type(acquisition) is MutualInformation:
            kept = mixture > 0
            return _mixed_information(context, posteriors[kept], mixture[kept])
        total = np.zeros(n_candidates)
        for index in np.flatnonzero(mixture > 0):
            conditional = Belief(belief.samples, posteriors[index], belief.log_density + log_likelihoods[index])
            total += mixture[index] * scores_of(acquisition, replace(context, belief=conditional))
        return total

    def _drawn_answers(
        self, logs: FloatArray, weights: FloatArray, rng: np.random.Generator
    ) -> tuple[IndexArray, FloatArray]:
        """Distinct joint answers drawn from the predictive distribution, ``(C, n)``, with their counts ``(C,)``."""
        n_queries, n_answers, n_samples = logs.shape
        drawn_samples = rng.choice(n_samples, size=self.n_answer_samples, p=weights)
        cumulative = np.cumsum(np.exp(logs[:, :, drawn_samples]), axis=1)  # (n, k, S)
        uniforms = rng.random((n_queries, self.n_answer_samples))
        answers = (uniforms[:, None, :] > cumulative).sum(axis=1)
        answers = np.minimum(answers, n_answers - 1).T  # (S, n)
        unique, counts = np.unique(answers, axis=0, return_counts=True)
        return unique.astype(np.intp), counts.astype(np.float64)


#: Most entries ``N k M`` of the candidates' answer probabilities that :class:`_CandidateAnswers` keeps.
MAX_KEPT_ANSWER_ENTRIES = 8_000_000


class _CandidateAnswers:
    """The candidates' answer probabilities ``(N, A', M)`` and entropies ``(N, M)`` under one sample set, kept
    (:func:`_answer_terms`: ``A' = 1`` for pairwise choices).

    They depend on the samples' item rewards, beta, the candidates and the response model, not on the
    weights: a labeling session's successive top-ups (``ask(P + 1)``) and the steps of one greedy batch
    reuse them until the posterior's samples move (a rejuvenation), instead of computing them per step.
    One entry per process (the last sample set), at most :data:`MAX_KEPT_ANSWER_ENTRIES` entries; each
    row is computed as the uncached path computes it, so scores are the same to the last bit.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._key: bytes | None = None
        self._terms: tuple[FloatArray, FloatArray] | None = None

    def get(self, context: QueryContext, chunk: int) -> tuple[FloatArray, FloatArray] | None:
        n_candidates = context.queries.shape[0]
        if n_candidates * context.n_answers * context.item_rewards.shape[0] > MAX_KEPT_ANSWER_ENTRIES:
            return None
        digest = hashlib.blake2b(digest_size=16)
        for part in (context.item_rewards, context.queries):
            digest.update(np.ascontiguousarray(part).tobytes())
            digest.update(repr((part.dtype.str, part.shape)).encode())
        digest.update(repr((float(context.beta), context.feedback)).encode())
        key = digest.digest()
        with self._lock:
            if key == self._key and self._terms is not None:
                return self._terms
        n_samples = context.item_rewards.shape[0]
        probabilities = np.empty((n_candidates, 1 if context.has_margins else context.n_answers, n_samples))
        entropies = np.empty((n_candidates, n_samples))
        chunks = list(row_slices(slice(0, n_candidates), chunk))
        context.halved_item_rewards  # noqa: B018 (computed once, before the workers read it)

        def work(worker: int, n_workers: int) -> None:  # elementwise only: the same bits on any number of workers
            for rows in chunks[worker::n_workers]:
                probabilities[rows], entropies[rows] = _answer_terms(context, rows)

        run_workers(work, min(default_threads(None), len(chunks)))
        terms = (probabilities, entropies)
        with self._lock:
            self._key, self._terms = key, terms
        return terms


_CANDIDATE_ANSWERS = _CandidateAnswers()


def _answer_terms(context: QueryContext, rows: slice) -> tuple[FloatArray, FloatArray]:
    """The answer probabilities ``(n, A', M)`` and their entropies ``(n, M)`` of the candidates ``rows``.

    For pairwise Boltzmann choices (:attr:`QueryContext.has_margins`) only the first answer's, ``A' = 1``
    (the second's is its complement), from the margins ``m`` as pi^MI's own float64 kernel takes them
    (:class:`~alignpref.acquisition.MutualInformation`): ``sigmoid(m)``, and the entropy
    ``|m| sigmoid(-|m|) - log sigmoid(|m|)``, two nonnegative terms; else every answer's, ``A' = A``.
    """
    if context.has_margins:
        margins = context.margins(rows, np.empty((rows.stop - rows.start, context.item_rewards.shape[0])))
        first_favoured = margins >= 0.0
        unfavoured, favoured = np.empty_like(margins), np.empty_like(margins)
        entropies = pair_answer_entropies(margins, unfavoured, favoured)
        first = np.where(first_favoured, favoured, unfavoured)  # sigmoid(m)
        return first[:, None, :], np.where(np.isnan(entropies), 0.0, entropies)
    logs = context.answer_log_probabilities(rows)  # (n, k, M)
    probabilities = np.exp(logs)
    # P log P -> 0 as P -> 0: a log-probability of -inf must not give 0 * -inf.
    entropies = -(probabilities * np.maximum(logs, -_FLOAT_MAX)).sum(axis=1)  # (n, M)
    return probabilities, entropies


def _mixed_information(context: QueryContext, posteriors: FloatArray, mixture: FloatArray) -> FloatArray:
    """pi^MI's ``sum_c mixture_c MI(candidate | posteriors_c)`` for all candidates: ``(N,)``.

    The information is linear in the weights but for the entropy of the mean answer, so every
    conditional posterior ``posteriors (C, M)`` is one column of a matrix product per chunk of candidates
    instead of one acquisition call each. The candidates' answer probabilities and entropies are kept
    while the samples stay (:class:`_CandidateAnswers`).
    """
    n_candidates, n_answers = context.queries.shape[0], context.n_answers
    n_samples = posteriors.shape[1]
    mean_weights = mixture @ posteriors  # (M,): the conditional entropies' weights, averaged
    scores = np.empty(n_candidates)
    chunk = max(1, DEFAULT_CHUNK_ENTRIES // (n_answers * max(n_samples, posteriors.shape[0])))
    kept = _CANDIDATE_ANSWERS.get(context, chunk)
    for rows in row_slices(slice(0, n_candidates), chunk):
        probabilities, entropies = (kept[0][rows], kept[1][rows]) if kept is not None else _answer_terms(context, rows)
        n_rows, width = probabilities.shape[:2]
        # The mean answers per conditional posterior, (n, A', C): one product of the rows of every answer.
        means = np.clip(probabilities.reshape(n_rows * width, n_samples) @ posteriors.T, 0.0, 1.0)
        means = means.reshape(n_rows, width, -1)
        uncertainty = -xlogy(means, means).sum(axis=1)  # (n, C)
        if width == 1:  # pairs: the second answer's mean is the complement (the posteriors' weights sum to 1)
            second = 1.0 - means[:, 0]
            uncertainty -= xlogy(second, second)
        scores[rows] = np.maximum(uncertainty @ mixture - entropies @ mean_weights, 0.0)
    return scores


class ExhaustiveBatch(BatchStrategy):
    """The batch of the highest exact joint objective over every subset of candidates (pi^MI, pi^f; small problems).

    Args:
        max_batches: refuse problems with more subsets than this.
    """

    name = "exhaustive"

    def __init__(self, max_batches: int = 20_000) -> None:
        self.max_batches = positive_int(max_batches, "max_batches")

    def _choose(
        self,
        acquisition: AcquisitionFunction,
        context: QueryContext,
        n: int,
        pending: IndexArray,
        available: NDArray[np.bool_],
    ) -> IndexArray:
        rows = np.flatnonzero(available)
        if math.comb(rows.shape[0], n) > self.max_batches:
            raise InvalidInputError(
                "n", f"{math.comb(rows.shape[0], n)} batches of {n} are more than max_batches = {self.max_batches}"
            )
        best_value, best = -np.inf, None
        for subset in itertools.combinations(rows.tolist(), n):
            value = batch_objective(acquisition, context, np.concatenate([pending, context.queries[list(subset)]]))
            if value > best_value:
                best_value, best = value, subset
        assert best is not None
        return np.array(best, dtype=np.intp)


class TopScoresBatch(BatchStrategy):
    """APReL's greedy baseline: the ``n`` candidates of the highest single scores (ties by candidate order)."""

    name = "top"

    def _choose(
        self,
        acquisition: AcquisitionFunction,
        context: QueryContext,
        n: int,
        pending: IndexArray,
        available: NDArray[np.bool_],
    ) -> IndexArray:
        scores = scores_of(acquisition, context)
        return _best_rows(scores, available, n)


def _best_rows(scores: FloatArray, available: NDArray[np.bool_], count: int) -> IndexArray:
    """The ``count`` available rows of the highest scores, best first (stable for ties)."""
    order = np.argsort(-np.where(available, scores, -np.inf), kind="stable")
    return order[: min(count, int(available.sum()))].astype(np.intp)


def answer_profiles(context: QueryContext, queries: IndexArray) -> FloatArray:
    """``(n, k * S)`` answer probabilities of ``queries`` under ``S <= PROFILE_SAMPLES`` samples, weighted.

    Rows are centred (``P - 1/k``) and scaled by the square root of the (renormalized) sample
    weights, so the Euclidean distance of two rows is the weighted root-mean-square difference of
    the two queries' answer probabilities.
    """
    n_samples = context.item_rewards.shape[0]
    kept = np.unique(np.linspace(0, n_samples - 1, min(n_samples, PROFILE_SAMPLES)).astype(np.intp))
    weights = context.belief.weights[kept]
    weights = weights / weights.sum() if weights.sum() > 0 else np.full(kept.shape[0], 1.0 / kept.shape[0])
    logs = query_log_probabilities_of(context, queries)[:, :, kept]
    n_answers = logs.shape[1]
    profiles: FloatArray = ((np.exp(logs) - 1.0 / n_answers) * np.sqrt(weights)[None, None, :]).reshape(
        queries.shape[0], -1
    )
    return profiles


def query_distances(context: QueryContext, queries: IndexArray) -> FloatArray:
    """``(n, n)`` distances between the answer profiles of ``queries`` (pairs: the nearer of both orders)."""
    profiles = answer_profiles(context, queries)
    squared = (profiles**2).sum(axis=1)
    gram = profiles @ profiles.T
    same = squared[:, None] + squared[None, :] - 2.0 * gram
    if context.feedback.n_answers(queries.shape[1]) == 2:
        # Centred profiles of the reverse pair (two answers) are the negated ones: the distance to it uses +2 gram.
        same = np.minimum(same, squared[:, None] + squared[None, :] + 2.0 * gram)
    distances: FloatArray = np.sqrt(np.maximum(same, 0.0))
    np.fill_diagonal(distances, 0.0)
    return distances


class MedoidsBatch(BatchStrategy):
    """APReL's medoids baseline: cluster the ``reduced_size`` best candidates into ``n`` groups, ask each medoid.

    k-medoids by alternation (assign to the nearest medoid, move each medoid to its cluster's most
    central member), started from the best candidate and then farthest points, so it is deterministic.

    Args:
        reduced_size: candidates clustered (the best by score); at least ``n`` are used.
        max_iterations: alternations at most.
    """

    name = "medoids"

    def __init__(self, reduced_size: int = 100, max_iterations: int = 100) -> None:
        self.reduced_size = positive_int(reduced_size, "reduced_size")
        self.max_iterations = positive_int(max_iterations, "max_iterations")

    def _choose(
        self,
        acquisition: AcquisitionFunction,
        context: QueryContext,
        n: int,
        pending: IndexArray,
        available: NDArray[np.bool_],
    ) -> IndexArray:
        scores = scores_of(acquisition, context)
        reduced = _best_rows(scores, available, max(self.reduced_size, n))
        distances = query_distances(context, context.queries[reduced])
        medoids = [0]
        while len(medoids) < n:
            nearest = distances[:, medoids].min(axis=1)
            nearest[medoids] = -1.0
            medoids.append(int(np.argmax(nearest)))
        for _ in range(self.max_iterations):
            assignment = np.argmin(distances[:, medoids], axis=1)
            updated = []
            for cluster, medoid in enumerate(medoids):
                members = np.flatnonzero(assignment == cluster)
                if members.shape[0] == 0:
                    updated.append(medoid)
                    continue
                spread = distances[np.ix_(members, members)].sum(axis=1)
                updated.append(int(members[np.argmin(spread)]))
            if updated == medoids or len(set(updated)) < n:
                break
            medoids = updated
        chosen = reduced[np.array(medoids, dtype=np.intp)]
        return chosen[np.argsort(-scores[chosen], kind="stable")]


class DPPBatch(BatchStrategy):
    """APReL's DPP baseline: the greedy mode of a DPP over the ``reduced_size`` best candidates.

    Kernel ``L_ij = q_i S_ij q_j`` with quality ``q = exp(gamma z)`` (``z`` the scores standardized
    over the reduced set) and similarity ``S_ij = exp(-(d_ij / length)^2)``, ``d`` the distance of
    :func:`query_distances` and ``length`` its median over the reduced set. Greedy MAP adds the
    query of the largest gain in ``log det L`` (incremental Cholesky); pending queries are in the
    set from the start, so new queries are chosen unlike them.

    Args:
        reduced_size: candidates considered (the best by score).
        gamma: weight of the quality against diversity (0: diversity only).
    """

    name = "dpp"

    def __init__(self, reduced_size: int = 100, gamma: float = 1.0) -> None:
        self.reduced_size = positive_int(reduced_size, "reduced_size")
        self.gamma = float(gamma) if gamma == 0 else positive_scalar(gamma, "gamma")

    def _choose(
        self,
        acquisition: AcquisitionFunction,
        context: QueryContext,
        n: int,
        pending: IndexArray,
        available: NDArray[np.bool_],
    ) -> IndexArray:
        scores = scores_of(acquisition, context)
        reduced = _best_rows(scores, available, max(self.reduced_size, n))
        spread = scores[reduced].std()
        z = (scores[reduced] - scores[reduced].mean()) / spread if spread > 0 else np.zeros(reduced.shape[0])
        quality = np.concatenate([np.ones(pending.shape[0]), np.exp(self.gamma * z)])
        everything = np.concatenate([pending, context.queries[reduced]])
        distances = query_distances(context, everything)
        candidates = distances[pending.shape[0] :, pending.shape[0] :]
        length = float(np.median(candidates[np.triu_indices(candidates.shape[0], 1)])) if reduced.shape[0] > 1 else 1.0
        similarity = np.exp(-((distances / length) ** 2)) if length > 0 else np.ones_like(distances)
        kernel = quality[:, None] * similarity * quality[None, :]
        picked = _greedy_map(kernel, first=list(range(pending.shape[0])), count=n)
        chosen: IndexArray = reduced[np.array(picked, dtype=np.intp) - pending.shape[0]]
        return chosen


def _greedy_map(kernel: FloatArray, first: Sequence[int], count: int) -> list[int]:
    """Greedy MAP of a DPP: ``count`` indices beyond ``first``, each of the largest conditional variance.

    The conditional variance ``d_i^2 = L_ii - c_i . c_i`` of every item given the selected ones is
    kept with one incremental Cholesky row per selection (Chen, Zhang and Zhou 2018).
    """
    size = kernel.shape[0]
    rows = np.zeros((0, size))
    variance = np.diag(kernel).copy()
    selected: list[int] = []
    for position in range(len(first) + count):
        if position < len(first):
            index = first[position]
        else:
            open_variance = variance.copy()
            open_variance[selected] = -np.inf
            open_variance[: len(first)] = -np.inf
            index = int(np.argmax(open_variance))
        # An item already spanned by the selected ones (variance 0) adds nothing: its Cholesky row is 0.
        residual = kernel[index] - rows.T @ rows[:, index]
        row = residual / math.sqrt(variance[index]) if variance[index] > 0 else np.zeros(size)
        rows = np.vstack([rows, row])
        variance = variance - row**2
        selected.append(index)
    return selected[len(first) :]


BATCH_STRATEGIES: Registry[type[BatchStrategy]] = Registry(
    "batch strategy", (GreedyBatch, ExhaustiveBatch, TopScoresBatch, MedoidsBatch, DPPBatch), argument="strategy"
)
"""Every batch strategy by name, each built with its defaults by :func:`make_batch_strategy`."""


def make_batch_strategy(strategy: str | BatchStrategy) -> BatchStrategy:
    """The strategy ``strategy``: a name of :data:`BATCH_STRATEGIES` or a :class:`BatchStrategy`."""
    if isinstance(strategy, BatchStrategy):
        return strategy
    return BATCH_STRATEGIES.lookup(strategy)()
