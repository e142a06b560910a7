import pytest
from scipy.stats import binomtest

from common.stats import (
    interval,
    mcnemar,
    mcnemar_counts,
    rate,
    trials_needed,
    upper_bound,
    wilson,
)


@pytest.mark.parametrize("k, n", [(98, 100), (5, 5), (0, 5), (96, 100), (13, 14), (1, 1), (0, 73), (50, 100)])
def test_wilson_matches_scipy(k, n):
    ci = binomtest(k, n).proportion_ci(method="wilson")
    assert wilson(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)


def test_wilson_known_values():
    assert wilson(98, 100) == pytest.approx((0.92999, 0.99450), abs=1e-5)
    low, high = wilson(5, 5)
    assert low == pytest.approx(0.5655, abs=1e-4) and high == 1.0


def test_rate_prints_count_percentage_and_interval():
    assert rate(98, 100) == "98/100 = 98.0 % [93.0, 99.4]"
    assert rate(5, 5) == "5/5 = 100.0 % [56.6, 100]"
    assert rate(0, 5) == "0/5 = 0.0 % [0, 43.4]"
    assert interval(96, 100) == "[90.2, 98.4]"


def test_empty_sample_has_no_information():
    assert wilson(0, 0) == (0.0, 1.0)
    assert upper_bound(0, 0) == 1.0
    assert rate(0, 0) == "0/0 = n/a"
    assert interval(0, 0) == ""


@pytest.mark.parametrize("k, n", [(-1, 5), (6, 5), (0, -1)])
def test_impossible_counts_are_rejected(k, n):
    with pytest.raises(ValueError):
        wilson(k, n)
    with pytest.raises(ValueError):
        upper_bound(k, n)


def test_upper_bound_of_zero_wrong():
    assert upper_bound(0, 73) == pytest.approx(0.0402, abs=1e-4)
    assert upper_bound(0, 149) <= 0.02 < upper_bound(0, 148)
    assert trials_needed(0.02) == 149
    assert upper_bound(5, 5) == 1.0


@pytest.mark.parametrize("k, n", [(0, 73), (1, 100), (3, 40), (10, 12)])
def test_upper_bound_matches_scipy_exact_one_sided(k, n):
    ci = binomtest(k, n, alternative="less").proportion_ci(confidence_level=0.95, method="exact")
    assert upper_bound(k, n) == pytest.approx(ci.high, rel=1e-9)


def test_mcnemar_on_hand_made_table():
    # 10 seeds: 6 both succeed, 3 only a, 0 only b, 1 neither. Discordant 3 vs 0:
    # p = 2 * 0.5**3 = 0.25.
    a = [True] * 6 + [True] * 3 + [False]
    b = [True] * 6 + [False] * 3 + [False]
    m = mcnemar(a, b)
    assert (m.only_a, m.only_b, m.both, m.neither) == (3, 0, 6, 1)
    assert m.p_value == pytest.approx(0.25)
    # 8 discordant all one way: p = 2 / 2**8.
    assert mcnemar_counts(8, 0).p_value == pytest.approx(2 / 256)
    assert mcnemar_counts(0, 8).p_value == pytest.approx(2 / 256)
    # 1 vs 9 discordant: 2 * P(X <= 1), X ~ Bin(10, 1/2) = 2 * 11 / 1024.
    assert mcnemar_counts(1, 9).p_value == pytest.approx(22 / 1024)


def test_mcnemar_without_discordant_pairs_is_one():
    assert mcnemar([True, False], [True, False]).p_value == 1.0
    assert mcnemar([], []).p_value == 1.0


def test_mcnemar_needs_paired_outcomes():
    with pytest.raises(ValueError):
        mcnemar([True], [True, False])


def test_upper_bound_table_agrees_with_upper_bound():
    from common.stats import upper_bound_table

    table = upper_bound_table(20)
    for n in range(21):
        for k in range(n + 1):
            assert table[n, k] == pytest.approx(upper_bound(k, n), rel=1e-12)


def test_eval_summary_counts_successes_per_scenario_with_intervals_and_leaves_out_unscored_rows():
    from common.evaluation import success_summary, summary_lines

    runs = [{"scenario": "g1/a", "success": True}, {"scenario": "g1/a", "success": True},
            {"scenario": "g1/b", "success": False}, {"scenario": "g1/b", "success": False, "runner_error": "boom"},
            {"scenario": "g1/b", "success": False, "agent_unavailable": True}]
    s = success_summary(runs)
    assert (s["all"]["successes"], s["all"]["runs"]) == (2, 3)
    assert (s["all"]["runner_errors"], s["all"]["agent_unavailable"]) == (1, 1)
    assert s["all"]["wilson95"] == pytest.approx(list(wilson(2, 3)))
    assert s["scenarios"]["g1/b"]["rate"] == 0.0 and s["scenarios"]["g1/b"]["runs"] == 1
    assert summary_lines(s) == [f"{rate(2, 3)} runs succeeded", f"  g1/a: {rate(2, 2)}", f"  g1/b: {rate(0, 1)}"]
    assert success_summary([])["all"] == {"successes": 0, "runs": 0, "rate": None, "wilson95": [0.0, 1.0],
                                          "runner_errors": 0, "agent_unavailable": 0}
