"""Slow references the benchmark compares the library against.

- Per-query acquisitions: a Python loop over the candidates that computes the
  answer probabilities of one query and scores it (one call per pair, as the
  paper's original code did), either with plain numpy over the samples or, as
  APReL's acquisition functions do, with one user-model call per sample.
- A single-chain Metropolis-Hastings sampler with the settings of APReL's
  ``SamplingBasedBelief`` (100 samples kept, 200 burn-in, thinning 20, Gaussian
  step 0.05 projected to the unit sphere), restarted after every answer from
  the normalized mean of its previous samples, as APReL does.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IndexArray = NDArray[np.intp]
QueryScore = Callable[[FloatArray], float]
QueryProbabilities = Callable[[FloatArray, IndexArray, float], FloatArray]


def answer_probabilities(item_rewards: FloatArray, query: IndexArray, beta: float) -> FloatArray:
    """``(k, M)`` Boltzmann answer probabilities of one query under every sample, numpy over the samples."""
    logits = beta * item_rewards[:, query].T
    logits -= logits.max(axis=0)
    probabilities = np.exp(logits)
    return probabilities / probabilities.sum(axis=0)


def answer_probabilities_per_sample(item_rewards: FloatArray, query: IndexArray, beta: float) -> FloatArray:
    """The same, with one response-model call per sample (APReL's ``response_probabilities`` loop)."""
    columns = []
    for rewards in item_rewards:
        logits = beta * rewards[query]
        probabilities = np.exp(logits - logits.max())
        columns.append(probabilities / probabilities.sum())
    return np.array(columns).T


def per_query_scores(
    item_rewards: FloatArray,
    queries: IndexArray,
    beta: float,
    score: QueryScore,
    probabilities: QueryProbabilities = answer_probabilities,
) -> FloatArray:
    """``score(P_n)`` for each candidate, one Python call per query."""
    return np.array([score(probabilities(item_rewards, query, beta)) for query in queries])


def mutual_information_score(weights: FloatArray) -> QueryScore:
    """``H(mean_i P) - mean_i H(P_i)`` of one query's ``(k, M)`` probabilities."""

    def score(P: FloatArray) -> float:
        mean_answer = P @ weights
        marginal = -np.sum(mean_answer * np.log(mean_answer))
        with np.errstate(divide="ignore", invalid="ignore"):
            conditional = -np.nansum(P * np.log(P), axis=0) @ weights
        return float(marginal - conditional)

    return score


def expected_alignment_score(F: FloatArray, weights: FloatArray) -> QueryScore:
    """The paper's Eq. final_objective for one query: ``sum_a x_a^T F x_a / sum x_a``, ``x_a = v * P_a``."""

    def score(P: FloatArray) -> float:
        total = 0.0
        for answer in P:
            x = weights * answer
            mass = x.sum()
            if mass > 0:
                total += x @ F @ x / mass
        return total

    return score


def volume_removal_score(weights: FloatArray) -> QueryScore:
    """Sadigh et al.'s worst case ``min_a (1 - mean_i P_a)``."""

    def score(P: FloatArray) -> float:
        return float(np.min(1.0 - P @ weights))

    return score


def max_regret_scores(item_rewards: FloatArray, queries: IndexArray, log_density: FloatArray) -> FloatArray:
    """Wilde et al.'s max regret with a loop over sample pairs (all-pairs candidates over one pool)."""
    position = {tuple(sorted(query)): n for n, query in enumerate(queries.tolist())}
    favourites = np.argmax(item_rewards, axis=1)
    scores = np.full(len(queries), -np.inf)
    for a in range(item_rewards.shape[0]):
        for b in range(item_rewards.shape[0]):
            best_a, best_b = favourites[a], favourites[b]
            if best_a == best_b:
                continue
            regret = (
                item_rewards[a, best_a] - item_rewards[a, best_b] + item_rewards[b, best_b] - item_rewards[b, best_a]
            )
            n = position.get((min(best_a, best_b), max(best_a, best_b)))
            if n is not None and regret > 0:
                scores[n] = max(scores[n], log_density[a] + log_density[b] + np.log(regret))
    return scores


class MetropolisReference:
    """APReL-style single-chain Metropolis-Hastings on the unit sphere for pairwise answers.

    Args:
        differences: ``(K, d)`` feature differences ``phi(chosen) - phi(other)`` of the answers.
        beta: rationality coefficient.
        n_samples, burn_in, thin, step: APReL's defaults.
    """

    def __init__(
        self,
        differences: FloatArray,
        beta: float,
        *,
        n_samples: int = 100,
        burn_in: int = 200,
        thin: int = 20,
        step: float = 0.05,
    ) -> None:
        self.scaled = beta * differences
        self.n_samples, self.burn_in, self.thin, self.step = n_samples, burn_in, thin, step

    def log_likelihood(self, w: FloatArray) -> float:
        """``sum_k log sigmoid(beta (phi_chosen - phi_other) . w)``, stable."""
        z = self.scaled @ w
        return float(-np.sum(np.log1p(np.exp(-np.abs(z))) + np.maximum(-z, 0.0)))

    def sample(self, start: FloatArray, rng: np.random.Generator) -> tuple[FloatArray, float]:
        """``(samples (n_samples, d), acceptance rate)`` of one chain started at ``start``."""
        n_steps = self.burn_in + self.thin * self.n_samples - 1
        noise = self.step * rng.standard_normal((n_steps, start.shape[0]))
        log_uniforms = np.log(rng.random(n_steps))
        current = start / np.linalg.norm(start)
        current_ll = self.log_likelihood(current)
        chain = np.empty((n_steps + 1, start.shape[0]))
        chain[0] = current
        accepted = 0
        for t in range(n_steps):
            proposal = current + noise[t]
            proposal /= np.linalg.norm(proposal)
            proposal_ll = self.log_likelihood(proposal)
            if log_uniforms[t] < proposal_ll - current_ll:
                current, current_ll = proposal, proposal_ll
                accepted += 1
            chain[t + 1] = current
        return chain[self.burn_in :: self.thin], accepted / n_steps


def reference_posterior_samples(
    differences: FloatArray, beta: float, start: FloatArray, rng: np.random.Generator, *, n_steps: int, burn_in: int
) -> FloatArray:
    """A long run of many parallel random-walk chains on the sphere (the "exact" posterior moments).

    Each chain starts at a row of ``start (C, d)``; the step is adapted towards
    an acceptance of 0.3 during ``burn_in`` and then fixed. Returns the
    ``(C * n_steps, d)`` states after burn-in.
    """
    scaled = beta * differences

    def log_likelihood(w: FloatArray) -> FloatArray:
        z = w @ scaled.T
        return -np.sum(np.log1p(np.exp(-np.abs(z))) + np.maximum(-z, 0.0), axis=1)

    current = start / np.linalg.norm(start, axis=1, keepdims=True)
    current_ll = log_likelihood(current)
    step = 0.5 / np.sqrt(start.shape[1])
    kept = []
    for t in range(burn_in + n_steps):
        proposal = current + step * rng.standard_normal(current.shape)
        proposal /= np.linalg.norm(proposal, axis=1, keepdims=True)
        proposal_ll = log_likelihood(proposal)
        accept = np.log(rng.random(current.shape[0])) < proposal_ll - current_ll
        current = np.where(accept[:, None], proposal, current)
        current_ll = np.where(accept, proposal_ll, current_ll)
        if t < burn_in:
            step *= np.exp(accept.mean() - 0.3)
        else:
            kept.append(current)
    return np.concatenate(kept)
