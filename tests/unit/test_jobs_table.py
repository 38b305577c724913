"""``graspset jobs`` stays readable at 80 columns: nothing truncated ("succe…"), every line ≤ 80 characters."""

from __future__ import annotations

import io
from datetime import UTC, datetime
from types import SimpleNamespace

from rich.console import Console

from service.cli.jobs import print_jobs_table


def _row(status: str, hand: str) -> SimpleNamespace:
    counts = SimpleNamespace(candidates_done=1000, candidates_planned=1000)
    return SimpleNamespace(
        id="6d38dfcc33084bf882770d5aca734a8a",
        status=status,
        object_id=123,
        hand=hand,
        counts=counts,
        trials_done=101000,
        trials_per_s=6.4,
        grasp_set_id=4567,
        created_at=datetime(2026, 12, 16, 11, 54, tzinfo=UTC),
    )


def test_jobs_table_fits_80_columns() -> None:
    rows = [_row(s, h) for s in ("succeeded", "canceled", "running") for h in ("barrett", "parallel_jaw")]
    out = io.StringIO()
    print_jobs_table(
        rows,
        "sqlite:////home/someone/project/graspset-data/graspset.db",
        console=Console(file=out, width=80, color_system=None),
    )
    text = out.getvalue()
    assert "…" not in text
    assert all(len(line) <= 80 for line in text.splitlines())
    for word in ("succeeded", "canceled", "parallel_jaw", "6d38dfcc", "1000/1000", "101000", "12-16 11:54"):
        assert word in text, word


def test_wide_table_has_full_ids() -> None:
    out = io.StringIO()
    print_jobs_table(
        [_row("succeeded", "barrett")], "db", wide=True, console=Console(file=out, width=200, color_system=None)
    )
    assert "6d38dfcc33084bf882770d5aca734a8a" in out.getvalue() and "6.4" in out.getvalue()
