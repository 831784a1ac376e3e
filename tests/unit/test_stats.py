"""The evaluation's statistics against values worked out by hand."""

from __future__ import annotations

import math

import pytest

from imrl_ctrl.stats import mcnemar_exact_p, paired, wilson_interval


@pytest.mark.parametrize(
    ("k", "n", "lo", "hi"),
    [
        (0, 10, 0.0, 0.2775),  # never zero width, unlike the normal approximation
        (5, 10, 0.2366, 0.7634),
        (10, 10, 0.7225, 1.0),
        (18, 20, 0.6990, 0.9721),
        (1, 1, 0.2065, 1.0),
    ],
)
def test_wilson_interval(k: int, n: int, lo: float, hi: float) -> None:
    a, b = wilson_interval(k, n)
    assert a == pytest.approx(lo, abs=1e-4) and b == pytest.approx(hi, abs=1e-4)
    assert 0.0 <= a <= k / n <= b <= 1.0


def test_wilson_interval_narrows_with_more_trials_and_refuses_bad_counts() -> None:
    widths = [math.fsum((-a, b)) for a, b in (wilson_interval(n // 2, n) for n in (10, 40, 160))]
    assert widths[0] > widths[1] > widths[2]
    assert wilson_interval(0, 0) == (0.0, 1.0)
    for k, n in ((3, 2), (-1, 4)):
        with pytest.raises(ValueError, match="successes <= n"):
            wilson_interval(k, n)


def test_mcnemar_exact() -> None:
    assert mcnemar_exact_p(0, 6) == pytest.approx(2 / 64)
    assert mcnemar_exact_p(1, 9) == pytest.approx(2 * (1 + 10) / 1024)
    assert mcnemar_exact_p(3, 3) == 1.0 and mcnemar_exact_p(0, 0) == 1.0
    assert mcnemar_exact_p(9, 1) == mcnemar_exact_p(1, 9)  # two-sided
    with pytest.raises(ValueError):
        mcnemar_exact_p(-1, 2)


def test_paired_uses_only_shared_keys() -> None:
    a = {("c", 0): True, ("c", 1): True, ("c", 2): False, ("c", 3): True}
    b = {("c", 0): True, ("c", 1): False, ("c", 2): True, ("d", 9): True}
    c = paired("a", "b", a, b)
    assert (c.pairs, c.both, c.only_a, c.only_b, c.neither) == (3, 1, 1, 1, 0)
    assert c.sur_a == pytest.approx(2 / 3) and c.sur_b == pytest.approx(2 / 3) and c.difference == 0.0
    d = c.as_dict()
    assert d["p_value"] == 1.0 and d["a"] == "a"
    empty = paired("a", "b", {}, b)
    assert empty.pairs == 0 and empty.sur_a is None and empty.difference is None


def test_paired_amounts_give_the_mean_difference_its_interval_and_a_signed_rank_test() -> None:
    from scipy.stats import ttest_rel, wilcoxon

    from imrl_ctrl.stats import paired_amounts, wilcoxon_p

    a = {k: 0.02 + 0.001 * k for k in range(12)}
    b = {k: 0.015 + 0.0013 * (k % 5) for k in range(12)} | {"only b": 1.0}
    r = paired_amounts(a, b)
    assert r is not None and r.pairs == 12  # the key only b has is left out
    diffs = [a[k] - b[k] for k in range(12)]
    assert r.difference == pytest.approx(sum(diffs) / 12) and r.more_a == sum(d > 0 for d in diffs)
    lo, hi = r.difference_ci or (0.0, 0.0)
    assert lo < r.difference < hi and (lo + hi) / 2 == pytest.approx(r.difference)
    # the interval excludes 0 exactly when the paired t-test rejects at 5 %
    assert (lo > 0 or hi < 0) == (ttest_rel(list(a.values())[:12], [b[k] for k in range(12)]).pvalue < 0.05)
    assert r.p_value == pytest.approx(wilcoxon(diffs).pvalue)
    assert wilcoxon_p([0.0, 0.0]) == 1.0
    assert wilcoxon_p([0.0, 1.0, 2.0, 3.0]) == pytest.approx(wilcoxon([1.0, 2.0, 3.0]).pvalue)  # zeros left out
    same = paired_amounts({1: 0.5}, {1: 0.5})
    assert same is not None and same.difference_ci is None and same.p_value == 1.0  # one pair: no interval
    assert paired_amounts({1: 0.5}, {2: 0.5}) is None
    cmp = paired("a", "b", {1: True, 2: True}, {1: True, 2: True}, {1: 0.03, 2: 0.02}, {1: 0.01, 2: 0.01, 3: 0.0})
    assert cmp.difference == 0 and cmp.amounts is not None and cmp.amounts.difference == pytest.approx(0.015)
    assert cmp.as_dict()["amounts"]["more_a"] == 2
