"""Statistics over training seeds: the 95 % interval of the difference of two groups' means (Welch's, unequal
variances) and the verdict it gives a claim."""

import math

import numpy as np

# the 0.975 quantile of Student's t with 1 ... 30 degrees of freedom (two-sided 95 %), as any statistics table
# gives it to three decimals
T975 = (
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
    2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
    2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
)  # fmt: skip
Z975 = 1.959964  # the normal distribution's 0.975 quantile


def t_quantile_975(df: float) -> float:
    """Student's t 0.975 quantile at ``df`` degrees of freedom: from the table, with ``df`` rounded down (a
    wider, conservative interval) up to 30; above, the Cornish-Fisher expansion (within 0.001 of the exact
    quantile there)."""
    if not df >= 1:
        raise ValueError(f"degrees of freedom must be at least 1, got {df}")
    if df < 31:
        return T975[int(math.floor(df)) - 1]
    z = Z975
    return z + (z**3 + z) / (4 * df) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * df**2)


def welch_interval(better, other) -> dict | None:
    """The 95 % interval of mean(better) - mean(other), the values one per seed (metric units), with Welch's
    degrees of freedom; None where a group has fewer than two values (no spread to measure)."""
    a, b = np.asarray(better, dtype=np.float64), np.asarray(other, dtype=np.float64)
    if len(a) < 2 or len(b) < 2:
        return None
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    diff = float(a.mean() - b.mean())
    se = math.sqrt(va + vb)
    if se == 0.0:
        return dict(difference=diff, low=diff, high=diff, df=None, n=(len(a), len(b)))
    df = (va + vb) ** 2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1))
    half = t_quantile_975(df) * se
    return dict(difference=diff, low=diff - half, high=diff + half, df=float(df), n=(len(a), len(b)))


def verdict(interval: dict | None, lower_is_better: bool) -> str:
    """A claim that one group is better than another on one metric: holds where the whole interval of the
    difference lies on the better side of zero, does not hold where it lies on the other side, inconclusive
    where it contains zero or where there is no interval (fewer than two seeds in a group)."""
    if interval is None:
        return "inconclusive"
    low, high = (interval["low"], interval["high"]) if lower_is_better else (-interval["high"], -interval["low"])
    if high < 0:
        return "holds"
    if low > 0:
        return "does not hold"
    return "inconclusive"
