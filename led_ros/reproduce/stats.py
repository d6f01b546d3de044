"""Statistics of the report: two-sided Mann-Whitney U tests between groups of replications."""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np
from scipy import stats

__all__ = ["MannWhitney", "mann_whitney"]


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

    Without ties p comes from the exact distribution of U, as fits 10 replications against 10;
    scipy's own default switches to the normal approximation above 8 values.  With ties (a
    lateralisation index of 100 is common) it is the tie-corrected normal approximation.
    """
    a, b = np.asarray(first, dtype=float), np.asarray(second, dtype=float)
    if len(a) < 1 or len(b) < 1:
        raise ValueError("both groups need at least one value")
    pooled = np.concatenate([a, b])
    method = "exact" if len(np.unique(pooled)) == len(pooled) else "asymptotic"
    result = stats.mannwhitneyu(a, b, alternative="two-sided", method=method)
    return MannWhitney(float(result.statistic), float(result.pvalue), len(a), len(b))
