"""Mixed precision: float32 passes with rigorous error bounds, and float64 rescoring of the contenders.

A selection scores every candidate; only the best ones need their float64 score. The fast
passes here compute every score in float32 (twice the SIMD width and half the memory traffic of
float64, and twice the throughput of a float64 matrix product) together with a rigorous bound on
its distance to the float64 score; :func:`rescore_contenders` then scores again in float64 every
candidate whose float32 score is within its bound of the best. The best candidates' scores,
hence the argmax and its ties, are the float64 ones, and every other score is within its bound.

Notation: ``u = 2^-24`` is float32's unit roundoff, ``eps = 2^-52`` float64's machine epsilon,
and ``gamma_n = n u / (1 - n u)`` bounds the relative error of ``n`` float32 roundings in a
product or in a sum of terms of one sign, in any order, with or without fused multiply-adds
(Higham, *Accuracy and Stability of Numerical Algorithms*, ch. 3). numpy's float32 ``exp``,
``log`` and ``tanh`` are taken to be accurate to :data:`FLOAT32_FUNCTION_ULPS` = 8 units in
the last place, a relative error of ``e_f = 16 u`` (their documented maxima are 2.52 to 4 ulps;
``tests/acquisition/test_precision.py`` checks the ones in use). Every bound below is the sum of
first-order terms, each a rigorous upper bound when the ``gamma``'s are below ``2^-10``
(:func:`float32_gamma` refuses larger ones), then doubled, which covers the neglected products of
two small errors many times over.

**Float32 margins** (:class:`Float32Rewards`). The answer probabilities of a pairwise query
under sample ``i`` follow from the margin ``m_i = beta (R_i(q_0) - R_i(q_1))``. Each sample's
rewards are centered (``c_i`` the mid-range over the pool), scaled by ``s beta`` and rounded to
float32 once per selection: ``S = fl32(s beta (R - c))`` with ``|beta (R - c)| <= L_i`` (``L_i =
beta max(h_i - c_i, c_i - l_i) (1 + 8 eps)`` from the pool's float64 maximum ``h_i`` and minimum
``l_i``: half the range, and the roundings of the centering and of the bound). A margin is a
difference of two rows, ``fl32(S[a] - S[b])``, off from ``s m_i`` by at most
``Delta_i = 4.0001 u s L_i`` (two roundings of at most ``u s L_i`` each, the difference's
rounding of at most ``2 u s L_i``, and ``4 eps s L_i`` from the float64 centering). Pools whose
``L_i`` exceed :data:`MAX_FLOAT32_REWARD` keep float64.

**pi^f's pairwise pass** (:class:`PairwiseForm32`). For a pair, ``x = v * P(a)`` for one answer
``a`` (the *unlikely* one: the answer of the lower posterior-mean reward) and its score is
``h(x) + h(v - x)`` with ``h(y) = y^T F y / sum(y)``: the other answer's term follows from ``x``
(``(v - x)^T F (v - x) = v^T F v - x . (F + F^T) v + x^T F x``), so one float32 product of
the block with ``G``'s symmetric part (in column panels: about half the multiply-adds) gives
``x^T G x``, ``sum x`` and ``x . (G + G^T) v`` at once (``G = F - shift``, ``shift`` the
mid-range of ``F``, ``spread = max |G|``; the score is that of ``G`` plus ``shift``).
The float32 score differs from the exact one by at most the sum of:

1. *Probabilities.* ``x~ = fl32(v32 / fl32(1 + fl32(exp(fl32(S[b] - S[a])))))`` with ``v32`` the
   weights rounded toward zero, so ``0 <= x~ <= v``. Against ``x = v sigmoid(m)``: the sigmoid is
   1/4-Lipschitz (``Delta_i / 4``), ``exp`` and the two roundings give a relative
   ``1.001 (e_f + 2u)`` (an overflow of ``exp`` gives 0 for a probability below ``3e-39``, an
   underflow gives ``v32`` for one above ``1 - 2^-126``), ``v32`` a relative ``2u``, and
   subnormal weights ``2^-149`` each: ``||x~ - x||_1 <= D = sum_i v_i Delta_i / 4 + 1.001 (e_f
   + 2u) + 2u + 3e-39 + M 2^-149`` (:meth:`Float32Rewards.probability_error`).
   Where every ``s L_i <= 40`` (:data:`MAX_EXPONENTIAL_REWARD`) the exponentials are taken once per
   item instead, ``E = fl32(exp(S))`` (normal numbers, ``e^-40`` to ``e^40``), and
   ``x~ = fl32(v32 fl32(E[a] / fl32(E[a] + E[b])))`` (no ``exp`` per pair: on a pool of few items
   and many pairs the ``exp`` pass was most of the elementwise work). The margin is the exact
   ``S[a] - S[b]`` (within ``Delta_i``); the two exps' relative errors move the ratio by a relative
   ``2 e_f / (1 - e_f)`` (``E[a] (1 + e_1) / (E[a] (1 + e_1) + E[b] (1 + e_2))`` against
   ``E[a] / (E[a] + E[b])``), the sum, the division and the product by ``v32`` by ``3u``: the
   evaluation term is ``1.001 (2 e_f + 3u) + 2u`` in place of ``1.001 (e_f + 2u) + 2u``; the ratio
   is at most 1 (the sum rounds to at least ``E[a]``), so ``0 <= x~ <= v`` still.
   *Lemma.* For ``y >= 0``, ``d h(y) / d y_j = ((F + F^T) y)_j / sum(y) - h(y) / sum(y)``, and
   both ``((F + F^T) y)_j / (2 sum y)`` and ``h(y) / sum(y)`` are weighted means of entries of
   ``F``, in ``[F_min, F_max]``: the derivative lies in an interval of width ``3 (F_max -
   F_min) = 6 spread``, so along the segment from ``x`` to ``x~`` (inside the box ``[0, v]``)
   ``|score(x~) - score(x)| <= 6 spread ||x~ - x||_1 <= 6 spread D``. For ``F <= 0`` (the
   factored form below) the interval is ``[-2 F_max, F_max]`` with ``F_max = max |F|``: ``3 F_max
   D``.
2. *Product and sums*, for ``x~`` exactly. The product sees ``G``'s symmetric part
   ``(G + G^T) / 2`` (the same quadratic form), formed in float64 with entries off by at most
   ``delta = (M + 4) eps (spread + |shift|)`` (also covering ``w``'s float64 sums);
   it moves the score by at most ``delta (s + 4 / (1 - s))``. With ``q = x~^T G x~``, ``s = sum x~``,
   ``c = x~ . w`` (``w = (G + G^T) v``, ``|w| <= 2 spread``) and ``T = v^T G v`` (float64, off by
   ``dT = 1.01 (M + 3) eps (spread + |shift|)``): in the column panels (:class:`PairwiseForm32`) each term
   ``x_i G_ij x_j`` of ``q`` meets the rounding of ``G_ij`` (its doubling is exact), two products,
   a sum of at most ``M`` terms and a row dot of at most ``M`` (then float64 sums), so rounding
   ``G`` and ``w`` and the sums give ``|q~ - q| <= gamma_{2M+2} spread s^2``, ``|s~ - s| <=
   gamma_M s`` and ``|c~ - c| <= gamma_{M+2} 2 spread s``. Then ``|q~/s~ - q/s| <= 1.01
   (gamma_{2M+2} + gamma_M) spread s~``
   and, with ``|(v - x~)^T G (v - x~)| <= spread (1 - s)^2``, the other answer's term moves by at
   most ``(dT + 3 gamma_{2M+2} spread s) / (1 - s~)``; the float64 arithmetic of the score adds
   ``16 eps (spread / (1 - s~) + |shift|)``. A mass ``s~ >= 1 - 2^-10`` gets an infinite bound
   (it is rescored).
3. *The float64 reference* (the pass every contender is rescored with) is itself within
   ``eps ((16 M + 64) (spread + |shift|) + 6 spread (sum_i v_i L_i + 16))`` of the exact score:
   float64 products, sums and margins, each ``2^29`` times more precise than the float32 ones.

Factored ``F = A B^T + B A^T`` with ``A <= 0 <= B`` (f^LL): the product is ``(n, M) @ (M, 2r +
2)`` and every sum adds terms of one sign (``F <= 0``, ``w <= 0``), so the errors are relative to
the computed terms themselves: ``|q~ - q| <= gamma_{2M+r+5} |q|``, ``|c~ - c| <= gamma_{M+2}
|c|``, and ``|h(v - x~)| = |T - c + q|`` moves by ``dT + gamma (|c| + |q|)`` plus ``gamma_M s
|T - c + q| / (1 - s)`` through its denominator; ``F_max <= 2 min(max ||A_i||_1 max ||B_j||_inf,
max ||A_i||_inf max ||B_j||_1)``.

**pi^MI's pass** (:class:`MutualInformationBound`): ``I = H(pbar) - sum_i v_i h(m_i)`` with
``pbar = 1/2 + sum_i v_i tanh(m_i / 2) / 2`` and the answer entropy of a sample ``h(m) =
log1p(t) + |m| t / (1 + t)``, ``t = exp(-|m|)``, both terms nonnegative; the float32 pass takes
the margins halved (``s = 1/2``). ``|h'(m)| = |m| sigmoid(m) sigmoid(-m) <= 0.2241`` and
``tanh`` is 1-Lipschitz, so the margins move ``sum v h`` by ``0.2241 sum_i v_i 2 Delta_i`` and
``pbar`` by ``sum_i v_i Delta_i / 2``; evaluating ``h`` costs ``1.64 e_f + 1.88 u`` (``log(1 + t)``
of a ``t`` off by ``e_f``: ``1.2 e_f``, and ``u`` for the rounding of ``1 + t``, taken because the
float32 ``log`` is vectorized and ``log1p`` is not; ``|m| t / (1 + t) <= 0.2785`` with four roundings) and
``tanh`` ``e_f / 2``; the float32 sums ``gamma_{M+2}`` relative (their terms have one sign, or
``|tanh| <= 1``). The binary entropy moves by at most ``dp max |logit|`` over ``[pbar~ - dp,
pbar~ + dp]``, and never by more than ``H(dp)`` (concave, ``H(0) = 0``: subadditive). The float64
reference is within ``eps ((16 M + 64) + sum_i v_i L_i)``.

**The general pass** (:meth:`QuadraticForm.score_bound`, any number ``A`` of answers per
query, probabilities given): ``x_a = fl32(v * P_a)`` (two roundings), ``s_a = sum x_a`` in
float64, and ``q_a = x_a^T G x_a`` moves by ``gamma_{2M+6} spread s_a^2`` (dense) or
``gamma_{2M+r+7} |q_a|`` (factored; all terms of one sign), so the score ``sum_a q_a / s_a`` by
``gamma spread sum_a s_a`` or ``gamma sum_a |q_a| / s_a``; the float64 reference is within
``(16 M + 64) eps`` times the same scale. Scoring chunk by chunk, :class:`RunningContenders`
rescores each chunk's contenders against the best lower bound seen so far.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from alignpref.acquisition.base import row_slices
from alignpref.errors import InvalidInputError

FloatArray = NDArray[np.float64]
Float32Array = NDArray[np.float32]
IndexArray = NDArray[np.intp]
#: How a selection computes its scores: ``"mixed"`` (float32 passes with rigorous bounds and float64
#: rescoring of the contenders, from :data:`MIXED_MIN_SAMPLES` samples on) or ``"float64"``.
Precision = Literal["mixed", "float64"]

#: Entries of one chunk of a float32 elementwise pass (256 KB of float32: a core's L2 cache holds its buffers).
FLOAT32_CHUNK_ENTRIES = 65_536

#: From this many samples on, ``precision="mixed"`` takes the float32 passes (below, the product is small).
#: 128 since issue 24: on a 2-core AMD EPYC the float32 passes of pi^rho and pi^MI took 0.3 to 0.6 of the
#: float64 ones' CPU time at M = 100 to 256 and 1,225 to 10,011 pairs (``docs/performance.md``).
MIXED_MIN_SAMPLES = 128
FLOAT32_ROUNDOFF = 2.0**-24
FLOAT64_EPS = float(np.finfo(np.float64).eps)
#: Assumed accuracy of numpy's float32 ``exp``, ``log`` and ``tanh``, in units in the last place.
FLOAT32_FUNCTION_ULPS = 8
#: Relative error of those functions: ``FLOAT32_FUNCTION_ULPS`` ulps of at most ``2^-23`` each.
FUNCTION_ERROR = FLOAT32_FUNCTION_ULPS * 2.0 * FLOAT32_ROUNDOFF
#: Largest ``beta |R - c|`` (half a sample's reward range, scaled) that the float32 margins take.
MAX_FLOAT32_REWARD = 2.0**20
#: Largest ``scale beta |R - c|`` for which :class:`Float32Rewards` keeps ``exp`` of its values: ``exp(+-40)`` and
#: the sum of two are normal float32 numbers, and so is a ratio of two (at least ``exp(-80)``).
MAX_EXPONENTIAL_REWARD = 40.0
#: Largest magnitude of ``F`` (or of its factors' entries) that the float32 products take.
MAX_FLOAT32_ALIGNMENT = 1e30
#: The largest ``gamma`` the first-order bounds accept (see the module doc).
MAX_GAMMA = 2.0**-10
#: ``max_m |m| sigmoid(m) sigmoid(-m)``, the largest slope of a sample's answer entropy in its margin.
ENTROPY_SLOPE = 0.2241
_SUBNORMAL = 2.0**-149


def check_precision(precision: Any) -> Precision:
    """``precision`` if it is ``"mixed"`` or ``"float64"``, else an error naming it."""
    if precision not in ("mixed", "float64"):
        raise InvalidInputError("precision", f"expected 'mixed' or 'float64', got {precision!r}")
    return precision  # type: ignore[no-any-return]


def float32_gamma(n_roundings: int) -> float:
    """Higham's ``gamma_n = n u / (1 - n u)`` for float32, ``u = 2^-24``.

    Raises:
        ValueError: ``gamma_n > 2^-10``, beyond the first-order bounds of this module (``n > 2^14``).
    """
    terms = n_roundings * FLOAT32_ROUNDOFF
    gamma = terms / (1.0 - terms)
    if gamma > MAX_GAMMA:
        raise ValueError(f"gamma_{n_roundings} = {gamma:.3g} exceeds the first-order limit {MAX_GAMMA:.3g}")
    return gamma


def float32_fits(n_samples: int, rank: int = 0) -> bool:
    """Whether the float32 bounds of this module hold for ``M`` samples (and a factored rank ``r``)."""
    return (2 * n_samples + rank + 8) * FLOAT32_ROUNDOFF <= MAX_GAMMA / (1.0 + MAX_GAMMA)


def _ratio(numerator: FloatArray, denominator: FloatArray) -> FloatArray:
    """``numerator / denominator`` with 0 where the denominator is 0."""
    return np.divide(numerator, denominator, out=np.zeros_like(numerator), where=denominator > 0)


def weights_toward_zero(weights: FloatArray) -> Float32Array:
    """``weights`` rounded to float32 toward zero, so that ``fl32(v32 p) <= v`` for every ``p`` in ``[0, 1]``."""
    rounded = weights.astype(np.float32)
    above = rounded.astype(np.float64) > weights
    rounded[above] = np.nextafter(rounded[above], np.float32(0.0))
    return rounded


# ----------------------------------------------------------------------------- margins
@dataclass(frozen=True)
class Float32Rewards:
    """Centered rewards scaled by ``scale * beta`` in float32: pairwise margins are differences of rows.

    Attributes:
        values: ``(n_items, M)`` ``fl32(scale beta (R - c))``, ``c (M,)`` each sample's mid-range over the pool.
        half_ranges: ``(M,)`` ``L_i >= max_items beta |R_i - c_i|``.
        item_means: ``(n_items,)`` posterior means of ``beta (R - c)``: the unlikely answer of a pair has the lower.
        scale: the factor ``s`` of the margins (1, or 1/2 for ``tanh(m / 2)``).
        exponentials: ``(n_items, M)`` ``fl32(exp(values))``, or ``None``: then :meth:`unlikely_answers` takes
            one ``exp`` per entry of a pair instead of one per entry of an item.
    """

    values: Float32Array
    half_ranges: FloatArray
    item_means: FloatArray
    scale: float
    exponentials: Float32Array | None = None

    @classmethod
    def of(
        cls,
        item_major_rewards: FloatArray,
        beta: float,
        weights: FloatArray,
        scale: float = 1.0,
        exponentials: bool = False,
    ) -> Float32Rewards | None:
        """The float32 rewards of ``(n_items, M)`` rewards, or ``None`` when their range is beyond float32 margins.

        ``exponentials``: also ``fl32(exp(values))`` for :meth:`unlikely_answers`, where every ``scale L_i`` is
        at most :data:`MAX_EXPONENTIAL_REWARD`.
        """
        n_items, n_samples = item_major_rewards.shape
        # Two passes over the rewards, in chunks that stay in a core's L2 cache: the ranges, then the rest.
        chunks = list(row_slices(slice(0, n_items), max(1, FLOAT32_CHUNK_ENTRIES // (2 * n_samples))))
        high, low = item_major_rewards[chunks[0]].max(axis=0), item_major_rewards[chunks[0]].min(axis=0)
        for rows in chunks[1:]:
            np.maximum(high, item_major_rewards[rows].max(axis=0), out=high)
            np.minimum(low, item_major_rewards[rows].min(axis=0), out=low)
        with np.errstate(over="ignore", invalid="ignore"):
            centre = 0.5 * (high + low)
            # |beta fl(R - c)| <= beta max(h - c, c - l) (1 + eps)^2, and that bound's own roundings: 8 eps.
            half_ranges = beta * np.maximum(high - centre, centre - low) * (1.0 + 8.0 * FLOAT64_EPS)
        if not np.isfinite(half_ranges).all() or half_ranges.max() > MAX_FLOAT32_REWARD:
            return None
        keep_powers = exponentials and scale * float(half_ranges.max()) <= MAX_EXPONENTIAL_REWARD
        values = np.empty((n_items, n_samples), dtype=np.float32)
        powers = np.empty_like(values) if keep_powers else None
        item_means = np.empty(n_items)
        buffer = np.empty((chunks[0].stop, n_samples))
        for rows in chunks:
            centered = np.subtract(item_major_rewards[rows], centre, out=buffer[: rows.stop - rows.start])
            centered *= beta
            np.matmul(centered, weights, out=item_means[rows])
            np.multiply(centered, scale, out=values[rows], casting="same_kind")
            if powers is not None:
                np.exp(values[rows], out=powers[rows])
        return cls(values, half_ranges, item_means, scale, powers)

    def margin_errors(self, weights: FloatArray) -> float:
        """``sum_i v_i Delta_i / s``: the weighted bound on ``|margin32 / s - beta (R(a) - R(b))|``."""
        return 4.0001 * FLOAT32_ROUNDOFF * float(weights @ self.half_ranges)

    def margins(self, first: IndexArray, second: IndexArray, out: Float32Array, scratch: Float32Array) -> Float32Array:
        """``fl32(values[first] - values[second])`` into ``out (n, M)``; ``scratch`` is a buffer of that shape."""
        np.take(self.values, first, axis=0, out=out, mode="clip")
        np.take(self.values, second, axis=0, out=scratch, mode="clip")
        return np.subtract(out, scratch, out=out)

    def probability_error(self, weights: FloatArray) -> float:
        """``D``: bound on ``||x~ - v sigmoid(m)||_1`` of the unlikely answers that :meth:`unlikely_answers` writes."""
        n_samples = weights.shape[0]
        if self.exponentials is None:
            evaluation = 1.001 * (FUNCTION_ERROR + 2.0 * FLOAT32_ROUNDOFF) + 2.0 * FLOAT32_ROUNDOFF
        else:  # two exps in a ratio, its sum, the division and the product by v32; v32 itself
            evaluation = 1.001 * (2.0 * FUNCTION_ERROR + 3.0 * FLOAT32_ROUNDOFF) + 2.0 * FLOAT32_ROUNDOFF
        return float(self.margin_errors(weights) / 4.0 + evaluation + 3e-39 + n_samples * _SUBNORMAL)

    def unlikely_answers(
        self,
        unlikely: IndexArray,
        likely: IndexArray,
        weights32: Float32Array,
        out: Float32Array,
        scratch: Float32Array,
    ) -> Float32Array:
        """``x = v * P(unlikely)`` into ``out (n, M)``.

        With :attr:`exponentials` ``E``: ``v32 E[unlikely] / (E[unlikely] + E[likely])`` (no ``exp`` per pair);
        else ``v32 / (1 + exp(S[likely] - S[unlikely]))``, one ``exp`` per entry.
        """
        powers = self.exponentials
        if powers is not None:
            np.take(powers, unlikely, axis=0, out=out, mode="clip")
            np.take(powers, likely, axis=0, out=scratch, mode="clip")
            scratch += out
            out /= scratch
            return np.multiply(out, weights32, out=out)
        self.margins(likely, unlikely, out, scratch)
        with np.errstate(over="ignore"):  # exp beyond the float32 range is inf: probability 0, as intended
            np.exp(out, out=out)
        out += np.float32(1.0)
        return np.divide(weights32, out, out=out)


# ----------------------------------------------------------------------------- pi^f, pairwise
#: Target width of the column panels of a dense pairwise form (:meth:`PairwiseForm32.dense`). 64 since issue 24
#: (160 before, one panel below M = 240): on the 2-core AMD EPYC the panels' products took 0.4 to 0.7 of one
#: panel's CPU time at M = 128 to 256 and the same at M = 500 and 1000 (``docs/performance.md``).
PANEL_WIDTH = 64


def panel_edges(n_samples: int, width: int) -> tuple[int, ...]:
    """Column edges ``(0, ..., M)`` of about ``M / width`` panels of equal width (at most 16 panels)."""
    count = int(min(16, max(1, round(n_samples / width))))
    return tuple(int(edge) for edge in np.linspace(0, n_samples, count + 1).round())


@dataclass(frozen=True)
class PairwiseForm32:
    """pi^f's pairwise float32 product: rows ``x`` of the unlikely answers to ``(x^T G x, sum x, x . w)``.

    A dense ``G`` enters only through its symmetric part ``(G + G^T) / 2``, cut into column panels
    at ``edges``: panel ``b`` holds rows ``[0, e_b)`` of columns ``[a_b, e_b)``, the rows above the
    diagonal block doubled, so ``x^T G x = sum_b x[:, a_b:e_b] . (x[:, :e_b] @ panel_b)`` costs
    about ``(1/2 + 1/(2K)) M^2`` multiply-adds per row instead of ``M^2`` (``K`` panels); the last
    panel also carries the columns ``[1 | w]``.

    Attributes:
        panels: the dense form's panels ``(e_b, e_b - a_b)`` (the last ``(M, M - a_K + 2)``), or
            ``([A | B | 1 | w],)`` ``(M, 2r + 2)`` (factored), float32.
        edges: ``(0, a_2, ..., M)``, the panels' column edges (``(0, M)`` for a factored form).
        rank: ``r`` of the factored form; 0 for a dense ``F``.
        shift: the constant ``G = F - shift`` takes out of a dense ``F`` (0 for a factored one).
        spread: ``max |G|`` (dense), or the bound on ``max |F|`` (factored).
        total: ``v^T G v`` in float64.
        total_error: bound on the float64 error of ``total``.
        weights32: the weights rounded toward zero.
    """

    panels: tuple[Float32Array, ...]
    edges: tuple[int, ...]
    rank: int
    shift: float
    spread: float
    total: float
    total_error: float
    weights32: Float32Array

    @classmethod
    def dense(cls, F: FloatArray, weights: FloatArray, panel_width: int | None = None) -> PairwiseForm32 | None:
        """The form of a dense ``F (M, M)`` in panels of about ``panel_width`` columns (default :data:`PANEL_WIDTH`).

        ``None`` when ``F`` or ``M`` is beyond float32's bounds.
        """
        n_samples = weights.shape[0]
        high, low = float(F.max()), float(F.min())
        if not float32_fits(n_samples) or max(high, -low) > MAX_FLOAT32_ALIGNMENT:
            return None
        shift, spread = 0.5 * (high + low), 0.5 * (high - low)
        # G v for the symmetric part G = (F + F^T) / 2 - shift, without forming G.
        along = 0.5 * (F @ weights + weights @ F) - shift * float(weights.sum())
        edges = panel_edges(n_samples, PANEL_WIDTH if panel_width is None else panel_width)
        panels = []
        for start, stop in itertools.pairwise(edges):
            last = stop == n_samples
            panel = np.empty((stop, stop - start + 2 * last), dtype=np.float32)
            block = F[:stop, start:stop] + F[start:stop, :stop].T  # 2 (G + shift), in cache-sized pieces
            block[:start] -= 2.0 * shift  # 2 G above the diagonal block
            block[start:] *= 0.5
            block[start:] -= shift  # G on it
            panel[:, : stop - start] = block
            if last:
                panel[:, -2] = 1.0
                panel[:, -1] = 2.0 * along
            panels.append(panel)
        total = float(weights @ along)
        total_error = 1.01 * (n_samples + 3) * FLOAT64_EPS * (spread + abs(shift))
        return cls(tuple(panels), edges, 0, shift, spread, total, total_error, weights_toward_zero(weights))

    @staticmethod
    def dense_fits(F: FloatArray) -> bool:
        """Whether :meth:`dense` takes ``F (M, M)``: ``M`` and the magnitude of ``F`` within float32's bounds."""
        return float32_fits(F.shape[0]) and max(float(F.max()), -float(F.min())) <= MAX_FLOAT32_ALIGNMENT

    @classmethod
    def factored(cls, A: FloatArray, B: FloatArray, weights: FloatArray) -> PairwiseForm32 | None:
        """The form of ``F = A B^T + B A^T`` (``A <= 0 <= B``, ``(M, r)`` each); ``None`` beyond float32."""
        n_samples, rank = A.shape
        largest = max(float(np.abs(A).max(initial=0.0)), float(B.max(initial=0.0)))
        if not float32_fits(n_samples, rank) or largest**2 * rank > MAX_FLOAT32_ALIGNMENT:
            return None
        along_a, along_b = weights @ A, weights @ B
        matrix = np.empty((n_samples, 2 * rank + 2), dtype=np.float32)
        matrix[:, :rank], matrix[:, rank : 2 * rank] = A, B
        matrix[:, 2 * rank] = 1.0
        matrix[:, 2 * rank + 1] = 2.0 * (A @ along_b + B @ along_a)
        total = 2.0 * float(along_a @ along_b)
        magnitude_a, magnitude_b = np.abs(A), B
        largest_entry = 2.0 * min(
            float(magnitude_a.sum(axis=1).max() * magnitude_b.max()),
            float(magnitude_a.max() * magnitude_b.sum(axis=1).max()),
        )
        total_error = 1.01 * (2 * n_samples + rank) * FLOAT64_EPS * abs(total)
        return cls(
            (matrix,), (0, n_samples), rank, 0.0, largest_entry, total, total_error, weights_toward_zero(weights)
        )

    #: Rows of :meth:`products`' results.
    n_results = 3

    @property
    def n_samples(self) -> int:
        return int(self.panels[-1].shape[0])

    @property
    def n_columns(self) -> int:
        """Columns of the buffer :meth:`products` takes: those of the widest panel."""
        return max(int(panel.shape[1]) for panel in self.panels)

    def products(self, x: Float32Array, out: Float32Array) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(q, s, c)`` ``(n,)`` each, in float64, of rows ``x (n, M)``; ``out (n, n_columns)`` a C-order buffer."""
        if self.rank:
            rank = self.rank
            product = np.matmul(x, self.panels[0], out=out)
            q = 2.0 * np.einsum("ij,ij->i", product[:, :rank], product[:, rank : 2 * rank]).astype(np.float64)
            return q, product[:, -2].astype(np.float64), product[:, -1].astype(np.float64)
        n_rows = x.shape[0]
        buffer = out.reshape(-1)
        q = np.zeros(n_rows)
        for start, stop, panel in zip(self.edges[:-1], self.edges[1:], self.panels, strict=True):
            product = np.matmul(x[:, :stop], panel, out=buffer[: n_rows * panel.shape[1]].reshape(n_rows, -1))
            q += np.einsum("ij,ij->i", product[:, : stop - start], x[:, start:stop])
        return q, product[:, -2].astype(np.float64), product[:, -1].astype(np.float64)

    def scores(self, q: FloatArray, s: FloatArray, c: FloatArray) -> FloatArray:
        """``q / s + (v^T G v - c + q) / (1 - s) + shift``, the pairwise scores (0 for a term of mass 0)."""
        scores = _ratio(q, s) + _ratio(self.total - c + q, 1.0 - s)
        scores += self.shift
        return scores

    def bound(
        self, q: FloatArray, s: FloatArray, c: FloatArray, probability_error: float, reference: float
    ) -> FloatArray:
        """Bounds ``(n,)`` on ``|scores - float64 scores|`` (see the module doc).

        Args:
            q, s, c: what :meth:`products` returned.
            probability_error: ``D``, the bound on ``||x~ - x||_1`` of the rows.
            reference: the half-range scale of the rewards ``sum_i v_i L_i``, for the float64 reference's margins.
        """
        if not self.rank:
            return self.dense_bound(s, probability_error, reference)
        n_samples, spread = self.n_samples, self.spread
        likely = 1.0 - s
        gamma_mass = float32_gamma(n_samples)
        gamma = float32_gamma(2 * n_samples + self.rank + 5)
        other = np.abs(self.total - c + q)
        error = 1.01 * (gamma + gamma_mass) * _ratio(np.abs(q), s)
        error += 1.01 * _ratio(self.total_error + gamma * (np.abs(c) + np.abs(q)), likely)
        error += 1.02 * gamma_mass * s * _ratio(other + gamma * (abs(self.total) + np.abs(c) + np.abs(q)), likely**2)
        perturbation = 3.0 * spread * probability_error
        arithmetic = 16.0 * FLOAT64_EPS * (_ratio(other, likely) + _ratio(np.abs(q), s))
        bound: FloatArray = 2.0 * (error + perturbation + arithmetic) + self._reference_error(reference)
        bound[s >= 1.0 - MAX_GAMMA] = np.inf
        return bound

    def dense_bound(self, s: FloatArray, probability_error: float, reference: float) -> FloatArray:
        """:meth:`bound` of a dense form, which depends on the masses ``s (n,)`` only (no product needed)."""
        return dense_pairwise_bound(self.n_samples, self.shift, self.spread, s, probability_error, reference)

    def _reference_error(self, reference: float) -> float:
        return _reference_error(self.n_samples, self.shift, self.spread, reference)

    def identity_error(self, deviation: FloatArray) -> FloatArray:
        """Bound on moving the other answer from ``v * P(other)`` to ``v - x``; ``deviation = sum v |P_0 + P_1 - 1|``.

        One answer's term moves by at most 3 spread (dense) or 2 ``F_max`` (factored) times
        ``deviation`` (the lemma of the module doc), and the dense ``shift`` by ``|shift| deviation``.
        """
        if not self.rank:
            return dense_pairwise_identity_error(self.shift, self.spread, deviation)
        return 2.0 * (2.0 * self.spread) * deviation


# ----------------------------------------------------------------------------- pi^MI
@dataclass(frozen=True)
class MutualInformationBound:
    """The bound of pi^MI's float32 pass (see the module doc), from its per-call constants.

    Attributes:
        n_samples: ``M``.
        margin_error: ``sum_i v_i Delta_i / s`` of the halved float32 margins (:meth:`Float32Rewards.margin_errors`).
        reference: ``sum_i v_i L_i``.
    """

    n_samples: int
    margin_error: float
    reference: float

    @property
    def mean_error(self) -> float:
        """``dp``: bound on ``|pbar~ - pbar|`` (``tanh`` of the halved margins, its accuracy, the float32 sum)."""
        gamma = float32_gamma(self.n_samples + 2)
        return (
            0.5 * (gamma + 2.0 * FLOAT32_ROUNDOFF + FUNCTION_ERROR + 0.5 * self.margin_error)
            + self.n_samples * _SUBNORMAL
        )

    def __call__(self, mean_answer: FloatArray, conditional_entropy: FloatArray) -> FloatArray:
        """Bounds ``(n,)`` on ``|I~ - I|`` from the float32 pass's ``pbar~`` and ``sum v h~``."""
        gamma = float32_gamma(self.n_samples + 2)
        spread = self.mean_error
        evaluation = ENTROPY_SLOPE * self.margin_error + 1.64 * FUNCTION_ERROR + 1.88 * FLOAT32_ROUNDOFF + 1e-31
        conditional = evaluation + 1.01 * gamma * conditional_entropy
        marginal = np.full_like(mean_answer, _binary_entropy(min(spread, 0.5)))
        low, high = mean_answer - spread, mean_answer + spread
        inside = (low > 0.0) & (high < 1.0)
        with np.errstate(divide="ignore"):
            slope = np.maximum(
                np.abs(np.log(low[inside] / (1.0 - low[inside]))), np.abs(np.log(high[inside] / (1.0 - high[inside])))
            )
        marginal[inside] = np.minimum(marginal[inside], spread * slope)
        float64_reference = FLOAT64_EPS * ((16 * self.n_samples + 64) + self.reference)
        bound: FloatArray = 2.0 * (conditional + marginal) + float64_reference
        return bound


