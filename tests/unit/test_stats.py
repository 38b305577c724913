"""The Wilson score interval against published values (Newcombe 1998, Statist. Med. 17:857–872, Table I, method 3:
score interval without continuity correction) and the issue's examples."""

from __future__ import annotations

import pytest

from sim.stats import wilson_interval


@pytest.mark.parametrize(
    "k, n, low, high",
    [
        (10, 10, 0.7225, 1.0),  # issue 8: 10 of 10 is not "1.000 ± 0.000"
        (5, 10, 0.2366, 0.7634),  # issue 8
        (81, 263, 0.2553, 0.3662),  # Newcombe 1998, Table I
        (15, 148, 0.0624, 0.1605),
        (0, 20, 0.0, 0.1611),
        (1, 29, 0.0061, 0.1718),
        (29, 29, 0.8830, 1.0),
    ],
)
def test_wilson_95_known_values(k, n, low, high):
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(low, abs=5e-5) and hi == pytest.approx(high, abs=5e-5)


def test_wilson_rejects_impossible_counts():
    for k, n in ((1, 0), (-1, 5), (6, 5)):
        with pytest.raises(ValueError):
            wilson_interval(k, n)
