"""The ask/tell loop: choose a query, hear the answer, update the posterior.

The answers follow a response model (:mod:`alignpref.response`: a choice of the best item by
default, or a weak comparison, or a ranking), and ``tell`` takes the answer in that model's
encoding. The source-domain pool (the items the person compares) and the target domain
(where the reward will be deployed, :class:`~alignpref.metrics.TargetDomain`)
are separate inputs: the paper's pi^f policies score source queries by the
alignment they buy on the target.
"""

from __future__ import annotations

import copy
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from alignpref import _identity, _state_file
from alignpref._validation import (
    RandomState,
    as_float_array,
    as_index_array,
    as_queries,
    check_random_state,
    positive_int,
    positive_scalar,
    restore_random_state,
)
from alignpref.acquisition import AcquisitionFunction, ExpectedAlignment, QueryContext, make_acquisition
from alignpref.acquisition.base import pick_best, scores_of
from alignpref.acquisition.batch import BatchStrategy, make_batch_strategy
from alignpref.errors import AlignprefError, InvalidInputError, StateError
from alignpref.metrics.base import AlignmentMetric
from alignpref.metrics.registry import MetricOptions, build_metric, check_metric_options, metric_spec
from alignpref.metrics.target import TargetDomain
from alignpref.posterior import DEFAULT_N_SAMPLES, Belief, Posterior, PreferenceLikelihood
from alignpref.posterior.registry import PosteriorInputs, make_posterior, posterior_spec
from alignpref.priors import Prior
from alignpref.queries import all_queries, random_queries
from alignpref.response import Choice, FeedbackSpec, ResponseModel, response_model
from alignpref.rewards import RewardFamily

FloatArray = NDArray[np.float64]
IndexArray = NDArray[np.intp]

#: State format 2 names the learner it belongs to by its identity (:mod:`alignpref._identity`); format 1, by a hash
#: of the bytes of its items, which another machine cannot check (such states still load, unchecked).
_STATE_FORMAT = 2
_STATE_KEYS = {
    1: ("format", "fingerprint", "queries", "answers", "rng_state", "posterior"),
    2: ("format", "identity", "queries", "answers", "rng_state", "posterior"),
}
#: The constructor's arguments, in order: the settings :meth:`Learner._validate_params` checks.
_SETTING_NAMES = (
    "reward",
    "items",
    "prior",
    "beta",
    "feedback",
    "acquisition",
    "target",
    "metric_options",
    "candidates",
    "n_candidates",
    "posterior",
    "n_samples",
    "ess_threshold",
    "n_moves",
    "random_state",
)


@dataclass(frozen=True)
class _Checked:
    """The learner's settings checked, and the objects they describe (see :meth:`Learner._validate_params`).

    ``settings`` are the setting values they were built from, compared by identity; ``posterior`` holds the
    posterior's settings (``reset`` draws a copy); ``metrics`` are the metrics built so far, by name.
    ``candidates`` is ``None`` when ``n_candidates`` draws pairs of the pool (never enumerated).
    """

    settings: tuple[Any, ...]
    beta: float
    feedback: ResponseModel
    items: Any
    candidates: IndexArray | None
    metric_options: dict[str, dict[str, Any]]
    acquisition: AcquisitionFunction
    prior: Prior
    posterior: Posterior
    metrics: dict[str, AlignmentMetric]


#: Entries a state may have besides its format's (``feedback`` and ``pending`` came after state format 1).
_OPTIONAL_KEYS = ("feedback", "pending")


