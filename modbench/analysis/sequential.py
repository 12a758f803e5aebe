"""A group-sequential decision over seeds (AdaStop): decide a comparison, or ask for more seeds.

``sequential_decision`` compares pairs of arms by one score per run (seed), in this suite the time
to threshold (TTT: epochs to 60% test success; fewer is better), after each batch ("interim") of
``n_per_interim`` seeds per arm, for at most ``max_interims`` batches. For each pair it says
"faster", "slower" or "equal", or "continue" with how many more seeds of each arm the next interim
needs. Its family-wise error, the chance of at least one wrong "faster" or "slower" among all the
pairs of one call (one scenario) over all its interims, is at most ``alpha`` when the runs of two
arms with no difference are exchangeable (up to the Monte Carlo error of the sampled
permutations). "equal" is not a proof of equality: it means no difference was found within
``max_interims * n_per_interim`` seeds per arm (or, with ``early_accept``, that the difference is
unusually small even for two equal arms). A censored run (one that never reached 60% by its cap)
enters at its horizon, its cap in epochs: a lower bound on its true TTT, so a "faster" verdict for
an arm against a censored arm is conservative (the true gap is at least the one tested).
The method is AdaStop: T. Mathieu, R. Della Vecchia, A. Shilova, M. Medeiros Centa, H. Kohler,
O.-A. Maillard and P. Preux, "AdaStop: adaptive statistical testing for sound comparisons of Deep
RL agents", Transactions on Machine Learning Research (TMLR), 2024.

How one call decides, walking through interims ``k = 1, 2, ...`` of the data it is given (the
decision at interim ``k`` depends on interims 1..k only, as if the test had been run after each
batch):

1. Statistic. Interim ``k`` of a pair uses runs ``[(k-1)*n, k*n)`` of each arm (``n`` is
   ``n_per_interim``). The pair's statistic is the sum over the interims so far of the block mean
   differences (first minus second), i.e. ``k`` times the difference of the means over ``k*n``
   runs each; results report it as that difference of means.
2. Permutation distribution. With no difference, the ``2n`` runs of one block are exchangeable
   between the two arms, so the null distribution comes from relabelling the runs within each block
   (never across blocks): ``permutations`` random paths (one relabelling per block), the first of
   them the observed labelling. A pair's draws depend only on ``seed``, its two arm names and the
   interim, so results are reproducible and do not depend on the order of ``pairs``; different
   pairs get independent draws, which for pairs sharing an arm (positively dependent statistics)
   errs on the conservative side (Sidak's inequality for nearly normal mean differences).
3. Step-down rejection (Holm-like) with linear alpha spending. At interim ``k``, over the pairs
   still undecided, the boundary is the smallest value ``b`` such that the share of the surviving
   draws whose largest ``|statistic|`` over those pairs exceeds ``b``, plus the level spent at
   earlier interims, is at most ``alpha * k / max_interims``. If the largest observed
   ``|statistic|`` exceeds ``b``, that pair is decided ("faster" or "slower" by its sign) and the
   boundary is recomputed without it; this repeats until no pair exceeds. Draws whose largest
   ``|statistic|`` over the pairs left exceeds the final boundary would have stopped the test, so
   they are left out of later interims and their share is the level spent.
4. Early acceptance (futility), only with ``early_accept`` = beta > 0 (0 by default, as in the
   adastop package): at an interim before the last, a pair left undecided whose ``|statistic|`` is
   at or below the lowest ``beta / max_interims`` share of its own permutation draws is decided
   "equal", so that over the interims a pair with no difference is stopped this way with chance at
   most ``beta``. It never rejects, and it does not bound the chance of calling a real difference
   "equal".
5. At the last interim (``k == max_interims``) every pair still undecided is decided "equal".

Runs an arm has beyond what the walk uses (beyond its last complete interim, or beyond
``max_interims * n_per_interim``) are ignored until the interim they belong to is complete. An
interim is analysed only when every arm of every undecided pair has its runs, since the step-down
needs all of them at once; an arm whose pairs are all decided needs no more seeds.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from modbench.core.errors import ModbenchError

DEFAULT_ALPHA = 0.05
DEFAULT_PERMUTATIONS = 10_000


@dataclass(frozen=True)
class Comparison:
    """The outcome of one pair (``first`` against ``second``) after the interims the data allows.

    - ``status``: ``"decided"`` or ``"continue"``.
    - ``verdict``: for ``"decided"``, ``"faster"`` (``first`` is better: lower mean score when
      ``lower_is_better``, as for TTT, higher otherwise), ``"slower"`` (``first`` is worse) or
      ``"equal"`` (no difference found by the last interim, or accepted early); ``""`` while the
      pair continues.
    - ``interim``: the interim at which it was decided, or the number of interims analysed so far
      (0 when not even the first is complete), of ``max_interims``.
    - ``difference``: mean of ``first`` minus mean of ``second`` over the runs used, ``n_first``
      and ``n_second`` of them (``interim * n_per_interim`` each; NaN and 0 before interim 1).
    - ``boundary``: the boundary the pair's ``|difference|`` was held against at ``interim``, in
      the same units: the rejection boundary (``inf`` when the permutation distribution is too
      coarse for any rejection at that interim), or the acceptance boundary of an early "equal";
      NaN before interim 1.
    - ``more_first`` and ``more_second``: how many more runs of each arm the next interim needs
      (``n_per_interim``, or fewer to complete a partial interim); 0 when decided, and 0 for both
      when the pair waits only for the arms of other undecided pairs.
    - ``reason``: one line for a human, e.g. ``"decided at interim 1 of 3: faster (mean difference
      -175.0 epochs beyond the boundary 107.0)"``.
    """

    first: str
    second: str
    status: str
    verdict: str
    interim: int
    max_interims: int
    difference: float
    boundary: float
    n_first: int
    n_second: int
    more_first: int
    more_second: int
    reason: str

    @property
    def more_seeds(self) -> int:
        """More runs of each arm the next interim needs: the larger of ``more_first`` and
        ``more_second`` (they differ only when the arms have different numbers of runs)."""
        return max(self.more_first, self.more_second)

    @property
    def decided(self) -> bool:
        return self.status == "decided"


@dataclass
class _Pair:
    """A pair's state during the walk through the interims.

    ``draws`` is ``(permutations,)``: the pair's statistic (sum of block mean differences, first
    minus second) under each permutation path; ``draws[0]`` is the observed one.
    """

    first: str
    second: str
    draws: np.ndarray
    interim: int = 0
    boundary: float = math.nan
    verdict: str = ""
    how: str = ""  # once decided: "rejected", "accepted" (early) or "last" (the last interim)

    @property
    def undecided(self) -> bool:
        return not self.verdict


def sequential_decision(
    scores: Mapping[str, np.ndarray],
    pairs: Sequence[tuple[str, str]],
    n_per_interim: int,
    max_interims: int,
    alpha: float = DEFAULT_ALPHA,
    lower_is_better: bool = True,
    permutations: int = DEFAULT_PERMUTATIONS,
    seed: int = 0,
    early_accept: float = 0.0,
    unit: str = "epochs",
) -> list[Comparison]:
    """Decide each of ``pairs`` from the runs so far, or say how many more seeds it needs.

    ``scores[arm]`` is ``(n_runs,)`` float, one score per run in seed order (a censored run entered
    at its horizon; NaN and infinite scores are refused); arms not named in ``pairs`` are ignored.
    ``pairs`` are ``(first, second)`` names, each pair at most once in either order. The family-wise
    error over all ``pairs`` is at most ``alpha``; ``permutations`` random permutation paths
    (seeded by ``seed``) make the null distribution; ``early_accept`` is the level of early
    acceptance (0: none); ``unit`` only names the score in the reasons. Returns one ``Comparison``
    per pair, in the order of ``pairs``. Bad input raises ``ModbenchError``. See the module
    docstring for the method.
    """
    _check_settings(n_per_interim, max_interims, alpha, permutations, early_accept)
    runs = _checked_scores(scores, pairs)
    states = [_Pair(first, second, np.zeros(permutations)) for first, second in pairs]
    alive = np.ones(permutations, dtype=bool)  # draws that would not have stopped the test yet
    spent = 0  # draws spent on rejections so far (a share of ``permutations``)
    done = 0
    for interim in range(1, max_interims + 1):
        active = [pair for pair in states if pair.undecided]
        needed = interim * n_per_interim
        if not active or any(runs[arm].size < needed for pair in active for arm in (pair.first, pair.second)):
            break
        for pair in active:
            _add_block(pair, runs, interim, n_per_interim, permutations, seed)
        budget = math.floor(alpha * interim / max_interims * permutations + 1e-9)
        spent = _reject_step_down(active, alive, spent, budget, interim, lower_is_better)
        if interim == max_interims:
            _accept_the_rest(active)
        elif early_accept > 0:
            _accept_early(active, math.floor(early_accept / max_interims * permutations + 1e-9), interim)
        done = interim
    return [_outcome(pair, runs, done, n_per_interim, max_interims, unit) for pair in states]


def _check_settings(
    n_per_interim: int, max_interims: int, alpha: float, permutations: int, early_accept: float
) -> None:
    """Raise ``ModbenchError`` for a setting the test cannot run with."""
    for name, value in (("n_per_interim", n_per_interim), ("max_interims", max_interims)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
            raise ModbenchError(f"{name} must be an integer >= 1, got {value!r}")
    if not 0.0 < alpha < 1.0:
        raise ModbenchError(f"alpha must be in (0, 1), got {alpha!r}")
    if not 0.0 <= early_accept < 1.0:
        raise ModbenchError(f"early_accept must be in [0, 1) (0: no early acceptance), got {early_accept!r}")
    if isinstance(permutations, bool) or not isinstance(permutations, int | np.integer):
        raise ModbenchError(f"permutations must be an integer, got {permutations!r}")
    if alpha / max_interims * permutations < 1:
        least = math.ceil(max_interims / alpha)
        raise ModbenchError(
            f"permutations={permutations} is too few for alpha={alpha} over {max_interims} interims: "
            f"use at least {least}, so that each interim may spend one draw"
        )


def _checked_scores(
    scores: Mapping[str, np.ndarray], pairs: Sequence[tuple[str, str]]
) -> dict[str, np.ndarray]:
    """The runs of each arm named in ``pairs``, as ``(n_runs,)`` float64; ``ModbenchError`` for an
    empty, unknown, self or repeated pair, or a score that is not a finite number."""
    if not pairs:
        raise ModbenchError("sequential_decision needs at least one pair of arms to compare")
    seen: set[frozenset[str]] = set()
    runs: dict[str, np.ndarray] = {}
    for pair in pairs:
        if len(pair) != 2:
            raise ModbenchError(f"each pair must be (first, second) arm names, got {pair!r}")
        first, second = pair
        for arm in pair:
            if arm not in scores:
                raise ModbenchError(f"unknown arm {arm!r} in pairs; scores has: {', '.join(sorted(scores))}")
        if first == second:
            raise ModbenchError(f"pair ({first!r}, {second!r}) compares an arm with itself")
        if frozenset(pair) in seen:
            raise ModbenchError(f"pair ({first!r}, {second!r}) is given twice (in either order)")
        seen.add(frozenset(pair))
        for arm in pair:
            runs[arm] = _arm_runs(arm, scores[arm])
    return runs


def _arm_runs(arm: str, values: np.ndarray) -> np.ndarray:
    """``values`` as ``(n_runs,)`` float64, or ``ModbenchError`` saying what is wrong with them."""
    try:
        array = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise ModbenchError(f"scores[{arm!r}] must be an array of numbers, one per run") from None
    if array.ndim != 1:
        raise ModbenchError(f"scores[{arm!r}] must be a 1-D array of runs, got shape {array.shape}")
    bad = np.flatnonzero(~np.isfinite(array))
    if bad.size:
        raise ModbenchError(
            f"scores[{arm!r}] has a non-finite score ({array[bad[0]]}) at run {bad[0]}: "
            "enter a censored run at its horizon"
        )
    return array


def _add_block(
    pair: _Pair, runs: dict[str, np.ndarray], interim: int, n: int, permutations: int, seed: int
) -> None:
    """Add interim ``interim``'s block to ``pair.draws``. The draws are made for the pair's arms in
    name order (and negated when ``first`` sorts after ``second``), so swapping first and second
    mirrors the outcome exactly."""
    low, high = sorted((pair.first, pair.second))
    block = slice((interim - 1) * n, interim * n)
    key = zlib.crc32(f"{low}\0{high}".encode())
    rng = np.random.default_rng([seed, key, interim])
    draws = _block_draws(runs[low][block], runs[high][block], permutations, rng)
    pair.draws += draws if low == pair.first else -draws


def _block_draws(
    first: np.ndarray, second: np.ndarray, permutations: int, rng: np.random.Generator
) -> np.ndarray:
    """``(permutations,)`` block mean differences (first minus second) after relabelling the
    ``2n`` runs of one block (``first``, ``second``: ``(n,)``) at random; index 0 keeps the observed
    labels."""
    n = first.size
    pooled = np.concatenate([first, second])  # (2n,)
    order = rng.random((permutations, 2 * n)).argsort(axis=1)  # (permutations, 2n): a relabelling each
    order[0] = np.arange(2 * n)
    first_sums = pooled[order[:, :n]].sum(axis=1)  # (permutations,)
    return (2.0 * first_sums - pooled.sum()) / n


def _rejection_boundary(maxima: np.ndarray, allowed: int) -> tuple[float, int]:
    """The smallest of ``maxima`` (``(n_alive,)``: the largest ``|statistic|`` of each surviving
    draw) that at most ``allowed`` of them exceed, and how many do; ``(inf, 0)`` when only the
    largest qualifies, i.e. no rejection is possible."""
    values = np.sort(maxima)
    above = values.size - np.searchsorted(values, values, side="right")  # (n_alive,) draws > each
    first_ok = int(np.argmax(above <= allowed))  # ``above`` falls to 0, so one always qualifies
    if above[first_ok] == 0:
        return math.inf, 0
    return float(values[first_ok]), int(above[first_ok])


def _reject_step_down(
    active: list[_Pair], alive: np.ndarray, spent: int, budget: int, interim: int, lower_is_better: bool
) -> int:
    """Step 3 of the module docstring at ``interim`` over the undecided ``active`` pairs: reject
    from the largest ``|statistic|`` down while it exceeds the boundary; narrow ``alive``
    (``(permutations,)`` bool) to the draws the final boundary keeps. Returns the draws spent."""
    left = list(active)
    while left:
        magnitudes = np.abs(np.stack([pair.draws for pair in left]))  # (len(left), permutations)
        maxima = magnitudes.max(axis=0)  # (permutations,)
        boundary, above = _rejection_boundary(maxima[alive], budget - spent)
        top = max(left, key=lambda pair: abs(pair.draws[0]))
        for pair in left:
            pair.interim, pair.boundary = interim, boundary / interim
        if abs(top.draws[0]) > boundary:
            better = top.draws[0] < 0 if lower_is_better else top.draws[0] > 0
            top.verdict, top.how = ("faster" if better else "slower"), "rejected"
            left.remove(top)
            continue
        alive &= maxima <= boundary
        return spent + above
    return spent


def _accept_the_rest(active: list[_Pair]) -> None:
    """Step 5: at the last interim every pair still undecided is "equal"."""
    for pair in active:
        if pair.undecided:
            pair.verdict, pair.how = "equal", "last"


def _accept_early(active: list[_Pair], allowed: int, interim: int) -> None:
    """Step 4: an undecided pair whose ``|statistic|`` is at or below the largest value that at most
    ``allowed`` of its own ``|draws|`` reach from below is "equal"."""
    for pair in active:
        if not pair.undecided or allowed < 1:
            continue
        values = np.sort(np.abs(pair.draws))  # (permutations,)
        at_or_below = np.searchsorted(values, values, side="right")
        ok = at_or_below <= allowed
        if not ok[0]:
            continue  # even the smallest value is reached by more draws than allowed
        boundary = float(values[np.flatnonzero(ok)[-1]])
        if abs(pair.draws[0]) <= boundary:
            pair.verdict, pair.how, pair.boundary = "equal", "accepted", boundary / interim


def _outcome(
    pair: _Pair, runs: dict[str, np.ndarray], done: int, n: int, max_interims: int, unit: str
) -> Comparison:
    """The ``Comparison`` of ``pair`` after ``done`` interims were analysed."""
    used = pair.interim * n
    difference = math.nan
    if used:
        difference = float(runs[pair.first][:used].mean() - runs[pair.second][:used].mean())
    if pair.how:
        reason = _decided_reason(pair, difference, n, max_interims, unit)
        return Comparison(
            pair.first, pair.second, "decided", pair.verdict, pair.interim, max_interims,
            difference, pair.boundary, used, used, 0, 0, reason,
        )  # fmt: skip
    target = (done + 1) * n
    more_first = max(0, target - runs[pair.first].size)
    more_second = max(0, target - runs[pair.second].size)
    ask = _ask(pair.first, pair.second, more_first, more_second, done + 1, max_interims)
    if pair.interim == 0:
        have = f"{pair.first} has {runs[pair.first].size}, {pair.second} has {runs[pair.second].size}"
        reason = f"continue: {ask} (interim 1 of {max_interims} needs {n} seeds per arm; {have})"
    else:
        size = f"|mean difference| {abs(difference):.1f} {unit}{_inside(pair.boundary, used)}"
        reason = f"continue: {ask} (interim {pair.interim} of {max_interims}, {size})"
    return Comparison(
        pair.first, pair.second, "continue", "", pair.interim, max_interims,
        difference, pair.boundary, used, used, more_first, more_second, reason,
    )  # fmt: skip


def _decided_reason(pair: _Pair, difference: float, n: int, max_interims: int, unit: str) -> str:
    """The reason line of a decided pair."""
    at = f"decided at interim {pair.interim} of {max_interims}: {pair.verdict}"
    size = f"|mean difference| {abs(difference):.1f} {unit}"
    if pair.how == "rejected":
        return f"{at} (mean difference {difference:+.1f} {unit} beyond the boundary {pair.boundary:.1f})"
    if pair.how == "accepted":
        return f"{at} by early acceptance ({size} within the acceptance boundary {pair.boundary:.1f})"
    return f"{at} ({size}{_inside(pair.boundary, pair.interim * n)} at the last interim)"


def _inside(boundary: float, used: int) -> str:
    """How a ``|difference|`` over ``used`` runs per arm that was not rejected stands against
    ``boundary``, in words."""
    if math.isinf(boundary):
        return f"; {used} runs per arm are too few for any rejection"
    return f" inside the boundary {boundary:.1f}"


def _ask(first: str, second: str, more_first: int, more_second: int, interim: int, max_interims: int) -> str:
    """What a continuing pair needs next, in words."""
    if more_first == more_second:
        if more_first == 0:
            return f"waits for the other comparisons' arms to complete interim {interim} of {max_interims}"
        return f"{_seeds(more_first)} of each"
    if more_first and more_second:
        return f"{_seeds(more_first)} of {first} and {more_second} of {second}"
    return f"{_seeds(more_first)} of {first}" if more_first else f"{_seeds(more_second)} of {second}"


def _seeds(count: int) -> str:
    return f"{count} more seed" if count == 1 else f"{count} more seeds"
