"""The response model of a domain's answers, from its settings ``feedback``, ``delta`` and ``k``.

Every built-in domain has the three settings (``alignpref run DOMAIN --set feedback=weak --set delta=0.5``):

- ``feedback``: ``"choice"`` (the best of ``k``, the paper's and the default), ``"weak"`` (a pair, or
  "about equal", :class:`~alignpref.response.WeakComparison`) or ``"ranking"`` (all ``k`` items,
  Plackett-Luce, :class:`~alignpref.response.Ranking`);
- ``delta``: the weak comparisons' indifference threshold (default 1; only with ``feedback = "weak"``);
- ``k``: items per query (default 2; weak comparisons take pairs only, rankings at most 4).

The candidate queries and the target query set of ``f^LL`` are queries of ``k`` items. For ``k = 2``
they are the domains' own pairs, drawn exactly as before these settings existed. For ``k > 2`` all
``k``-subsets of a pool of 100 would be 161,700 (``k = 3``) or 3.9 million (``k = 4``) candidates, so a
domain draws as many distinct random ``k``-subsets as it has pairs (:func:`k_item_queries`, from a
random stream of its own): the number of questions to choose from does not grow with ``k``. beta is
calibrated per model (:func:`alignpref.calibrate_beta`, ``feedback=``): to the domain's agreement of
the strict answer the true reward prefers for weak comparisons, of the best item ranked first for
rankings (the choices' beta on the same queries).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alignpref.errors import InvalidInputError
from alignpref.queries import candidate_queries
from alignpref.response import Choice, Ranking, ResponseModel, WeakComparison

IndexArray = NDArray[np.intp]

#: The values of the ``feedback`` setting.
FEEDBACK_TYPES = ("choice", "weak", "ranking")

#: The settings every domain adds for its response model, with the values that make the problems of before them.
FEEDBACK_DEFAULTS = {"feedback": "choice", "delta": 1.0, "k": 2}


def feedback_model(feedback: Any, delta: Any, k: Any) -> ResponseModel:
    """The response model the settings describe, each setting checked by name.

    Raises:
        InvalidInputError: an unknown ``feedback``, a negative or non-finite ``delta``, or a ``k`` the
            model does not answer (naming the setting).
    """
    if not isinstance(feedback, str) or feedback not in FEEDBACK_TYPES:
        raise InvalidInputError("feedback", f"must be one of {', '.join(FEEDBACK_TYPES)}, got {feedback!r}")
    if isinstance(k, bool) or not isinstance(k, int) or k < 2:
        raise InvalidInputError("k", f"must be an integer >= 2 (items per query), got {k!r}")
    if feedback == "weak":
        if k != 2:
            raise InvalidInputError("k", f"weak comparisons answer pairs (k = 2), got k = {k}")
        return WeakComparison(delta)
    if isinstance(delta, bool) or not isinstance(delta, int | float) or not math.isfinite(delta) or delta < 0:
        raise InvalidInputError("delta", f"must be a finite number >= 0, got {delta!r}")
    model: ResponseModel = Ranking() if feedback == "ranking" else Choice()
    model.check_k(k, "k")
    return model


def inactive_feedback_settings(feedback: str) -> frozenset[str]:
    """The feedback settings that do not change the problem: ``delta`` unless ``feedback = "weak"``."""
    return frozenset() if feedback == "weak" else frozenset({"delta"})


def k_item_queries(n_items: int, k: int, n_queries: int, rng: np.random.Generator) -> IndexArray:
    """``(n_queries, k)`` distinct random ``k``-subsets of ``range(n_items)`` (all, if there are no more than that)."""
    return candidate_queries(n_items, k, max_queries=min(n_queries, math.comb(n_items, k)), random_state=rng)