class Learner:
    """Active preference-based reward learner with an ask/tell interface.

    The constructor stores its arguments unchanged (scikit-learn's convention) and checks them at
    once with :meth:`_validate_params`, so that a misspelled policy or a prior of the wrong dimension
    is an error where the learner is built, not at the first :meth:`ask`. What the checks build (the
    response model, the candidates, the acquisition and its metric, the posterior's settings) is
    kept and reused by :meth:`reset` while the settings stay the same objects; a setting reassigned
    after construction is checked, and its objects built, again at the next :meth:`reset`.
    :meth:`reset` then draws the posterior and forgets the data; the first :meth:`ask` or
    :meth:`tell` calls it.

    Args:
        reward: reward family ``R_w``.
        items: source-domain pool (first axis = item) in the reward family's format.
        prior: prior over the parameters; the ensemble posterior's default is
            :meth:`~alignpref.posterior.EnsemblePosterior.default_prior` (the others need one).
        beta: rationality coefficient of the response model.
        feedback: the response model of the answers: a :class:`~alignpref.response.ResponseModel`
            (:class:`~alignpref.response.Choice`, :class:`~alignpref.response.WeakComparison`,
            :class:`~alignpref.response.Ranking`), its name or its ``config()``; default ``"choice"``.
            The posterior, the acquisition, f^LL and :meth:`tell` use it.
        acquisition: a policy name or alias (see :data:`alignpref.acquisition.POLICIES`)
            or an :class:`~alignpref.acquisition.AcquisitionFunction`.
        target: target domain, needed by the pi^f policies and by :meth:`evaluate`.
        metric_options: options of the metrics built on ``target`` (by a pi^f policy and by
            :meth:`evaluate`), per metric: ``{"rho": {"beta": 2.0}, "epic": {"discount": 0.9}}``
            (see :data:`alignpref.metrics.METRICS`); default each metric's defaults.
        candidates: ``(N, k)`` candidate queries over ``items``; default all pairs (a ranking of more
            items needs candidates of that many).
        n_candidates: score only this many candidates per :meth:`ask`, drawn afresh each time from the
            learner's random stream (as APReL does): rows of ``candidates``, or without them random
            distinct pairs of the pool, which are then never enumerated (pools of 10,000 items or more
            have tens of millions of pairs). Default: every candidate at every ask.
        posterior: the posterior over the parameters: a name of
            :data:`alignpref.posterior.registry.POSTERIORS` (``"smc"``, the default: any reward family
            and prior; ``"laplace"``: the Gaussian approximation for a
            :class:`~alignpref.rewards.LinearReward` under a :class:`~alignpref.priors.GaussianPrior`,
            for hundreds of features; ``"ensemble"``: a deep ensemble of an
            :class:`~alignpref.rewards.MLPReward`, ``docs/ensembles.md``), or a
            :class:`~alignpref.posterior.Posterior`, which :meth:`reset` copies and uses with its own
            settings (its prior of the learner's dimension; without a ``random_state`` of its own it
            gets the learner's posterior stream).
        n_samples: posterior samples ``M`` (particles of SMC, draws of the Laplace posterior, the
            ensemble's members: 10 is usual there; default
            :data:`~alignpref.posterior.base.DEFAULT_N_SAMPLES`, 500).
        ess_threshold: SMC: resample below this fraction of ``M`` effective samples.
        n_moves: SMC: Metropolis steps per rejuvenation.
        random_state: seed or generator; a seed makes the whole run reproducible.

    Attributes:
        posterior_: the posterior in use (:class:`~alignpref.posterior.SMCPosterior` by default).
        prior_: the prior in use (``prior``, or the posterior's default).
        feedback_: the response model in use.
        queries_: ``(K, k)`` queries answered so far (item indices).
        answers_: the answers told, as one array
            (:meth:`~alignpref.response.ResponseModel.answer_array`): ``(K,)`` chosen items for choices,
            ``(K,)`` preferred items or ``ABOUT_EQUAL`` for weak comparisons, ``(K, k)`` rankings.
        answer_indices_: ``(K,)`` index of each answer under the response model.
        likelihood_: the :class:`~alignpref.posterior.PreferenceLikelihood` of the answers told, extended
            by one answer per :meth:`tell`.
        candidates_: ``(N, k)`` candidate queries, or ``None`` when ``n_candidates`` draws pairs of the pool.
        candidate_sample_: ``(n, k)`` the candidates the last :meth:`ask` chose among (with ``n_candidates``).
        acquisition_: the acquisition function in use.
    """

    def __init__(
        self,
        reward: RewardFamily,
        items: Any,
        *,
        prior: Prior | None = None,
        beta: float,
        feedback: FeedbackSpec = "choice",
        acquisition: str | AcquisitionFunction = "mutual_information",
        target: TargetDomain | None = None,
        metric_options: MetricOptions | None = None,
        candidates: Any = None,
        n_candidates: int | None = None,
        posterior: str | Posterior = "smc",
        n_samples: int = DEFAULT_N_SAMPLES,
        ess_threshold: float = 0.5,
        n_moves: int = 30,
        random_state: RandomState = None,
    ) -> None:
        self.reward = reward
        self.items = items
        self.prior = prior
        self.beta = beta
        self.feedback = feedback
        self.acquisition = acquisition
        self.target = target
        self.metric_options = metric_options
        self.candidates = candidates
        self.n_candidates = n_candidates
        self.posterior = posterior
        self.n_samples = n_samples
        self.ess_threshold = ess_threshold
        self.n_moves = n_moves
        self.random_state = random_state
        self._validate_params()

    # ------------------------------------------------------------- lifecycle
    def _settings(self) -> tuple[Any, ...]:
        return tuple(getattr(self, name) for name in _SETTING_NAMES)

    def _validate_params(self) -> _Checked:
        """Check every setting and build what they describe, once: kept while the settings stay the same objects."""
        settings = self._settings()
        kept: _Checked | None = self.__dict__.get("_checked")
        if kept is not None and all(now is then for now, then in zip(settings, kept.settings, strict=True)):
            return kept
        if not isinstance(self.reward, RewardFamily):
            raise InvalidInputError("reward", f"expected a RewardFamily, got {type(self.reward).__name__}")
        beta = positive_scalar(self.beta, "beta")
        feedback = response_model(self.feedback)
        items = self.reward.check_items(self.items, "items")
        prior = self._prior(items)
        expected_dimension = self.reward.parameter_dimension(items)
        if expected_dimension is not None and expected_dimension != prior.dimension:
            raise InvalidInputError(
                "prior",
                f"has dimension {prior.dimension}, but the reward on these items needs {expected_dimension}",
            )
        n_items = len(items)
        if self.n_candidates is not None:
            positive_int(self.n_candidates, "n_candidates")
        candidates: IndexArray | None
        if self.candidates is not None:
            candidates = as_queries(self.candidates, "candidates", n_items=n_items)
        elif self.n_candidates is not None:
            candidates = None  # pairs drawn per ask, never enumerated
            if n_items < 2:
                raise InvalidInputError("items", f"a query needs at least 2 items in the pool, got {n_items}")
        else:
            candidates = all_queries(n_items, 2)
        feedback.check_k(2 if candidates is None else candidates.shape[1], "candidates")
        metric_options = check_metric_options(self.metric_options)
        acquisition = self.acquisition
        if not isinstance(acquisition, AcquisitionFunction):
            if not isinstance(acquisition, str):
                raise InvalidInputError(
                    "acquisition", f"expected a policy name or an AcquisitionFunction, got {type(acquisition).__name__}"
                )
            try:
                acquisition = make_acquisition(
                    acquisition,
                    reward=self.reward,
                    target=self.target,
                    beta=beta,
                    metric_options=metric_options,
                    feedback=feedback,
                )
            except InvalidInputError as error:
                if error.argument != "policy":
                    raise
                raise InvalidInputError("acquisition", str(error).removeprefix("policy: ")) from None
        # The posterior's settings, checked by its constructor; reset() draws a copy of it.
        posterior = self._posterior(prior)
        posterior.check_model(self.reward, feedback)
        check_random_state(self.random_state)
        metrics: dict[str, AlignmentMetric] = {}
        if isinstance(self.acquisition, str) and isinstance(acquisition, ExpectedAlignment):
            # The pi^f policy's metric is the one evaluate() reports under that name: built once.
            metrics[acquisition.metric.name] = acquisition.metric
        self._checked = _Checked(
            settings, beta, feedback, items, candidates, metric_options, acquisition, prior, posterior, metrics
        )
        return self._checked

    def _prior(self, items: Any) -> Prior:
        """``prior``; without one a named posterior's default (the ensemble's) or an instance's own prior."""
        if self.prior is not None:
            if not isinstance(self.prior, Prior):
                raise InvalidInputError("prior", f"expected a Prior, got {type(self.prior).__name__}")
            return self.prior
        if isinstance(self.posterior, Posterior):
            own = getattr(self.posterior, "prior", None)
            if isinstance(own, Prior):
                return own
        elif isinstance(self.posterior, str):
            spec = posterior_spec(self.posterior)
            if spec.default_prior is not None:
                return spec.default_prior(self.reward, items)
        raise InvalidInputError("prior", f"the {self.posterior!r} posterior needs a prior; none was given")

    def _posterior(self, prior: Prior) -> Posterior:
        """The posterior of the settings, not yet initialized: a name's built from the learner's settings, or an
        instance (its prior of the learner's dimension)."""
        if isinstance(self.posterior, Posterior):
            own = getattr(self.posterior, "prior", None)
            if isinstance(own, Prior) and own.dimension != prior.dimension:
                raise InvalidInputError(
                    "posterior", f"has a prior of dimension {own.dimension}, the learner's prior {prior.dimension}"
                )
            return self.posterior
        if not isinstance(self.posterior, str):
            raise InvalidInputError(
                "posterior", f"expected a posterior's name or a Posterior, got {type(self.posterior).__name__}"
            )
        inputs = PosteriorInputs(prior, self.n_samples, self.ess_threshold, self.n_moves, reward=self.reward)
        return make_posterior(self.posterior, inputs)

    def reset(self) -> Learner:
        """Validate the settings, draw the posterior from the prior and forget every answer."""
        checked = self._validate_params()
        self.beta_, self.feedback_, self.items_ = checked.beta, checked.feedback, checked.items
        self.candidates_, self.acquisition_ = checked.candidates, checked.acquisition
        self.prior_ = checked.prior
        posterior_seed, learner_seed = _spawn_seeds(self.random_state)
        self.rng_ = np.random.default_rng(learner_seed)
        self.posterior_ = copy.copy(checked.posterior)
        if getattr(self.posterior_, "random_state", None) is None or not isinstance(self.posterior, Posterior):
            self.posterior_.random_state = np.random.default_rng(posterior_seed)
        self.posterior_.initialize()
        k = self._query_size()
        self.queries_ = np.empty((0, k), dtype=np.intp)
        self.answer_indices_ = np.empty(0, dtype=np.intp)
        self.answers_ = self.feedback_.answer_array(self.queries_, self.answer_indices_)
        self.likelihood_ = self._likelihood(self.queries_, self.answer_indices_)
        self._pending: IndexArray = np.empty((0, k), dtype=np.intp)
        return self

    def _ensure_started(self) -> None:
        if not hasattr(self, "posterior_"):
            self.reset()

    # -------------------------------------------------------------- ask/tell
    def _query_size(self) -> int:
        """``k``, the items of a candidate query."""
        return 2 if self.candidates_ is None else int(self.candidates_.shape[1])

    def _ask_candidates(self) -> IndexArray:
        """The candidates of an ask: all, or with ``n_candidates`` a fresh draw (kept as ``candidate_sample_``)."""
        if self.n_candidates is None:
            assert self.candidates_ is not None
            return self.candidates_
        if self.candidates_ is None:
            sample = random_queries(len(self.items_), self.n_candidates, 2, self.rng_)
        elif self.candidates_.shape[0] <= self.n_candidates:
            sample = self.candidates_
        else:
            rows = self.rng_.choice(self.candidates_.shape[0], size=self.n_candidates, replace=False)
            sample = self.candidates_[np.sort(rows)]
        self.candidate_sample_: IndexArray = sample
        return sample

    def _context(self, queries: IndexArray) -> tuple[QueryContext, IndexArray]:
        """The context that scores ``queries (N, k)``, and the pending queries in its item indices.

        With ``n_candidates`` only the items of ``queries`` and of the pending queries are rewarded (the
        context's item indices are then positions among those): every acquisition reads the items of its
        candidates only, and a drawn set of candidates covers a fraction of a large pool.
        """
        belief = self.posterior_.belief()
        items, local, pending = self.items_, queries, self._pending
        if self.n_candidates is not None:
            used, inverse = np.unique(np.concatenate([queries.ravel(), self._pending.ravel()]), return_inverse=True)
            items = self.items_[used]
            local = inverse[: queries.size].reshape(queries.shape)
            pending = inverse[queries.size :].reshape(self._pending.shape)
        features = self.reward.feature_vectors(self.items_)
        asked = None if features is None else features[np.concatenate([self.queries_.ravel(), self._pending.ravel()])]
        context = QueryContext(
            queries=local,
            item_rewards=self.reward.item_major(belief.samples, items).T,  # a view: item-major is what is gathered
            belief=belief,
            beta=self.beta_,
            rng=self.rng_,
            feedback=self.feedback_,
            item_features=None if features is None else self.reward.feature_vectors(items),
            asked_features=asked,
        )
        return context, pending

    def acquisition_scores(self, queries: Any = None) -> FloatArray:
        """Scores ``(N,)`` of ``queries (N, k)`` under the current belief (larger is better); default every candidate.

        A query's score does not depend on the other queries scored with it, but for roundings: of the
        rewards, and in mixed precision the float32 bounds of the scores that are not the best.
        """
        self._ensure_started()
        if queries is None:
            if self.candidates_ is None:
                raise InvalidInputError(
                    "queries", "this learner draws pairs of its pool per ask (n_candidates): pass the queries to score"
                )
            checked = self.candidates_
        else:
            checked = as_queries(queries, "queries", n_items=len(self.items_))
            self.feedback_.check_k(checked.shape[1], "queries")
        return scores_of(self.acquisition_, self._context(checked)[0])

    def ask(self, n: int | None = None, *, strategy: str | BatchStrategy = "greedy") -> IndexArray:
        """The next query ``(k,)``, or with ``n`` a batch of ``n`` distinct queries ``(n, k)`` chosen jointly.

        Asked queries stay pending until told, and asking again returns them: ``ask()`` the oldest
        pending query, ``ask(n)`` the ``n`` oldest, topped up with new queries that ``strategy``
        (:data:`alignpref.acquisition.batch.BATCH_STRATEGIES`) chooses given the pending ones.
        ``ask(1)[0]`` is the query ``ask()`` would return.
        """
        self._ensure_started()
        if n is None:
            if not len(self._pending):
                candidates = self._ask_candidates()
                choice = pick_best(scores_of(self.acquisition_, self._context(candidates)[0]), self.rng_)
                self._pending = candidates[choice][None, :].copy()
            query: IndexArray = self._pending[0].copy()
            return query
        count = positive_int(n, "n")
        selector = make_batch_strategy(strategy)  # checked even when the pending queries suffice
        if count > len(self._pending):
            candidates = self._ask_candidates()
            context, pending = self._context(candidates)
            rows = selector.select(self.acquisition_, context, count - len(self._pending), pending)
            self._pending = np.concatenate([self._pending, candidates[rows]])
        batch: IndexArray = self._pending[:count].copy()
        return batch

    @property
    def pending_(self) -> IndexArray:
        """``(P, k)`` queries asked and not yet told, oldest first."""
        self._ensure_started()
        return self._pending.copy()

    def tell(self, query: Any, answer: Any) -> Learner:
        """Record the person's ``answer`` to ``query`` and update the posterior.

        ``answer`` is in the response model's encoding (:mod:`alignpref.response.models`): the chosen
        item's index for choices; the preferred item's index or :data:`~alignpref.response.ABOUT_EQUAL`
        for weak comparisons; all of the query's items, best first, for rankings. Any valid query may
        be told, not only one that :meth:`ask` returned; its items must be in the order they were shown.
        The answers of a batch may come in any order: telling a pending query takes it off the pending
        ones (a pair told in the other order too), and the other pending queries stay pending.
        """
        checked = self._told_query(query)
        return self._absorb(checked, self.feedback_.answer_index(checked, answer, "answer"))

    def tell_index(self, query: Any, index: Any) -> Learner:
        """:meth:`tell` with the answer given by its index under the response model
        (:meth:`~alignpref.response.ResponseModel.answer_index`: for choices, the chosen item's position in
        ``query``), as a simulated person draws it."""
        checked = self._told_query(query)
        n_answers = self.feedback_.n_answers(checked.shape[0])
        position = positive_int(index, "index", minimum=0)
        if position >= n_answers:
            raise InvalidInputError("index", f"must lie in [0, {n_answers}) for a query of {checked.shape[0]} items")
        return self._absorb(checked, position)

    def _told_query(self, query: Any) -> IndexArray:
        """``query`` as ``(k,)`` item indices of a query this learner can be told, or an error naming it."""
        self._ensure_started()
        checked = as_queries(
            np.asarray(query)[None, :] if np.ndim(query) == 1 else query, "query", n_items=len(self.items_)
        )
        if checked.shape[0] != 1:
            raise InvalidInputError("query", f"expected one query of k items, got shape {np.shape(query)}")
        if checked.shape[1] != self.queries_.shape[1]:
            raise InvalidInputError(
                "query", f"expected {self.queries_.shape[1]} items like the candidates, got {checked.shape[1]}"
            )
        told: IndexArray = checked[0]
        return told

    def _absorb(self, query: IndexArray, index: int) -> Learner:
        """Add the answer of index ``index`` to ``query (k,)`` to the data and update the posterior with it."""
        indices = np.array([index], dtype=np.intp)
        self.queries_ = np.concatenate([self.queries_, query[None, :]])
        self.answer_indices_ = np.concatenate([self.answer_indices_, indices])
        self.answers_ = np.concatenate([self.answers_, self.feedback_.answer_array(query[None, :], indices)])
        matches = np.flatnonzero((np.sort(self._pending, axis=1) == np.sort(query)).all(axis=1))
        if matches.shape[0]:
            self._pending = np.delete(self._pending, matches[0], axis=0)
        self.likelihood_ = self.likelihood_.appended(query, index)
        self.posterior_.update(self.likelihood_)
        return self

    def tell_many(self, queries: Any, answers: Iterable[Any]) -> Learner:
        """:meth:`tell` each ``(queries[i], answers[i])`` in order (one posterior update each)."""
        for query, answer in zip(np.asarray(queries), list(answers), strict=True):
            self.tell(query, answer if not isinstance(answer, np.integer) else int(answer))
        return self

    def _likelihood(self, queries: IndexArray, indices: IndexArray) -> PreferenceLikelihood:
        return PreferenceLikelihood(self.reward, self.items_, queries, indices, self.beta_, feedback=self.feedback_)

    # ------------------------------------------------------------ inspection
    def belief(self) -> Belief:
        """The current posterior samples and weights."""
        self._ensure_started()
        return self.posterior_.belief()

    def metric(self, name: str | AlignmentMetric) -> AlignmentMetric:
        """The alignment metric ``name`` on the target domain, with its ``metric_options`` (built once)."""
        self._ensure_started()
        if isinstance(name, AlignmentMetric):
            return name
        canonical = metric_spec(name).name
        built = self._checked.metrics
        if canonical not in built:
            options = self._checked.metric_options.get(canonical)
            built[canonical] = build_metric(
                canonical, self.reward, self.target, self.beta_, options, feedback=self.feedback_
            )
        return built[canonical]

    def evaluate(
        self, true_params: Any, metrics: Iterable[str | AlignmentMetric] = ("loglikelihood", "rho")
    ) -> dict[str, float]:
        """Each metric of the posterior against the true parameters, by the metric's canonical name.

        An alignment metric gives its posterior expectation ``E_w f(R_w, R_true)``; a belief summary
        (``mean_distance``) its value; a data metric (``data_loglikelihood``, ``data_agreement``) its value
        against the target's answers (``TargetDomain.answers``), for which ``true_params`` may be ``None``
        (see :data:`alignpref.metrics.METRICS`).
        """
        belief = self.belief()
        specs = [None if isinstance(name, AlignmentMetric) else metric_spec(name) for name in metrics]
        truth = None
        if true_params is not None or any(spec is None or spec.needs_truth for spec in specs):
            truth = as_float_array(true_params, "true_params", ndim=1)
            dimension = self._checked.prior.dimension
            if truth.shape[0] != dimension:
                raise InvalidInputError("true_params", f"expected {dimension} parameters, got {truth.shape[0]}")
        results = {}
        for name, spec in zip(metrics, specs, strict=True):
            if spec is not None and spec.data is not None:
                results[spec.name] = spec.data(belief, self.reward, self.target, self.beta_, self.feedback_)
            elif spec is not None and spec.summary is not None:
                results[spec.name] = spec.summary(belief, cast(FloatArray, truth))
            else:
                metric = self.metric(name)
                results[metric.name] = metric.expected(belief.samples, belief.weights, cast(FloatArray, truth))
        return results

    # ----------------------------------------------------------- persistence
    def state_dict(self) -> dict[str, Any]:
        """Data, posterior and random state: enough for an identically configured learner to continue.

        ``identity`` is what the learner was made from (:meth:`fingerprint`'s source): its settings, the
        shape of its items and its candidates exactly, beta and a checksum of the items to a tolerance.
        ``answers`` are :attr:`answers_` (for choices, the chosen items, as state format 1 always had them)
        and ``feedback`` is the response model's ``config()`` (states written before it existed are choices).
        """
        self._ensure_started()
        return {
            "format": _STATE_FORMAT,
            "identity": self._identity(),
            "feedback": self.feedback_.config(),
            "queries": self.queries_.copy(),
            "answers": self.answers_.copy(),
            "pending": _pending_state(self._pending),
            "rng_state": self.rng_.bit_generator.state,
            "posterior": self.posterior_.state_dict(),
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> Learner:
        """Continue from a :meth:`state_dict` taken from a learner with the same settings and data.

        The saved identity must match this learner's: its settings and candidates exactly, its beta and
        items to a relative 1e-9, so that a state moves between machines whose last bits differ. A state
        of format 1 (before identities) cannot be checked so on another machine and loads unchecked, but
        for the shapes of its queries and particles. If the state is refused, the learner is left exactly
        as it was (its answers are kept).
        """
        if not isinstance(state, Mapping):
            raise InvalidInputError("state", f"expected the mapping of Learner.state_dict, got {type(state).__name__}")
        version = state.get("format")
        if not isinstance(version, int) or isinstance(version, bool) or version not in _STATE_KEYS:
            raise StateError(f"unsupported learner state format {version!r:.80}")
        missing = [key for key in _STATE_KEYS[version] if key not in state]
        if missing:
            raise StateError(f"the saved learner state lacks {', '.join(missing)}")
        unknown = sorted(str(key)[:40] for key in set(state) - {*_STATE_KEYS[version], *_OPTIONAL_KEYS})
        if unknown:
            raise StateError(f"the saved learner state has unknown entries {unknown}")
        previous = dict(self.__dict__)
        try:
            self.reset()
            with np.errstate(all="ignore"):  # a tampered value may overflow on its way to being refused
                self._load(state, version)
        except BaseException as error:
            # reset() replaced the fitted attributes by new objects: putting the old ones back restores the learner.
            self.__dict__.clear()
            self.__dict__.update(previous)
            if isinstance(error, (KeyError, TypeError, ValueError, IndexError, AttributeError, OverflowError)) and (
                not isinstance(error, AlignprefError)
            ):  # a check missed below: still the library's error, never a raw one
                raise StateError(f"the saved learner state is malformed ({type(error).__name__}: {error})") from error
            raise
        return self

    def _load(self, state: Mapping[str, Any], version: int) -> None:
        """Check every entry of ``state`` against this (just reset) learner and take it."""
        saved = state.get("feedback", Choice().config())
        if saved != self.feedback_.config():
            raise StateError(
                f"the saved state holds answers of the response model {saved!r:.200}, this learner's is "
                f"{self.feedback_.config()}"
            )
        if version != 1:
            found = _identity.differences(state["identity"], self._identity())
            if found:
                raise StateError(
                    f"the saved state belongs to a learner with other settings or data: {'; '.join(found)}"
                )
        n_items = len(self.items_)
        self.queries_ = as_queries(state["queries"], "state['queries']", n_items=n_items, allow_empty=True)
        if self.queries_.shape[1] != self._query_size():
            raise StateError(
                f"the saved queries have {self.queries_.shape[1]} items, this learner's {self._query_size()}"
            )
        self.answer_indices_ = self.feedback_.answer_indices(self.queries_, state["answers"], "state['answers']")
        self.answers_ = self.feedback_.answer_array(self.queries_, self.answer_indices_)
        self._pending = _pending_from_state(state.get("pending"), self._query_size(), n_items)
        restore_random_state(self.rng_, state["rng_state"], "the saved rng_state")
        self.likelihood_ = self._likelihood(self.queries_, self.answer_indices_)
        self.posterior_.load_state_dict(state["posterior"], self.likelihood_ if len(self.answers_) else None)

    def to_bytes(self) -> bytes:
        """:meth:`state_dict` as the bytes of an ``.npz`` archive (no pickle; :mod:`alignpref._state_file`)."""
        return _state_file.write(self.state_dict())

    def from_bytes(self, data: bytes) -> Learner:
        """Continue from :meth:`to_bytes` of a learner with the same settings and data.

        Nothing in ``data`` is trusted: its archive members are checked by name and size before they are
        read, then every entry by :meth:`load_state_dict`.

        Raises:
            InvalidInputError: ``data`` is not a state written by :meth:`to_bytes`.
            StateError: the state belongs to a learner with other settings or data, or is inconsistent.
        """
        return self.load_state_dict(_state_file.read(data, "data", self._state_sizes()))

    def save(self, path: str | Path) -> Path:
        """Write the learner's state to ``path`` (an ``.npz`` archive; no pickle)."""
        target = Path(path)
        target.write_bytes(self.to_bytes())
        return target

    def restore(self, path: str | Path) -> Learner:
        """Continue from a state written by :meth:`save` (checked as by :meth:`from_bytes`)."""
        return self.load_state_dict(
            _state_file.read(Path(path).read_bytes(), f"path {str(path)!r}", self._state_sizes())
        )

    def _state_sizes(self) -> _state_file.Sizes:
        """What a state file of this learner can hold: its posterior's arrays are those of a fresh copy of it,
        each at most the larger of that size and ``M p`` elements."""
        checked = self._validate_params()
        fresh = copy.copy(checked.posterior)
        fresh.random_state = np.random.default_rng(0)
        largest = int(getattr(fresh, "n_samples", self.n_samples)) * checked.prior.dimension
        arrays = {
            name: max(int(value.size), largest)
            for name, value in fresh.initialize().state_dict().items()
            if isinstance(value, np.ndarray)
        }
        arrays.update(checked.posterior.state_array_sizes(_state_file.MAX_ANSWERS))  # arrays that grow with answers
        k = 2 if checked.candidates is None else int(checked.candidates.shape[1])
        return _state_file.Sizes(k, arrays)

    def fingerprint(self, context: Mapping[str, Any] | None = None) -> str:
        """A short string (56 characters) naming what the learner was made from, for :meth:`fingerprint_differences`.

        It holds the learner's settings and candidates as hashes and its beta and an items checksum as
        numbers, so it is not the same string on every machine: compare fingerprints with
        :meth:`fingerprint_differences`, never as strings. Labeling sessions store it. ``context``: what the
        learner is used with beyond its own settings (plain JSON values, exact), hashed with them: a labeling
        session's warm start.
        """
        self._ensure_started()
        return _identity.fingerprint(self._identity(context))

    def fingerprint_differences(self, fingerprint: str, context: Mapping[str, Any] | None = None) -> list[str]:
        """What differs between the learner that made ``fingerprint`` (:meth:`fingerprint` with ``context``) and this.

        Settings and candidates must be the same, beta and the items the same to a relative 1e-9 (the last
        bits of computed floats differ between machines). A fingerprint of 64 hex digits, from before
        fingerprints had this form, hashed the items' bytes and cannot be checked on another machine: it passes.

        Returns:
            One phrase per difference; empty when the two learners were made from the same settings and data.

        Raises:
            StateError: ``fingerprint`` is no fingerprint.
        """
        self._ensure_started()
        if not isinstance(fingerprint, str):
            raise StateError(f"expected a learner fingerprint (a string), got {type(fingerprint).__name__}")
        return _identity.fingerprint_differences(fingerprint, self._identity(context))

    def _identity(self, context: Mapping[str, Any] | None = None) -> dict[str, dict[str, Any]]:
        settings: dict[str, Any] = {
            "n_samples": self.n_samples,
            "prior_dimension": self._checked.prior.dimension,
            "acquisition": self.acquisition_.name,
            "feedback": self.feedback_.config(),
        }
        # Settings at their defaults add nothing, so that the identities of before they existed stay valid.
        posterior = _posterior_name(self.posterior)
        if posterior != "smc":
            settings["posterior"] = [posterior, int(getattr(self.posterior_, "n_samples", self.n_samples))]
            # A posterior's own settings (the ensemble's network, prior scale and training), where it has any.
            own = self.posterior_.identity_settings()
            if own:
                settings["posterior"].append(own)
        if self.n_candidates is not None:
            settings["n_candidates"] = int(self.n_candidates)
        if context:
            settings["context"] = dict(context)
        candidates = np.empty((0, 2), dtype=np.intp) if self.candidates_ is None else self.candidates_
        return _identity.identity(self.items_, candidates, self.beta_, settings)


def _posterior_name(posterior: str | Posterior) -> str:
    """A posterior setting in the identity: its registry name, or the class of an instance."""
    if isinstance(posterior, Posterior):
        return f"{type(posterior).__module__}.{type(posterior).__qualname__}"
    return posterior_spec(posterior).name


def _pending_state(pending: IndexArray) -> IndexArray | None:
    """The state's ``pending``: ``None``, one query ``(k,)`` (the format before batches), or ``(P, k)`` queries."""
    if not len(pending):
        return None
    return pending[0].copy() if len(pending) == 1 else pending.copy()


def _pending_from_state(pending: Any, n_columns: int, n_items: int) -> IndexArray:
    """``(P, k)`` pending queries from a state's ``pending`` (see :func:`_pending_state`)."""
    if pending is None:
        return np.empty((0, n_columns), dtype=np.intp)
    one_query = np.ndim(pending) == 1
    checked = as_index_array(pending, "state['pending']", n_items=n_items, ndim=1 if one_query else 2)
    if checked.shape[-1] != n_columns:
        raise InvalidInputError("state['pending']", f"expected queries of {n_columns} items, got shape {checked.shape}")
    return checked[None, :] if one_query else checked


def _spawn_seeds(random_state: RandomState) -> list[np.random.SeedSequence] | list[np.random.Generator]:
    """Independent streams for the posterior and for the learner's own draws."""
    checked = check_random_state(random_state)
    if isinstance(checked, np.random.Generator | np.random.SeedSequence):
        return checked.spawn(2)
    return np.random.SeedSequence(checked).spawn(2)
