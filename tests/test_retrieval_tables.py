"""benchmarks/retrieval.py's tables: intervals, goal verdicts and the paired line (no embedder)."""
from benchmarks.retrieval import (
    cell,
    goal_verdict,
    paired_line,
    style_table,
    wrong_bound,
)


def _score(top1, answered, abstained, wrong_in, wrong_all, oos):
    return {"counts": {"top1": top1, "answered_correctly": answered, "abstained_in_scope": abstained,
                       "accepted_wrong_in_scope": wrong_in, "accepted_wrong_all": wrong_all, "oos_rejected": oos},
            "in_scope": top1[1], "out_of_scope": oos[1], "oos_rejected_by_kind_counts": {"nonsense": oos}}


def test_goal_is_met_only_when_the_whole_interval_is_on_its_side():
    assert goal_verdict(100, 100, ">=", 0.95) == "met"  # [96.3, 100]
    assert goal_verdict(99, 100, ">=", 0.95) == "within noise"  # [94.6, 99.8]
    assert goal_verdict(80, 100, ">=", 0.95) == "MISSED"
    assert goal_verdict(20, 99, "<=", 0.05) == "MISSED"
    assert goal_verdict(0, 200, "<=", 0.02) == "met"
    assert goal_verdict(0, 0, "<=", 0.02) == "no data"


def test_cells_carry_counts_intervals_and_the_wrong_answer_bound():
    s = _score([91, 99], [77, 99], [20, 99], [2, 79], [3, 80], [35, 36])
    assert cell(s, "top1") == "91/99 = 91.9 % [84.9, 95.8]"
    assert wrong_bound(s) == "<= 9.4 %"
    assert cell(_score([0, 0], [0, 0], [0, 0], [0, 0], [0, 0], [3, 3]), "top1") == "-"


def test_style_table_prints_the_paired_comparison_of_the_modes():
    two = _score([9, 10], [8, 10], [2, 10], [0, 8], [0, 8], [3, 3])
    one = _score([6, 10], [5, 10], [5, 10], [0, 5], [0, 5], [3, 3])
    two["in_scope_flags"] = {"top1": [True] * 9 + [False], "answered_correctly": [True] * 8 + [False] * 2}
    one["in_scope_flags"] = {"top1": [True] * 6 + [False] * 4, "answered_correctly": [True] * 5 + [False] * 5}
    res = {"two_stage": {"all": two}, "one_stage": {"all": one}}
    assert "top-1: 3 only two-stage, 0 only one-stage, p = 0.25" in paired_line(res)
    text = style_table(res, (), "T")
    assert "| all | two-stage | 10 / 3 | 9/10 = 90.0 % [59.6, 98.2] |" in text and "p = 0.25" in text
