"""Selection rules on a hand-made score table pick exactly the expected rows."""

from __future__ import annotations

import pytest

from sim.errors import InvalidSettings, SimError
from sim.selection import SelectionRule

# index:  0     1     2     3     4     5     6     7
TABLE = [
    {"sa": 0.30, "dbu": 0.95, "dcu": 0.70, "db": 1.0},
    {"sa": 0.10, "dbu": 0.90, "dcu": 0.80, "db": 1.0},
    {"sa": 0.50, "dbu": 0.85, "dcu": 0.99, "db": 0.5},
    {"sa": 0.20, "dbu": 1.00, "dcu": 0.60, "db": 1.0},
    {"sa": 0.40, "dbu": None, "dcu": 0.95, "db": 0.0},  # stopped early: no DbU
    {"sa": 0.00, "dbu": 0.92, "dcu": 0.80, "db": 1.0},  # ties with row 1 on DcU
    {"sa": 0.60, "dbu": 0.10, "dcu": 0.05, "db": 0.0},
    {"sa": 0.25, "dbu": 0.99, "dcu": float("nan"), "db": 1.0},
]


def test_seed_rule_top_by_dcu_among_dbu_at_least_0_9():
    rule = SelectionRule.from_json({"rule": "DcU|DbU>=0.9", "top_n": 30})
    # DbU ≥ 0.9 with a DcU: rows 0, 1, 3, 5 (7 has DcU NaN, 4 has no DbU); by DcU desc, tie 1/5 keeps order.
    assert rule.apply(TABLE) == [1, 5, 0, 3]


def test_top_n_truncates_and_preset_name():
    assert SelectionRule.parse("DcU|DbU>=0.9", top_n=2).apply(TABLE) == [1, 5]
    assert SelectionRule.parse("DcU+DbU", top_n=2).apply(TABLE) == [1, 5]


def test_plain_ordering_by_sa_descending_and_ascending():
    assert SelectionRule.parse("Sa", top_n=3).apply(TABLE) == [6, 2, 4]
    assert SelectionRule.parse("Sa", top_n=3, order="asc").apply(TABLE) == [5, 1, 3]
    assert SelectionRule.parse("sa:asc", top_n=3).apply(TABLE) == [5, 1, 3]


def test_strict_and_upper_bound_filters_compose():
    # 0.9 < DbU < 1.0 and Sa <= 0.3, ordered by DbU descending.
    rule = SelectionRule.parse("DbU|DbU>0.9|dbu<1.0|Sa<=0.3")
    assert rule.apply(TABLE) == [7, 0, 5]
    assert SelectionRule.parse("DbU|DbU>=0.9|DbU<=0.9").apply(TABLE) == [1]


def test_secondary_sort_key_breaks_ties():
    # DcU desc, then DbU desc: rows 1 and 5 tie on DcU 0.80; 5 has the higher DbU.
    assert SelectionRule.parse("DcU,DbU|DbU>=0.9").apply(TABLE) == [5, 1, 0, 3]
    assert SelectionRule.parse("DcU,DbU:asc|DbU>=0.9").apply(TABLE) == [1, 5, 0, 3]


def test_rows_may_be_objects_with_to_json():
    class Scores:
        def __init__(self, d):
            self.d = d

        def to_json(self):
            return {k.upper(): v for k, v in self.d.items()}

    assert SelectionRule.parse("DcU|DbU>=0.9").apply([Scores(r) for r in TABLE]) == [1, 5, 0, 3]


def test_empty_table_and_nothing_passing():
    assert SelectionRule.parse("DcU|DbU>=0.9").apply([]) == []
    assert SelectionRule.parse("DcU|DbU>1.5").apply(TABLE) == []


@pytest.mark.parametrize(
    "text", ["", "DcU|", "DcU|DbU=>0.9", "DcU|DbU>=high", "Dc U", "|DbU>=0.9", "DcU:up", "DcU|DbU>=0.9|"]
)
def test_parse_errors_are_clear_sim_errors(text):
    with pytest.raises(SimError) as info:
        SelectionRule.parse(text)
    assert isinstance(info.value, InvalidSettings)
    assert "selection" in str(info.value)


def test_unknown_measure_and_bad_settings():
    with pytest.raises(InvalidSettings, match="dxu"):
        SelectionRule.parse("DxU|DbU>=0.9").apply(TABLE)
    with pytest.raises(InvalidSettings, match="top_n"):
        SelectionRule.parse("DcU", top_n=0)
    with pytest.raises(InvalidSettings, match="unknown fields"):
        SelectionRule.from_json({"rule": "DcU", "topn": 3})