def _binary_entropy(p: float) -> float:
    """``H(p)`` in nats, for ``p`` in ``[0, 1/2]``."""
    return 0.0 if p <= 0.0 else float(-p * np.log(p) - (1.0 - p) * np.log1p(-p))


# ----------------------------------------------------------------------------- any number of answers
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

    def to_float32(self) -> QuadraticForm | None:
        """The same form rounded to float32 (a dense ``F`` minus its mid-range); ``None`` beyond float32's range."""
        n_samples = self.matrix.shape[0]
        largest = float(np.abs(self.matrix).max(initial=0.0))
        if not float32_fits(n_samples + 2, self.rank):
            return None
        if self.rank:
            if largest**2 * self.rank > MAX_FLOAT32_ALIGNMENT:
                return None
            return QuadraticForm(self.matrix.astype(np.float32), self.rank)
        if largest > MAX_FLOAT32_ALIGNMENT:
            return None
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

    def score_bound(self, mass: FloatArray, values: FloatArray) -> FloatArray:
        """Bounds ``(n,)`` on the float32 error of ``sum_a q_a / s_a`` from ``mass, values (n, A)`` (module doc).

        ``mass`` are the float64 ``s_a`` and ``values`` the ``q_a`` this (float32) form computed, for
        rows ``x_a = fl32(v * P_a)``.
        """
        if not self.rank:
            return self.dense_bound(mass)
        n_samples = self.matrix.shape[0]
        gamma = float32_gamma(2 * n_samples + self.rank + 7)
        error = gamma * _ratio(np.abs(values), mass).sum(axis=1)
        reference = (16 * n_samples + 64) * FLOAT64_EPS * _ratio(np.abs(values), mass).sum(axis=1)
        bound: FloatArray = 2.0 * error + reference + 1e-30 * (1.0 + self.spread)
        return bound

    def dense_bound(self, mass: FloatArray) -> FloatArray:
        """:meth:`score_bound` of a dense form, which depends on the masses ``(n, A)`` only (no product needed)."""
        return dense_general_bound(self.matrix.shape[0], self.shift, self.spread, mass)


