"""Statistics for the evaluation's rates: Wilson score intervals and the exact paired test.

A success rate over n scoops is a binomial proportion; its 95 % interval is Wilson's score interval
(Wilson 1927), which stays inside [0, 1] and keeps its coverage at 0 or n successes and small n,
where the normal approximation collapses to a zero-width interval.

Two policies evaluated on the same seeds face the same scenes, scoop for scoop. Their difference is
then judged on the pairs where exactly one succeeded (the discordant pairs), with McNemar's exact
test: under "no difference" each discordant pair favours either policy with probability 1/2, so the
two-sided p-value is a binomial tail of the smaller count.

Where both policies succeed on nearly every scoop, success says little; how much each scoop
carried still differs. The amounts of a shared scoop are paired the same way: their mean
difference gets a 95 % t-interval over the pairs, and the Wilcoxon signed-rank test (exact at
small n, scipy) judges whether one policy tends to scoop more.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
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


def mean_interval(values: Sequence[float]) -> tuple[float, float, float] | None:
    """(mean, lo, hi): the mean of ``values`` (amounts, or paired differences) with Student's t 95 %
    interval; None for fewer than 2 values."""
    n = len(values)
    if n < 2:
        return None
    from scipy.stats import t

    mean = math.fsum(values) / n
    sd = math.sqrt(math.fsum((d - mean) ** 2 for d in values) / (n - 1))
    half = float(t.ppf(0.975, n - 1)) * sd / math.sqrt(n)
    return mean, mean - half, mean + half


def wilcoxon_p(diffs: Sequence[float]) -> float:
    """Two-sided Wilcoxon signed-rank p-value of paired differences, zero differences left out
    (Wilcoxon's own rule); 1.0 when no difference is non-zero."""
    nonzero = [d for d in diffs if d != 0.0]
    if not nonzero:
        return 1.0
    from scipy.stats import wilcoxon

    return float(wilcoxon(nonzero, alternative="two-sided").pvalue)


@dataclass(frozen=True)
class PairedAmounts:
    """How much ``a`` and ``b`` scooped on the scoops they share (fractions of the bowl's volume;
    an unrun scoop carried nothing)."""

    pairs: int
    mean_a: float
    mean_b: float
    more_a: int  # pairs where a carried more
    more_b: int
    difference_ci: tuple[float, float] | None  # 95 % t-interval of the mean of a - b
    p_value: float  # Wilcoxon signed-rank, two-sided

    @property
    def difference(self) -> float:
        return self.mean_a - self.mean_b

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "difference": self.difference}


def paired_amounts(amounts_a: dict[Any, float], amounts_b: dict[Any, float]) -> PairedAmounts | None:
    """The amounts of the keys both have (None when they share none)."""
    keys = sorted(amounts_a.keys() & amounts_b.keys(), key=repr)
    if not keys:
        return None
    a = [amounts_a[k] for k in keys]
    b = [amounts_b[k] for k in keys]
    diffs = [x - y for x, y in zip(a, b, strict=True)]
    iv = mean_interval(diffs)
    return PairedAmounts(
        pairs=len(keys),
        mean_a=math.fsum(a) / len(a),
        mean_b=math.fsum(b) / len(b),
        more_a=sum(d > 0 for d in diffs),
        more_b=sum(d < 0 for d in diffs),
        difference_ci=None if iv is None else (iv[1], iv[2]),
        p_value=wilcoxon_p(diffs),
    )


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
    amounts: PairedAmounts | None = None  # how much each scooped on the shared scoops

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
            "amounts": None if self.amounts is None else self.amounts.as_dict(),
            "sur_a": self.sur_a,
            "sur_b": self.sur_b,
            "difference": self.difference,
            "p_value": self.p_value,
        }


def paired(
    a: str,
    b: str,
    outcomes_a: dict[Any, bool],
    outcomes_b: dict[Any, bool],
    amounts_a: dict[Any, float] | None = None,
    amounts_b: dict[Any, float] | None = None,
) -> PairedComparison:
    """Compare two policies' outcomes, each keyed by what makes a pair (a scoop's condition, seed and
    index); keys only one of them has are left out. With ``amounts_*`` (the same keys: how much each
    scoop carried) the amounts are compared on the shared scoops too."""
    keys = outcomes_a.keys() & outcomes_b.keys()
    both = sum(outcomes_a[k] and outcomes_b[k] for k in keys)
    only_a = sum(outcomes_a[k] and not outcomes_b[k] for k in keys)
    only_b = sum(outcomes_b[k] and not outcomes_a[k] for k in keys)
    amounts = None if amounts_a is None or amounts_b is None else paired_amounts(
        {k: amounts_a[k] for k in keys}, {k: amounts_b[k] for k in keys})
    return PairedComparison(a, b, len(keys), both, only_a, only_b, len(keys) - both - only_a - only_b, amounts)
