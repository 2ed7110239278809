"""tinyrl.stats against numbers worked out by hand here, and the t quantile against a printed table."""

import math

import pytest

from tinyrl import stats

# t_{0.975, df} for df = 1 … 30, as printed (3 decimals) in NIST/SEMATECH e-Handbook of Statistical
# Methods, section 1.3.6.7.2, "Critical values of the Student's t distribution", column 0.975.
NIST_T_975 = [12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145,
              2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048,
              2.045, 2.042]


def test_mean_std_and_standard_error_of_five_seeds_by_hand():
    """x = 1, 2, 3, 4, 5:  x̄ = 15 / 5 = 3;  deviations −2, −1, 0, 1, 2;  squares sum to 4 + 1 + 0 + 1 + 4 = 10;
    s² = 10 / (5 − 1) = 2.5 (n − 1, not n: 10 / 5 = 2 would be the population variance);
    SE = s / √5 = √(2.5 / 5) = √0.5."""
    values = [1, 2, 3, 4, 5]
    assert stats.mean(values) == 3.0
    assert stats.sample_std(values) == pytest.approx(math.sqrt(2.5), rel=1e-12)
    assert stats.standard_error(values) == pytest.approx(math.sqrt(0.5), rel=1e-12)


def test_the_95_interval_uses_student_t_below_30_seeds():
    """Five seeds: 4 degrees of freedom, t_{0.975, 4} = 2.776, half-width 2.776 · √0.5 ≈ 1.963
    (±1.96 SE would give only 1.386 and cover about 88 %, not 95 %)."""
    interval = stats.interval95([1, 2, 3, 4, 5])
    half = 2.776 * math.sqrt(0.5)
    assert interval.method == "student-t" and interval.n == 5
    assert interval.multiplier == pytest.approx(2.776, abs=5e-4)
    # the table's 2.776 is rounded to 3 decimals: the half-width agrees to 0.0005 · √0.5 ≈ 0.00035
    assert interval.half_width == pytest.approx(half, abs=4e-4), (interval.half_width, half)
    assert (interval.low, interval.high) == pytest.approx((3 - half, 3 + half), abs=4e-4)
    assert interval.label == "95 % CI, Student t, n = 5"
    # two seeds: t_{0.975, 1} = 12.706; x = 0, 2: x̄ = 1, s = √((1 + 1) / 1) = √2, SE = √2 / √2 = 1
    two = stats.interval95([0.0, 2.0])
    assert two.se == pytest.approx(1.0) and two.half_width == pytest.approx(12.706, abs=5e-4)
    assert stats.t_two_sided(1.96, 4) == pytest.approx(0.878, abs=1e-3)      # the 88 % above


def test_the_95_interval_uses_196_se_from_30_seeds_on():
    """40 seeds, 20 at 0 and 20 at 2: x̄ = 1, every deviation ±1, Σ = 40, s² = 40 / 39,
    SE = √(40 / 39 / 40) = √(1 / 39) ≈ 0.16013, half-width 1.96 · SE ≈ 0.31385."""
    values = [0.0, 2.0] * 20
    interval = stats.interval95(values)
    assert interval.method == "normal" and interval.multiplier == 1.96
    assert interval.se == pytest.approx(math.sqrt(1 / 39), rel=1e-12)
    assert interval.half_width == pytest.approx(1.96 * math.sqrt(1 / 39), rel=1e-12)
    assert interval.label == "95 % CI, ±1.96 SE, n = 40"
    assert stats.interval95([1.0] * 29).method == "student-t"                 # 29 seeds: still t


def test_one_seed_has_no_interval():
    interval = stats.interval95([7.0])
    assert interval.mean == 7.0 and interval.method == "none" and math.isnan(interval.half_width)
    assert interval.label == "n = 1: no interval"
    assert math.isnan(stats.sample_std([7.0]))
    with pytest.raises(ValueError, match="no values"):
        stats.mean([])


def test_t_quantile_matches_the_printed_table():
    ours = [round(stats.t_quantile(0.975, df), 3) for df in range(1, 31)]
    mismatches = [(df, mine, theirs) for df, mine, theirs in zip(range(1, 31), ours, NIST_T_975) if mine != theirs]
    assert not mismatches, f"(df, ours, NIST): {mismatches}"
    # other columns of the same table: t_{0.95, 10} = 1.812, t_{0.995, 3} = 5.841, t_{0.975, 100} = 1.984
    assert stats.t_quantile(0.95, 10) == pytest.approx(1.812, abs=5e-4)
    assert stats.t_quantile(0.995, 3) == pytest.approx(5.841, abs=5e-4)
    assert stats.t_quantile(0.975, 100) == pytest.approx(1.984, abs=5e-4)


def test_t_two_sided_closed_forms():
    """ν = 1 is the Cauchy distribution: P(|T| < 1) = 2 arctan(1) / π = 1/2.  ν = 2: A(t) = t / √(2 + t²),
    so A(√2) = √2 / 2."""
    assert stats.t_two_sided(1.0, 1) == pytest.approx(0.5, rel=1e-12)
    assert stats.t_two_sided(math.sqrt(2), 2) == pytest.approx(math.sqrt(2) / 2, rel=1e-12)
    assert stats.t_two_sided(0.0, 7) == 0.0
