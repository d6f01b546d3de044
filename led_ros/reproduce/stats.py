"""Statistics of the report: Mann-Whitney U tests, effect sizes, verdicts and the replications a
decision needs.

A claim's test compares the replications of condition A with those of B.  Its effect size is the
probability of superiority, A12 = U / (n1 n2): the chance that a run of A beats one of B, ties
counting half (Vargha & Delaney 2000), with a percentile-bootstrap 95 % interval that resamples
each group.  Its verdict is one word:

* **reproduces**: the test holds, p below the paper's level with A on the paper's side;
* **refuted**: the interval excludes the paper's direction (it lies wholly on the other side of
  1/2); a claim that A and B merely *differ* is refuted when the interval lies wholly within the
  negligible band (0.44, 0.56) of Vargha & Delaney;
* **undecided** otherwise, with the replications per condition that would decide it: the fewest
  whose simulated chance of a decision (drawing that many runs from each group's observed values)
  reaches 80 %, or none up to ``MAX_REPLICATIONS``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from scipy import stats

__all__ = ["MAX_REPLICATIONS", "MannWhitney", "Verdict", "bootstrap_superiority", "chance_of_decision",
           "mann_whitney", "replications_needed", "superiority", "verdict", "wilson_interval"]

EXACT_UP_TO = 50  # values per group for the exact p (its cost grows fast: 8 ms at 50, 60 ms at 100)
NEGLIGIBLE = (0.44, 0.56)  # Vargha & Delaney's (2000) band of a negligible A12
DECISION_POWER = 0.8
MAX_REPLICATIONS = 1000
_LADDER = (10, 15, 20, 30, 40, 50, 60, 75, 100, 125, 150, 200, 300, 500, 750, 1000)


class MannWhitney(NamedTuple):
    """U of the first group (the number of pairs it wins, ties counting half) and the two-sided p."""

    u: float
    p: float
    n1: int
    n2: int

    def greater(self) -> bool:
        """Whether the first group tends to be larger (U above its null mean n1 n2 / 2)."""
        return self.u > self.n1 * self.n2 / 2


def mann_whitney(first: Sequence[float], second: Sequence[float]) -> MannWhitney:
    """Two-sided Mann-Whitney U test (scipy).

    Without ties, and with at most ``EXACT_UP_TO`` values a group, p comes from the exact
    distribution of U, as fits 10 replications against 10; scipy's own default switches to the
    normal approximation above 8 values.  With ties (a lateralisation index of 100 is common) or
    larger groups it is the tie-corrected normal approximation.
    """
    a, b = np.asarray(first, dtype=float), np.asarray(second, dtype=float)
    if len(a) < 1 or len(b) < 1:
        raise ValueError("both groups need at least one value")
    pooled = np.concatenate([a, b])
    exact = len(np.unique(pooled)) == len(pooled) and max(len(a), len(b)) <= EXACT_UP_TO
    method = "exact" if exact else "asymptotic"
    result = stats.mannwhitneyu(a, b, alternative="two-sided", method=method)
    return MannWhitney(float(result.statistic), float(result.pvalue), len(a), len(b))


def superiority(first: Sequence[float], second: Sequence[float]) -> float:
    """A12: the probability that a value of the first group beats one of the second (ties half)."""
    a, b = np.asarray(first, dtype=float), np.asarray(second, dtype=float)
    wins = (a[:, None] > b[None, :]).sum() + 0.5 * (a[:, None] == b[None, :]).sum()
    return float(wins / (len(a) * len(b)))


def _superiorities(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A12 of each row pair of (S, n1) and (S, n2) samples, by ranks (ties averaged)."""
    n1, n2 = a.shape[1], b.shape[1]
    ranks = stats.rankdata(np.concatenate([a, b], axis=1), axis=1)
    u = ranks[:, :n1].sum(axis=1) - n1 * (n1 + 1) / 2
    return u / (n1 * n2)


def bootstrap_superiority(first: Sequence[float], second: Sequence[float], resamples: int = 4000,
                          seed: int = 0) -> tuple[float, float]:
    """Percentile-bootstrap 95 % interval of A12, resampling each group with replacement."""
    a, b = np.asarray(first, dtype=float), np.asarray(second, dtype=float)
    rng = np.random.default_rng(seed)
    values = _superiorities(rng.choice(a, (resamples, len(a))), rng.choice(b, (resamples, len(b))))
    low, high = np.percentile(values, [2.5, 97.5])
    return float(low), float(high)


def chance_of_decision(first: Sequence[float], second: Sequence[float], n: int, level: float, a_greater: bool | None,
                       simulations: int = 2000, seed: int = 0) -> float:
    """The chance that ``n`` runs of each condition, drawn from the observed values, decide the test.

    Decided: it holds at ``level`` in the paper's direction (either direction for ``a_greater``
    None), or, for a directional claim, it goes the other way at the 5 % level, the test's image of
    an interval that excludes the paper's direction.
    """
    a, b = np.asarray(first, dtype=float), np.asarray(second, dtype=float)
    rng = np.random.default_rng(seed)
    x, y = rng.choice(a, (simulations, n)), rng.choice(b, (simulations, n))
    result = stats.mannwhitneyu(x, y, axis=1, alternative="two-sided", method="asymptotic")
    p = np.nan_to_num(result.pvalue, nan=1.0)
    if a_greater is None:
        return float(np.mean(p < level))
    right = (result.statistic > n * n / 2) == a_greater
    return float(np.mean((right & (p < level)) | (~right & (p < 0.05))))


def replications_needed(first: Sequence[float], second: Sequence[float], level: float, a_greater: bool | None,
                        at_least: int = 1) -> int | None:
    """The fewest replications per condition (from a ladder, at least ``at_least``) whose chance of
    a decision reaches 80 %, or None if not even ``MAX_REPLICATIONS`` do."""
    for n in (at_least,) + tuple(n for n in _LADDER if n > at_least):
        if n <= MAX_REPLICATIONS and chance_of_decision(first, second, n, level, a_greater) >= DECISION_POWER:
            return n
    return None


class Verdict(NamedTuple):
    """One test's outcome: the word, the test, the effect size and interval, and what would decide."""

    word: str  # "reproduces", "refuted" or "undecided"
    test: MannWhitney
    a12: float
    interval: tuple[float, float]
    needed: int | None  # replications per condition for a decision, when undecided


def _word(test: MannWhitney, interval: tuple[float, float], level: float, a_greater: bool | None) -> str:
    if a_greater is None:
        if test.p < level:
            return "reproduces"
        return "refuted" if NEGLIGIBLE[0] < interval[0] and interval[1] < NEGLIGIBLE[1] else "undecided"
    if test.p < level and test.greater() == a_greater:
        return "reproduces"
    against = interval[1] < 0.5 if a_greater else interval[0] > 0.5
    return "refuted" if against else "undecided"


def verdict(first: Sequence[float], second: Sequence[float], level: float, a_greater: bool | None,
            with_needed: bool = True) -> Verdict:
    """The verdict of the test that the first group lies on the ``a_greater`` side of the second
    (None: that the two differ) at ``level`` (see the module docstring)."""
    test = mann_whitney(first, second)
    interval = bootstrap_superiority(first, second)
    word = _word(test, interval, level, a_greater)
    needed = None
    if word == "undecided" and with_needed:
        needed = replications_needed(first, second, level, a_greater, at_least=max(len(first), len(second)))
    return Verdict(word, test, superiority(first, second), interval, needed)


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson's 95 % score interval of a proportion."""
    if n < 1:
        raise ValueError("a proportion needs at least one trial")
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)