# ----------------------------------------------------------------------------- bounds of dense forms from scalars
def dense_half_range(F: FloatArray) -> tuple[float, float]:
    """``(shift, spread)`` of a dense ``F``: its mid-range and half-range, what its float32 forms subtract and bound."""
    high, low = float(F.max()), float(F.min())
    return 0.5 * (high + low), 0.5 * (high - low)


def dense_pairwise_bound(
    n_samples: int, shift: float, spread: float, s: FloatArray, probability_error: float, reference: float
) -> FloatArray:
    """:meth:`PairwiseForm32.bound` of the dense form of an ``F`` of that ``shift`` and ``spread``, from masses ``s``.

    It needs no product (and not the form's panels), so it can tell before any float32 pass how many
    candidates that pass would leave to rescore.
    """
    likely = 1.0 - s
    gamma, gamma_mass = float32_gamma(2 * n_samples + 2), float32_gamma(n_samples)
    total_error = 1.01 * (n_samples + 3) * FLOAT64_EPS * (spread + abs(shift))
    error = 1.01 * (gamma + gamma_mass) * spread * s
    error += _ratio(total_error + 3.03 * gamma * spread * s, likely)
    forming = (n_samples + 4) * FLOAT64_EPS * (spread + abs(shift))
    error += forming * (s + _ratio(np.full_like(s, 4.0), likely))
    perturbation = 6.0 * spread * probability_error
    arithmetic = 16.0 * FLOAT64_EPS * (_ratio(np.full_like(s, spread), likely) + abs(shift))
    bound: FloatArray = 2.0 * (error + perturbation + arithmetic) + _reference_error(
        n_samples, shift, spread, reference
    )
    bound[s >= 1.0 - MAX_GAMMA] = np.inf
    return bound


