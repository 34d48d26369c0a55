"""cal16: bench/planners.py's reliability check reads a bin whose every trial landed right (Wilson's bound at k = n
is exactly 1)."""

from __future__ import annotations

from benches import load_bench


def _bench():
    return load_bench("planners")


def test_wilson_bounds_are_exact_at_all_and_none():
    b = _bench()
    for n in (10, 20, 70, 350):
        assert b.wilson(n, n)[1] == 1.0
        assert b.wilson(0, n)[0] == 0.0
    lo, hi = b.wilson(29, 30)
    assert 0.8 < lo < hi < 0.995


def test_a_bin_of_all_in_at_a_mean_that_rounds_to_all_reads_inside():
    # 70 trials predicted 0.995 on average (the mean's count rounds to 70): 70/70 is inside
    rows = [r for r in _bench().reliability([(0.995, True)] * 70) if r.startswith("| 0.99")]
    assert len(rows) == 1 and rows[0].split("|")[6].strip() == "yes"


def test_the_exact_count_range_is_the_binomial_one_and_holds_all_in_at_0998():
    b = _bench()
    assert b.count_range([0.5] * 20) == (6, 14)  # Binomial(20, 0.5): P(X <= 5) = 0.0207, P(X <= 6) = 0.0577
    lo, hi = b.count_range([0.998] * 350)
    assert (lo, hi) == (347, 350)  # 0.998**350 = 0.50; P(3 or more out) = 0.034, P(4 or more) = 0.006
    assert b.count_range([0.0] * 5 + [1.0] * 5) == (5, 5)


def test_the_reliability_table_reads_a_miscalibrated_bin_outside_by_the_exact_count():
    rows = [r for r in _bench().reliability([(0.998, True)] * 340 + [(0.998, False)] * 10) if r.startswith("| 0.99")]
    assert len(rows) == 1 and rows[0].split("|")[10].strip() == "NO"
    rows = [r for r in _bench().reliability([(0.998, True)] * 350) if r.startswith("| 0.99")]
    assert rows[0].split("|")[10].strip() == "yes" and rows[0].split("|")[6].strip() == "NO"
