"""How well each method's scores predict measured grasp success rates (seed Fig. 6, Section V-A).

Input: per grasp, the eight methods' scores (rows as written by ``graspset methods --json``) and a CSV of measured
success rates ``grasp_index,success_rate`` (rates in [0, 1]). Output per method: the Pearson correlation
coefficient (None when either side has zero spread, as the seed's "Mug (Db)"). Beyond the seed, DbU read as a
success probability is scored with the ROC AUC (a grasp counts as a success when its measured rate is ≥
``success_threshold``, default 0.5) and the Brier score ``mean((DbU − measured rate)²)``.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.stats import pearsonr, rankdata

from ..errors import InvalidSettings
from .plotting import new_figure, save_figure, write_json

METHOD_KEYS = ("sa", "sau", "da", "dau", "db", "dbu", "dc", "dcu")
METHOD_LABELS = {"sa": "Sa", "sau": "SaU", "da": "Da", "dau": "DaU", "db": "Db", "dbu": "DbU", "dc": "Dc", "dcu": "DcU"}


def read_success_csv(path: str | Path) -> dict[int, float]:
    """``{grasp_index: success_rate}`` from a CSV with header ``grasp_index,success_rate``."""
    out: dict[int, float] = {}
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        if reader.fieldnames is None or not {"grasp_index", "success_rate"} <= set(reader.fieldnames):
            raise InvalidSettings(f"{path}: expected a CSV header 'grasp_index,success_rate'")
        for line_no, row in enumerate(reader, start=2):
            try:
                i, rate = int(row["grasp_index"]), float(row["success_rate"])
            except (TypeError, ValueError):
                raise InvalidSettings(f"{path}:{line_no}: cannot read {row!r}") from None
            if not 0.0 <= rate <= 1.0:
                raise InvalidSettings(f"{path}:{line_no}: success_rate {rate} is outside [0, 1]")
            out[i] = rate
    if not out:
        raise InvalidSettings(f"{path}: no rows")
    return out


def pearson_or_none(x: Sequence[float], y: Sequence[float]) -> float | None:
    """Pearson r of two equal-length samples; None with fewer than 3 pairs or zero spread on either side."""
    xs, ys = np.asarray(x, float), np.asarray(y, float)
    if len(xs) < 3 or np.ptp(xs) == 0 or np.ptp(ys) == 0:
        return None
    return float(pearsonr(xs, ys).statistic)


def roc_auc(scores: npt.ArrayLike, labels: npt.ArrayLike) -> float | None:
    """Area under the ROC curve (ties count ½), by the Mann–Whitney rank formula; None without both classes."""
    s = np.asarray(scores, float)
    y = np.asarray(labels, bool)
    n_pos, n_neg = int(y.sum()), int((~y).sum())
    if n_pos == 0 or n_neg == 0:
        return None
    ranks = rankdata(s)
    return float((ranks[y].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def brier(probabilities: npt.ArrayLike, outcomes: npt.ArrayLike) -> float:
    """Mean squared difference between predicted success probabilities and observed rates (0 = perfect)."""
    p, o = np.asarray(probabilities, float), np.asarray(outcomes, float)
    return float(np.mean((p - o) ** 2))


def correlate(
    rows: Sequence[Mapping[str, Any]],
    measured: Mapping[int, float],
    *,
    success_threshold: float = 0.5,
    index_key: str = "grasp_index",
) -> dict:
    """Correlation summary of the methods in ``rows`` against ``measured`` rates.

    ``rows[k]`` belongs to grasp ``rows[k][index_key]`` if present, else to grasp ``k``. Only grasps present in both
    are used; a method missing (None) for some grasp is evaluated on the grasps that have it.
    """
    by_index = {int(r.get(index_key, k)): r for k, r in enumerate(rows)}
    common = sorted(set(by_index) & set(measured))
    if not common:
        raise InvalidSettings("no grasp index appears in both the scores and the measured success rates")
    methods: dict[str, dict] = {}
    for key in METHOD_KEYS:
        pairs = [
            (float(by_index[i][key]), measured[i])
            for i in common
            if by_index[i].get(key) is not None and np.isfinite(float(by_index[i][key]))
        ]
        if not pairs:
            continue
        x, y = zip(*pairs)
        methods[key] = {"n": len(pairs), "pearson_r": pearson_or_none(x, y)}
    summary: dict = {"n_grasps": len(common), "success_threshold": success_threshold, "methods": methods}
    if "dbu" in methods:
        pairs = [(float(by_index[i]["dbu"]), measured[i]) for i in common if by_index[i].get("dbu") is not None]
        p, o = map(np.asarray, zip(*pairs))
        summary["dbu_as_probability"] = {
            "n": len(p),
            "roc_auc": roc_auc(p, o >= success_threshold),
            "brier": brier(p, o),
        }
    return summary


def plot_correlation(summary: dict, path: str | Path) -> Path:
    """Bar chart of Pearson r per method (missing bars where r is undefined), like the seed's Fig. 6 (left)."""
    fig, ax = new_figure(6.4, 3.6)
    keys = [k for k in METHOD_KEYS if k in summary["methods"]]
    values = [summary["methods"][k]["pearson_r"] for k in keys]
    ax.bar(
        range(len(keys)),
        [0 if v is None else v for v in values],
        color=["#bbbbbb" if v is None else "#3b6ea5" for v in values],
    )
    ax.set_xticks(range(len(keys)), [METHOD_LABELS[k] for k in keys])
    ax.set_ylim(-1, 1)
    ax.axhline(0, color="k", lw=0.6)
    ax.set_ylabel("Pearson r vs measured success")
    ax.set_title(f"{summary['n_grasps']} grasps")
    return save_figure(fig, path)


def run_correlate(
    rows: Sequence[Mapping[str, Any]],
    measured: Mapping[int, float],
    out_dir: str | Path,
    success_threshold: float = 0.5,
) -> dict:
    """Write ``correlation.json`` and ``correlation.png`` to ``out_dir``; return the summary."""
    out = Path(out_dir)
    summary = correlate(rows, measured, success_threshold=success_threshold)
    write_json(summary, out / "correlation.json")
    plot_correlation(summary, out / "correlation.png")
    return summary
