"""The DbU–DcU scatter of all candidates with selected sets marked (seed Fig. 13) and the early-termination funnel
(seed Fig. 15: how many candidates stopped after the nominal trial, after the first 10 perturbed trials, and how many
ran all N).

Rows are per-candidate method scores as written by ``graspset methods --json`` / ``MethodScores.to_json()``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..selection import SelectionRule
from .plotting import new_figure, save_figure, write_json

#: The seed's comparison (Section VI, Figs. 12–13): the existing method, its uncertainty variant, and DcU+DbU.
DEFAULT_SELECTIONS: dict[str, dict] = {
    "Sa": {"rule": "Sa", "top_n": 30},
    "SaU": {"rule": "SaU", "top_n": 30},
    "DcU+DbU": {"rule": "DcU|DbU>=0.9", "top_n": 30},
}
_MARKERS = {"Sa": ("o", "#1f5fbf", "none"), "SaU": ("s", "#2a9d3a", "none"), "DcU+DbU": ("o", "#d62728", "#d62728")}


def _value(row: Mapping[str, Any], key: str) -> float:
    v = row.get(key)
    return float("nan") if v is None else float(v)


def select_sets(
    rows: Sequence[Mapping[str, Any]], selections: Mapping[str, Mapping] = DEFAULT_SELECTIONS
) -> dict[str, list[int]]:
    """Apply each named selection rule; rules whose measures no row has are skipped (e.g. SaU not computed)."""
    out = {}
    for name, spec in selections.items():
        rule = SelectionRule.from_json(spec)
        if rows and not all(any(r.get(m) is not None for r in rows) for m in rule.measures):
            continue
        out[name] = rule.apply(rows)
    return out


def compare_sets(rows: Sequence[Mapping[str, Any]], sets: Mapping[str, Sequence[int]]) -> dict:
    """Per set: size, mean DbU and DcU of its members, how many have DbU < 0.4; pairwise overlaps (members shared)."""
    summary: dict = {"sets": {}, "overlap": {}}
    for name, idx in sets.items():
        dbu = np.array([_value(rows[i], "dbu") for i in idx])
        dcu = np.array([_value(rows[i], "dcu") for i in idx])
        summary["sets"][name] = {
            "indices": list(map(int, idx)),
            "size": len(idx),
            "mean_dbu": None if len(idx) == 0 or np.all(np.isnan(dbu)) else float(np.nanmean(dbu)),
            "mean_dcu": None if len(idx) == 0 or np.all(np.isnan(dcu)) else float(np.nanmean(dcu)),
            "n_dbu_below_0_4": int(np.sum(dbu < 0.4)),
            "n_dbu_missing": int(np.sum(np.isnan(dbu))),
        }
    names = list(sets)
    for a_i, a in enumerate(names):
        for b in names[a_i + 1 :]:
            summary["overlap"][f"{a}/{b}"] = len(set(sets[a]) & set(sets[b]))
    return summary


def funnel(rows: Sequence[Mapping[str, Any]]) -> dict:
    """Early-termination counts (seed Section VI) and the trial saving.

    ``stopped_early`` is None (ran every trial), ``"nominal"`` (the unperturbed trial failed), ``"stage2"`` (the first
    perturbed trials averaged below the threshold) or ``"infeasible"`` (the pre-grasp starts in collision).
    """
    counts: dict[str, Any] = {
        "candidates": len(rows),
        "nominal": 0,
        "stage2": 0,
        "infeasible": 0,
        "ran_all": 0,
        "other": 0,
    }
    for r in rows:
        reason = r.get("stopped_early")
        key = "ran_all" if reason is None else reason if reason in ("nominal", "stage2", "infeasible") else "other"
        counts[key] += 1
    trials = [int(r.get("trials_run") or 0) for r in rows]
    full = max(trials) if trials else 0
    counts["trials_run"] = int(sum(trials))
    counts["trials_if_no_termination"] = int(full * len(rows))
    counts["saving"] = None if not full else 1.0 - sum(trials) / (full * len(rows))
    return counts


def plot_scatter(rows: Sequence[Mapping[str, Any]], sets: Mapping[str, Sequence[int]], path: str | Path) -> Path:
    """DbU (x) vs DcU (y) of every candidate that has both, with the selected sets overlaid."""
    fig, ax = new_figure(6.0, 5.0)
    x = np.array([_value(r, "dbu") for r in rows])
    y = np.array([_value(r, "dcu") for r in rows])
    ok = ~(np.isnan(x) | np.isnan(y))
    ax.scatter(x[ok], y[ok], s=8, c="#888888", alpha=0.6, label=f"candidates ({int(ok.sum())})")
    for name, idx in sets.items():
        idx = [i for i in idx if ok[i]]
        marker, edge, face = _MARKERS.get(name, ("^", "#9467bd", "none"))
        ax.scatter(
            x[idx],
            y[idx],
            s=46,
            marker=marker,
            facecolors=face,
            edgecolors=edge,
            linewidths=1.3,
            label=f"top {len(idx)} by {name}",
        )
    ax.set_xlabel("DbU (simulated success, Measure B + uncertainty)")
    ax.set_ylabel("DcU (pose deviation score, Measure C + uncertainty)")
    ax.set_xlim(-0.03, 1.03)
    ax.set_ylim(-0.03, 1.03)
    ax.legend(loc="upper left", fontsize=8, framealpha=0.6)
    return save_figure(fig, path)


def plot_funnel(counts: Mapping[str, Any], path: str | Path, stage2_samples: int = 10) -> Path:
    """Bars: candidates, dropped after the nominal trial, dropped after the first ``stage2_samples``, ran all."""
    fig, ax = new_figure(6.0, 3.6)
    labels = [
        "candidates",
        "stopped after 1\n(nominal failed)",
        f"stopped after {stage2_samples}\n(mean < threshold)",
        "ran all N",
        "infeasible",
    ]
    values = [counts["candidates"], counts["nominal"], counts["stage2"], counts["ran_all"], counts["infeasible"]]
    bars = ax.bar(range(len(values)), values, color=["#777777", "#2ca02c", "#e377c2", "#1f77b4", "#bbbbbb"])
    for b, v in zip(bars, values):
        ax.text(b.get_x() + b.get_width() / 2, b.get_height(), str(v), ha="center", va="bottom", fontsize=9)
    ax.set_xticks(range(len(values)), labels, fontsize=8)
    ax.set_ylabel("candidates")
    saving = counts.get("saving")
    ax.set_title("early termination" + ("" if saving is None else f": {100 * saving:.0f} % of trials saved"))
    return save_figure(fig, path)


def run_scatter(
    rows: Sequence[Mapping[str, Any]],
    out_dir: str | Path,
    selections: Mapping[str, Mapping] = DEFAULT_SELECTIONS,
    stage2_samples: int = 10,
) -> dict:
    """Write ``scatter.json``, ``scatter.png`` and ``funnel.png`` to ``out_dir``; return the summary."""
    out = Path(out_dir)
    sets = select_sets(rows, selections)
    summary = {
        "selections": {k: dict(v) for k, v in selections.items() if k in sets},
        **compare_sets(rows, sets),
        "funnel": funnel(rows),
    }
    write_json(summary, out / "scatter.json")
    plot_scatter(rows, sets, out / "scatter.png")
    plot_funnel(summary["funnel"], out / "funnel.png", stage2_samples=stage2_samples)
    return summary
