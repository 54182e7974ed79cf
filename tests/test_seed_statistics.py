"""The 95 % interval over seeds against scipy (exact Welch) and by its coverage on random samples."""

import numpy as np
import pytest

from train.evaluation.seed_statistics import t_quantile_975, verdict, welch_interval


def scipy_stats():
    """scipy's statistics, installed with evo (the test-time reference); the tests that compare with it skip
    without it."""
    return pytest.importorskip("scipy.stats")


def test_t_quantiles_match_scipy():
    stats = scipy_stats()
    for df in range(1, 31):
        assert t_quantile_975(df) == pytest.approx(stats.t.ppf(0.975, df), abs=6e-4), df
        assert t_quantile_975(df + 0.7) == t_quantile_975(df)  # rounded down: never narrower than exact
    for df in (31, 40, 60, 120, 1000):
        assert t_quantile_975(df) == pytest.approx(stats.t.ppf(0.975, df), abs=1e-3), df
    with pytest.raises(ValueError):
        t_quantile_975(0.5)


def test_welch_interval_matches_scipy_at_integer_degrees_of_freedom():
    """Groups of equal size and spread give Welch an integer df (2 n - 2): the interval is scipy's."""
    stats = scipy_stats()
    rng = np.random.default_rng(0)
    for n in (2, 3, 5, 8):
        a = rng.normal(0.0, 1.0, n)
        b = rng.normal(0.5, 1.0, n)
        b = b.mean() + (b - b.mean()) * a.std() / b.std()  # the same spread: df = 2 n - 2 exactly
        got = welch_interval(a, b)
        assert got["df"] == pytest.approx(2 * n - 2)
        low, high = stats.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
        assert got["low"] == pytest.approx(low, abs=2e-3) and got["high"] == pytest.approx(high, abs=2e-3)
        assert got["difference"] == pytest.approx(a.mean() - b.mean()) and got["n"] == (n, n)


def test_welch_interval_covers_the_true_difference_95_percent_of_the_time():
    rng = np.random.default_rng(1)
    hits = 0
    trials = 4000
    for _ in range(trials):
        a = rng.normal(1.0, 0.5, 3)
        b = rng.normal(0.2, 2.0, 5)  # unequal sizes and variances, Welch's case
        i = welch_interval(a, b)
        hits += i["low"] <= 0.8 <= i["high"]
    assert 0.94 <= hits / trials <= 0.985  # rounding df down makes it a little conservative


def test_verdicts():
    lower = dict(low=-0.03, high=-0.01)
    assert verdict(lower, lower_is_better=True) == "holds"
    assert verdict(lower, lower_is_better=False) == "does not hold"
    assert verdict(dict(low=-0.01, high=0.02), lower_is_better=True) == "inconclusive"
    assert verdict(None, lower_is_better=True) == "inconclusive"
    assert welch_interval([0.1], [0.2, 0.3]) is None
    same = welch_interval([0.2, 0.2], [0.2, 0.2])
    assert same["low"] == same["high"] == 0.0 and verdict(same, True) == "inconclusive"