def dense_pairwise_identity_error(shift: float, spread: float, deviation: FloatArray) -> FloatArray:
    """:meth:`PairwiseForm32.identity_error` of a dense form (``deviation = sum v |P_0 + P_1 - 1|``)."""
    return 2.0 * (3.0 * spread + abs(shift)) * deviation


def dense_general_bound(n_samples: int, shift: float, spread: float, mass: FloatArray) -> FloatArray:
    """:meth:`QuadraticForm.score_bound` of the dense float32 form of an ``F`` of that ``shift`` and ``spread``."""
    gamma = float32_gamma(2 * n_samples + 6)
    total_mass = mass.sum(axis=1)
    error = gamma * spread * total_mass
    reference = (16 * n_samples + 64) * FLOAT64_EPS * (spread + abs(shift)) * total_mass
    bound: FloatArray = 2.0 * error + reference + 1e-30 * (1.0 + spread)
    return bound


def _reference_error(n_samples: int, shift: float, spread: float, reference: float) -> float:
    """The float64 reference's own error bound plus the absolute floor of every pairwise bound."""
    float64_reference = FLOAT64_EPS * (
        (16 * n_samples + 64) * (spread + abs(shift)) + 6.0 * spread * (reference + 16.0)
    )
    return float64_reference + 1e-30 * (1.0 + spread)


