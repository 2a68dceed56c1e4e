"""The paired comparison of a study: Wilcoxon's signed-rank test, in numpy (no scipy).

``signed_rank(x, y)`` tests whether the paired differences x_i - y_i are symmetric about zero
(two-sided). Zero differences are dropped (Wilcoxon's convention); the absolute differences are
ranked, ties getting their average rank; T+ and T- are the rank sums of the positive and
negative differences. Without ties and for n <= EXACT_MAX the p-value is exact: twice the
smaller tail of W+'s null distribution, the number of subsets of {1, ..., n} with each rank
sum (dynamic programming over the ranks), over 2^n. With ties, or above EXACT_MAX, it is the
normal approximation with the tie correction, without a continuity correction. The reference:
docs/reference/statistics.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

EXACT_MAX = 25  # pairs up to which the null distribution is counted rather than approximated


@dataclass(frozen=True)
class SignedRank:
    """One test: n pairs left after the zeros are dropped, the rank sums, T = min(T+, T-), the
    two-sided p-value, and whether it came from the exact null distribution."""

    n: int
    t_plus: float
    t_minus: float
    p: float
    exact: bool

    @property
    def t(self) -> float:
        return min(self.t_plus, self.t_minus)


def null_counts(n: int) -> np.ndarray:
    """counts[w]: the number of the 2^n sign patterns of ranks 1..n whose positive ranks sum to
    w (w = 0 .. n(n+1)/2), by adding one rank at a time."""
    counts = np.zeros(n * (n + 1) // 2 + 1, dtype=object)  # exact integers beyond 2^63
    counts[0] = 1
    top = 0
    for k in range(1, n + 1):
        # a subset of 1..k either leaves k out (same sum) or takes it (sum + k)
        counts[k : top + k + 1] = counts[k : top + k + 1] + counts[0 : top + 1]
        top += k
    return counts


def exact_p(t: float, n: int) -> float:
    """The exact two-sided p-value of a rank sum t (either tail) among n untied pairs."""
    if n == 0:
        return 1.0
    counts = null_counts(n)
    total = 2**n
    lo = min(t, n * (n + 1) / 2 - t)  # the distribution is symmetric about n(n+1)/4
    tail = sum(int(c) for c in counts[: int(math.floor(lo + 1e-9)) + 1])
    return min(1.0, 2 * tail / total)


def ranks(values: np.ndarray) -> np.ndarray:
    """Ranks 1..n of ``values``, ties getting the mean of the ranks they span."""
    order = np.argsort(values, kind="stable")
    sorted_ = values[order]
    r = np.empty(len(values), dtype=float)
    i = 0
    while i < len(values):
        j = i
        while j + 1 < len(values) and sorted_[j + 1] == sorted_[i]:
            j += 1
        r[order[i : j + 1]] = (i + j + 2) / 2  # ranks i+1 .. j+1, averaged
        i = j + 1
    return r


def signed_rank(x, y) -> SignedRank:
    """Wilcoxon's two-sided signed-rank test of the pairs (x_i, y_i). Infinite values (a
    diverged case) rank above every finite difference; a pair where both are infinite, or
    equal, is dropped."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    with np.errstate(invalid="ignore"):
        d = x - y
    d = d[~np.isnan(d) & (d != 0)]
    n = len(d)
    if n == 0:
        return SignedRank(0, 0.0, 0.0, 1.0, True)
    a = np.abs(d)
    r = ranks(a)
    t_plus, t_minus = float(r[d > 0].sum()), float(r[d < 0].sum())
    _, sizes = np.unique(a, return_counts=True)
    tied = bool((sizes > 1).any())
    if n <= EXACT_MAX and not tied:
        return SignedRank(n, t_plus, t_minus, exact_p(t_plus, n), True)
    mean = n * (n + 1) / 4
    var = n * (n + 1) * (2 * n + 1) / 24 - float(((sizes**3 - sizes) / 48).sum())
    z = (t_plus - mean) / math.sqrt(var) if var > 0 else 0.0
    return SignedRank(n, t_plus, t_minus, min(1.0, math.erfc(abs(z) / math.sqrt(2))), False)
