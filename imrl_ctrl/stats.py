"""Statistics for the evaluation's rates: Wilson score intervals and the exact paired test.

A success rate over n scoops is a binomial proportion; its 95 % interval is Wilson's score interval
(Wilson 1927), which stays inside [0, 1] and keeps its coverage at 0 or n successes and small n,
where the normal approximation collapses to a zero-width interval.

Two policies evaluated on the same seeds face the same scenes, scoop for scoop. Their difference is
then judged on the pairs where exactly one succeeded (the discordant pairs), with McNemar's exact
test: under "no difference" each discordant pair favours either policy with probability 1/2, so the
two-sided p-value is a binomial tail of the smaller count.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

#: the standard normal quantile of a two-sided 95 % interval
Z95 = 1.959963984540054


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson's score interval (lo, hi) for ``successes`` of ``n`` trials; (0, 1) when n is 0."""
    if n < 0 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n, got {successes} of {n}")
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    lo, hi = centre - half, centre + half
    # exact at the ends (rounding would leave 1e-17 outside, or not quite reach 0 or 1)
    return (0.0 if successes == 0 else max(0.0, lo)), (1.0 if successes == n else min(1.0, hi))


def mcnemar_exact_p(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar p-value from the discordant pair counts (1.0 when there are none)."""
    if only_a < 0 or only_b < 0:
        raise ValueError(f"counts must be >= 0, got {only_a} and {only_b}")
    n = only_a + only_b
    if n == 0:
        return 1.0
    k = min(only_a, only_b)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


@dataclass(frozen=True)
class PairedComparison:
    """Policy ``a`` against ``b`` on the scoops they share (same condition, seed and scoop index)."""

    a: str
    b: str
    pairs: int
    both: int
    only_a: int
    only_b: int
    neither: int

    @property
    def sur_a(self) -> float | None:
        return (self.both + self.only_a) / self.pairs if self.pairs else None

    @property
    def sur_b(self) -> float | None:
        return (self.both + self.only_b) / self.pairs if self.pairs else None

    @property
    def difference(self) -> float | None:
        """SUR of a minus SUR of b over the shared scoops."""
        return (self.only_a - self.only_b) / self.pairs if self.pairs else None

    @property
    def p_value(self) -> float:
        return mcnemar_exact_p(self.only_a, self.only_b)

    def as_dict(self) -> dict[str, Any]:
        return {
            **asdict(self),
            "sur_a": self.sur_a,
            "sur_b": self.sur_b,
            "difference": self.difference,
            "p_value": self.p_value,
        }


def paired(a: str, b: str, outcomes_a: dict[Any, bool], outcomes_b: dict[Any, bool]) -> PairedComparison:
    """Compare two policies' outcomes, each keyed by what makes a pair (a scoop's condition, seed and
    index); keys only one of them has are left out."""
    keys = outcomes_a.keys() & outcomes_b.keys()
    both = sum(outcomes_a[k] and outcomes_b[k] for k in keys)
    only_a = sum(outcomes_a[k] and not outcomes_b[k] for k in keys)
    only_b = sum(outcomes_b[k] and not outcomes_a[k] for k in keys)
    return PairedComparison(a, b, len(keys), both, only_a, only_b, len(keys) - both - only_a - only_b)