def rescore_contenders(
    scores: FloatArray, bound: FloatArray, rescore: Callable[[IndexArray], FloatArray]
) -> FloatArray:
    """Replace the scores of every candidate that might be the best by their float64 values.

    Args:
        scores: ``(N,)`` float32-pass scores; overwritten.
        bound: ``(N,)`` rigorous bounds on ``|scores - float64 scores|``.
        rescore: ``rows (n,) -> (n,)`` float64 scores of the candidates ``rows``.

    Returns:
        ``scores``, with ``rescore`` values for every candidate whose interval reaches the best lower bound.
    """
    contenders = np.flatnonzero(scores + bound >= np.max(scores - bound))
    scores[contenders] = rescore(contenders)
    return scores


def rescore_distinct(keys: NDArray[Any], rescore: Callable[[NDArray[Any]], FloatArray]) -> FloatArray:
    """``rescore`` of every distinct row of ``keys (n, ...)`` once, copied to its duplicates ``(n,)``.

    The float64 rescoring of the contenders runs on a few rows, where BLAS may round a row
    differently by its position in the block: copies of one candidate (also a pair and its
    reverse, given as sorted items) would then lose their exact tie, and the learner's random
    choice among the best would no longer be the float64 one.
    """
    flat = keys.reshape(keys.shape[0], -1)
    distinct, inverse = np.unique(flat, axis=0, return_inverse=True)
    values: FloatArray = rescore(distinct.reshape((-1, *keys.shape[1:])))[inverse.reshape(-1)]
    return values


class RunningContenders:
    """:func:`rescore_contenders` chunk by chunk, for passes that cannot keep every chunk's data to the end.

    Each chunk's candidates whose interval reaches the best lower bound seen so far (``best``:
    the largest ``score - bound`` and rescored score of all chunks until now, this one included)
    are rescored in float64 at once. The exact best candidate and its ties always are (their
    upper bounds reach every lower bound), and a candidate that is not has an upper bound below a
    lower bound of another, hence a score below the best: the argmax and its ties are the float64
    ones, whatever the order of the chunks.
    """

    def __init__(self) -> None:
        self.best = -np.inf

    def rescore(self, scores: FloatArray, bound: FloatArray, rescore: Callable[[IndexArray], FloatArray]) -> FloatArray:
        """``scores`` of one chunk, with ``rescore(rows)`` for its contenders; updates :attr:`best`."""
        self.best = max(self.best, float(np.max(scores - bound)))
        contenders = np.flatnonzero(scores + bound >= self.best)
        if contenders.shape[0]:
            scores[contenders] = rescore(contenders)
            self.best = max(self.best, float(scores[contenders].max()))
        return scores
