"""The report's statistics on synthetic samples: effect sizes, intervals, verdicts, power, Wilson."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from led_ros.reproduce.stats import (
    bootstrap_superiority,
    chance_of_decision,
    mann_whitney,
    replications_needed,
    superiority,
    verdict,
    wilson_interval,
)


def normal(mean: float, n: int, seed: int) -> np.ndarray:
    """n values spread as N(mean, 1) by its quantiles, in an order the seed shuffles: samples whose
    effect is the distribution's, not a draw's."""
    values = mean + stats.norm.ppf((np.arange(n) + 0.5) / n)
    return np.random.default_rng(seed).permutation(values)


def test_superiority_counts_the_pairs_won_ties_half():
    assert superiority([4, 5, 6], [1, 2, 3]) == 1.0
    assert superiority([1, 2, 3], [4, 5, 6]) == 0.0
    assert superiority([1, 2], [2, 3]) == 0.5 / 4  # one tie of four pairs
    a, b = normal(0.3, 40, 1), normal(0.0, 30, 2)
    assert superiority(a, b) == pytest.approx(mann_whitney(a, b).u / (40 * 30))


def test_bootstrap_interval_holds_the_effect_and_shrinks_with_more_runs():
    a, b = normal(0.5, 20, 3), normal(0.0, 20, 4)
    low, high = bootstrap_superiority(a, b)
    assert low < superiority(a, b) < high
    big_low, big_high = bootstrap_superiority(normal(0.5, 200, 3), normal(0.0, 200, 4))
    assert big_high - big_low < (high - low) / 2
    assert bootstrap_superiority([5, 6, 7], [1, 2, 3]) == (1.0, 1.0)
    assert bootstrap_superiority(a, b) == (low, high)  # seeded


def test_a_clear_difference_in_the_papers_direction_reproduces():
    a, b = normal(2.0, 20, 5), normal(0.0, 20, 6)
    result = verdict(a, b, 0.01, a_greater=True)
    assert result.word == "reproduces" and result.needed is None
    assert result.interval[0] > 0.5 and result.test.p < 0.01


def test_a_clear_difference_against_the_paper_is_refuted():
    a, b = normal(0.0, 20, 5), normal(2.0, 20, 6)
    result = verdict(a, b, 0.01, a_greater=True)
    assert result.word == "refuted" and result.interval[1] < 0.5
    # The same samples support the opposite claim.
    assert verdict(a, b, 0.01, a_greater=False).word == "reproduces"


def test_a_small_effect_is_undecided_and_says_how_many_runs_would_decide():
    a, b = normal(0.35, 20, 7), normal(0.0, 20, 8)
    result = verdict(a, b, 0.01, a_greater=True)
    assert result.word == "undecided"
    assert result.interval[0] < 0.5 < result.interval[1]
    assert result.needed is not None and 20 < result.needed <= 1000
    # At the replications it names, a decision comes at least 80 % of the time.
    assert chance_of_decision(a, b, result.needed, 0.01, True) >= 0.8


def test_the_level_is_tested_as_written():
    # A sample with .01 < p < .05 in the paper's direction: it holds at .05 only.
    a, b = normal(0.9, 15, 11), normal(0.0, 15, 12)
    p = mann_whitney(a, b).p
    assert 0.01 < p < 0.05
    assert verdict(a, b, 0.05, True).word == "reproduces"
    assert verdict(a, b, 0.01, True, with_needed=False).word == "undecided"


def test_a_claim_that_two_conditions_differ():
    far = verdict(normal(0.0, 20, 13), normal(2.0, 20, 14), 0.01, a_greater=None)
    assert far.word == "reproduces"  # either direction
    same = verdict(normal(0.0, 2000, 15), normal(0.0, 2000, 16), 0.01, a_greater=None, with_needed=False)
    assert same.word == "refuted" and 0.44 < same.interval[0] < same.interval[1] < 0.56
    assert verdict(normal(0.0, 10, 15), normal(0.0, 10, 16), 0.01, None, with_needed=False).word == "undecided"


def test_no_effect_needs_more_than_any_campaign():
    a, b = normal(0.0, 30, 17), normal(0.0, 30, 18)
    assert replications_needed(a, b, 0.01, True, at_least=30) is None or \
        replications_needed(a, b, 0.01, True, at_least=30) > 100


def test_chance_of_decision_grows_with_the_replications():
    a, b = normal(0.5, 20, 19), normal(0.0, 20, 20)
    chances = [chance_of_decision(a, b, n, 0.01, True) for n in (10, 30, 100)]
    assert chances[0] < chances[1] < chances[2]


def test_wilson_interval_against_known_values():
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert wilson_interval(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    with pytest.raises(ValueError):
        wilson_interval(0, 0)
