"""The abstention calibration's acceptance rule on synthetic observations (no embedder)."""
import logging

import pytest

from rag.calibration import Observation, calibrate


def _obs(scores_correct, scores_out_of_scope):
    good = [Observation(s1=s, m1=0.5, s2=0.9, m2=0.5, in_scope=True, correct=True,
                        impedance_correct=True, gripper_correct=True) for s in scores_correct]
    bad = [Observation(s1=s, m1=0.5, s2=0.9, m2=0.5, in_scope=False, correct=False,
                       impedance_correct=False, gripper_correct=False) for s in scores_out_of_scope]
    return good + bad


def _spread(n, low, high):
    return [low + (high - low) * i / (n - 1) for i in range(n)]


def test_enough_clean_acceptances_certify_the_target():
    fit = calibrate(_obs(_spread(200, 0.6, 0.9), _spread(10, 0.3, 0.4)))
    c = fit["calibration"]
    assert c["certified"] and (c["accepted"], c["accepted_wrong"]) == (200, 0)
    assert c["accepted_wrong_upper_bound"] <= 0.02
    assert 0.4 < fit["impedance_min_score"] < 0.6


def test_certified_rule_admits_a_wrong_answer_the_bound_allows():
    # One out-of-scope query above every in-scope one: 1 wrong in 401 accepted has an exact
    # 95 % upper bound of 1.2 %, so accepting all is certified.
    c = calibrate(_obs(_spread(400, 0.5, 0.9), [0.95]))["calibration"]
    assert c["certified"] and (c["accepted"], c["accepted_wrong"]) == (401, 1)


def test_too_few_acceptances_are_reported_uncertified_and_logged(caplog):
    with caplog.at_level(logging.WARNING, logger="rag.calibration"):
        fit = calibrate(_obs(_spread(50, 0.6, 0.9), _spread(5, 0.3, 0.4)), name="synthetic")
    c = fit["calibration"]
    assert not c["certified"] and (c["accepted"], c["accepted_wrong"]) == (50, 0)
    assert c["accepted_wrong_upper_bound"] == pytest.approx(0.0582, abs=1e-4)
    assert c["accepted_needed"] == 149
    assert "not certifiable" in caplog.text and "synthetic" in caplog.text


def test_uncertified_fit_prefers_the_lowest_bound_over_a_wrong_answer():
    # 20 correct above one wrong above 20 correct: 1 wrong in 41 (bound 11.1 %) beats 0 in 20
    # (13.9 %); with 5 correct below the wrong one instead, 1 in 26 (17.0 %) does not.
    c = calibrate(_obs(_spread(20, 0.8, 0.9) + _spread(20, 0.5, 0.6), [0.7]))["calibration"]
    assert (c["accepted"], c["accepted_wrong"]) == (41, 1)
    c = calibrate(_obs(_spread(20, 0.8, 0.9) + _spread(5, 0.5, 0.6), [0.7]))["calibration"]
    assert (c["accepted"], c["accepted_wrong"]) == (20, 0)
