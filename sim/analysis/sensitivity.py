"""Sensitivity of DaU / DbU / DcU to the uncertainty model and the closing settings (seed Figs. 8 and 9, V-B).

Uncertainty settings: the seed's nine pairs (e_p, e_R) ∈ {5, 10, 15 mm} × {5, 10, 15°}, numbered 1–9 with e_p the
outer loop (setting 1 = (5 mm, 5°), the Section V-A default; 2 = (5 mm, 10°); …; 9 = (15 mm, 15°)).
Closing variants (Fig. 9): the base trial settings, break-away toggled, and — when the base settings have target
joint angles — the fingers allowed to close up to their joint limits instead. Every grasp is scored in every
(variant, setting) cell with all N perturbed trials (no early termination, as in the seed's analysis). With
measured success rates, each cell also gets the Pearson correlation of each method with them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..evaluation import EvaluationPolicy
from ..methods import evaluate_candidate
from .correlation import pearson_or_none
from .plotting import new_figure, save_figure, write_json

#: Seed Fig. 8: {5, 10, 15 mm} × {5, 10, 15°}, e_p outer.
UNCERTAINTY_SETTINGS: tuple[tuple[float, float], ...] = tuple(
    (p, r) for p in (5.0, 10.0, 15.0) for r in (5.0, 10.0, 15.0)
)
SENSITIVITY_METHODS = frozenset({"dau", "dbu", "dcu"})


def closing_variants(base) -> dict:
    """The Fig. 9 rows: ``{"base": s, "breakaway_on"/"breakaway_off": toggled, ["joint_limits": no targets]}``."""
    variants = {"base": base}
    toggled = dataclasses.replace(base, breakaway=not base.breakaway)
    variants["breakaway_on" if toggled.breakaway else "breakaway_off"] = toggled
    if base.target_joints or getattr(base, "use_grasp_targets", False):  # closing to the joint limits instead
        variants["joint_limits"] = dataclasses.replace(base, target_joints=(), use_grasp_targets=False)
    return variants


def run_sensitivity(
    obj,
    hand,
    grasps: Sequence,
    out_dir: str | Path,
    *,
    settings,
    samples: int = 100,
    seed: int = 0,
    measured: Mapping[int, float] | None = None,
    grasp_indices: Sequence[int] | None = None,
    uncertainty: Sequence[tuple[float, float]] = UNCERTAINTY_SETTINGS,
    variants: Mapping[str, object] | None = None,
    trial_fn=None,
) -> dict:
    """Score every grasp in every cell; write ``sensitivity.json`` and ``sensitivity.png``; return the summary.

    Grasp g in every cell uses ``default_rng([seed, g])``, so cells differ only by their settings (common random
    numbers). Cost: ``len(variants) × len(uncertainty) × len(grasps) × (samples + 1)`` dynamic trials.
    """
    indices = list(range(len(grasps))) if grasp_indices is None else list(grasp_indices)
    variants = dict(closing_variants(settings) if variants is None else variants)
    summary: dict = {
        "samples": samples,
        "seed": seed,
        "uncertainty_settings": [list(u) for u in uncertainty],
        "variants": list(variants),
        "cells": [],
    }
    for vname, vsettings in variants.items():
        for number, (ep_mm, er_deg) in enumerate(uncertainty, start=1):
            policy = EvaluationPolicy(
                n_samples=samples,
                e_p_m=ep_mm / 1000.0,
                e_r_rad=math.radians(er_deg),
                prefilter=False,
                early_termination=False,
                keep_trials=False,
            )
            rows: list[dict[str, Any]] = []
            for gi, grasp in zip(indices, grasps):
                s = evaluate_candidate(
                    obj,
                    hand,
                    grasp,
                    settings=vsettings,
                    policy=policy,
                    rng=np.random.default_rng([int(seed), int(gi)]),
                    methods=SENSITIVITY_METHODS,
                    trial_fn=trial_fn,
                )
                rows.append({"grasp_index": gi, "dau": s.dau, "dbu": s.dbu, "dcu": s.dcu})
            cell: dict[str, Any] = {
                "variant": vname,
                "setting": number,
                "e_p_mm": ep_mm,
                "e_r_deg": er_deg,
                "scores": rows,
            }
            if measured:
                cell["pearson_r"] = {}
                for m in sorted(SENSITIVITY_METHODS):
                    pairs = [
                        (r[m], measured[r["grasp_index"]])
                        for r in rows
                        if r[m] is not None and r["grasp_index"] in measured
                    ]
                    cell["pearson_r"][m] = pearson_or_none(*zip(*pairs)) if len(pairs) >= 3 else None
            summary["cells"].append(cell)
    out = Path(out_dir)
    write_json(summary, out / "sensitivity.json")
    plot_sensitivity(summary, out / "sensitivity.png")
    return summary


def plot_sensitivity(summary: dict, path: str | Path) -> Path:
    """One row per closing variant; per method a cluster of nine bars (the uncertainty settings).

    Bars are the Pearson r with the measured rates when present (Figs. 8–9), else the mean score over the grasps.
    """
    variants = summary["variants"]
    with_r = any("pearson_r" in c for c in summary["cells"])
    fig, _ = new_figure(8.0, 2.4 * len(variants) + 0.6)
    fig.clf()
    axes = np.atleast_1d(fig.subplots(len(variants), 1, sharex=True))
    colors = {"dau": "#1f77b4", "dbu": "#d62728", "dcu": "#c51b8a"}
    n_set = len(summary["uncertainty_settings"])
    for ax, vname in zip(axes, variants):
        cells = sorted((c for c in summary["cells"] if c["variant"] == vname), key=lambda c: c["setting"])
        for mi, m in enumerate(("dau", "dbu", "dcu")):
            vals = []
            for c in cells:
                if with_r:
                    v = (c.get("pearson_r") or {}).get(m)
                else:
                    xs = [r[m] for r in c["scores"] if r[m] is not None]
                    v = float(np.mean(xs)) if xs else None
                vals.append(np.nan if v is None else v)
            x = mi * (n_set + 2) + np.arange(len(vals))
            ax.bar(x, vals, color=colors[m], label=m.replace("u", "U").capitalize() if ax is axes[0] else None)
        ax.set_ylabel(f"{vname}\n" + ("Pearson r" if with_r else "mean score"), fontsize=8)
        ax.set_ylim(-1 if with_r else 0, 1)
        ax.axhline(0, color="k", lw=0.5)
    axes[-1].set_xticks([mi * (n_set + 2) + (n_set - 1) / 2 for mi in range(3)], ["DaU", "DbU", "DcU"])
    axes[0].set_title(
        "bars within a cluster: uncertainty settings 1–9 (e_p ∈ 5/10/15 mm outer, e_R ∈ 5/10/15° inner)", fontsize=8
    )
    axes[0].legend(fontsize=8, loc="upper right")
    return save_figure(fig, path)
