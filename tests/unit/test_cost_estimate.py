"""``graspset generate``'s cost estimate: worst-case trials × measured s/trial / workers, in words."""

from __future__ import annotations

from service.cli.jobs import CONFIRM_ABOVE_S, CostEstimate, _duration


def test_worst_case_is_trials_times_rate_over_workers() -> None:
    est = CostEstimate(n_candidates=1000, n_samples=100, workers=2, s_per_trial=0.5, measured_trials=3)
    assert est.worst_trials == 1000 * 101
    assert est.worst_s == 1000 * 101 * 0.5 / 2
    assert est.worst_s > CONFIRM_ABOVE_S  # the paper's full job asks before it starts
    text = est.describe()
    assert "101000 trials at most" in text and "0.50 s per trial" in text and "2 workers" in text
    assert "7.0 h" in text


def test_unmeasured_rate_still_gives_the_trial_count() -> None:
    est = CostEstimate(n_candidates=20, n_samples=5, workers=1, s_per_trial=None, measured_trials=0)
    assert est.worst_s is None and "120 trials at most" in est.describe()


def test_duration_words() -> None:
    assert _duration(45) == "45 s" and _duration(720) == "12 min" and _duration(3 * 3600 + 720) == "3.2 h"
