"""Monte Carlo convergence (seed Fig. 2, Section III-C): how the running score of a grasp settles with the number of
perturbed trials.

For each chosen grasp, K independent sampling processes (process k of grasp g draws from
``default_rng([seed, g, k])``) each run N perturbed dynamic trials. Every M iterations the running mean of
Measure B and of Measure C is taken in every process; the figure shows their mean ± standard deviation over the
K processes, which shrinks roughly as 1/√n. As in :mod:`sim.evaluation`, an infeasible trial (its retreat pose
already collides, :mod:`sim.trial`) is left out of the running means by default (``infeasible_as_failure`` counts it
as B = C = 0, the rule before issue 8); a diverged trial counts as a failure.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InvalidSettings
from ..uncertainty import sample_perturbation
from .plotting import new_figure, save_figure, write_json


def running_statistics(samples: np.ndarray, every: int) -> dict:
    """Mean and std over processes (rows of ``samples``, K×N) of the running mean, at iterations M, 2M, … ≤ N.
    NaN entries (trials left out) are skipped: a process's running mean is over its counted trials so far, and a
    process with none yet is left out of that iteration's mean and std (NaN if no process has one)."""
    S = np.asarray(samples, dtype=float)
    if S.ndim != 2 or S.shape[1] == 0:
        raise InvalidSettings("samples must be a K×N array with N ≥ 1")
    if every < 1:
        raise InvalidSettings("every must be ≥ 1")
    counted = np.cumsum(~np.isnan(S), axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        running = np.where(counted > 0, np.cumsum(np.nan_to_num(S), axis=1) / np.maximum(counted, 1), np.nan)
    at = np.arange(every, S.shape[1] + 1, every)
    if len(at) == 0 or at[-1] != S.shape[1]:
        at = np.append(at, S.shape[1])
    sel = running[:, at - 1]
    k = (~np.isnan(sel)).sum(axis=0)
    mean = np.array([np.nanmean(c) if n else np.nan for c, n in zip(sel.T, k)])
    std = np.array([np.nanstd(c, ddof=1 if n > 1 else 0) if n else np.nan for c, n in zip(sel.T, k)])
    return {
        "iterations": at.tolist(),
        "mean": [None if np.isnan(v) else float(v) for v in mean],
        "std": [None if np.isnan(v) else float(v) for v in std],
    }


def run_convergence(
    obj,
    hand,
    grasps: Sequence,
    out_dir: str | Path,
    *,
    settings,
    processes: int = 20,
    iterations: int = 1000,
    every: int = 10,
    e_p_m: float = 0.005,
    e_r_rad: float = np.radians(5),
    seed: int = 0,
    grasp_indices: Sequence[int] | None = None,
    trial_fn: Callable[..., Any] | None = None,
    infeasible_as_failure: bool = False,
) -> dict:
    """Run the study, write ``convergence.json`` and ``convergence.png`` to ``out_dir``, return the summary.

    ``grasp_indices`` are the grasps' numbers in their file (default 0…len-1), used in the seeds and labels.
    Cost: ``len(grasps) × processes × iterations`` dynamic trials.
    """
    if processes < 1 or iterations < 1:
        raise InvalidSettings("processes and iterations must be ≥ 1")
    if trial_fn is None:
        from ..trial import run_trial

        trial_fn = run_trial
    indices = list(range(len(grasps))) if grasp_indices is None else list(grasp_indices)
    summary: dict = {
        "processes": processes,
        "iterations": iterations,
        "every": every,
        "e_p_m": e_p_m,
        "e_r_rad": float(e_r_rad),
        "seed": seed,
        "grasps": [],
    }
    for gi, grasp in zip(indices, grasps):
        B = np.zeros((processes, iterations))
        C = np.zeros((processes, iterations))
        for k in range(processes):
            rng = np.random.default_rng([int(seed), int(gi), int(k)])
            for i in range(iterations):
                r = trial_fn(obj, hand, grasp, settings, perturbation=sample_perturbation(rng, e_p_m, e_r_rad, obj.com))
                if r.infeasible and not infeasible_as_failure:
                    B[k, i] = C[k, i] = np.nan
                    continue
                ok = r.diverged is None and not r.infeasible
                B[k, i] = float(r.measure_b) if ok else 0.0
                C[k, i] = float(r.measure_c) if ok else 0.0
        n_inf = int(np.isnan(B).sum())
        summary["grasps"].append(
            {
                "grasp_index": gi,
                "b": running_statistics(B, every),
                "c": running_statistics(C, every),
                "final_dbu": float(np.nanmean(B)) if n_inf < B.size else None,
                "final_dcu": float(np.nanmean(C)) if n_inf < C.size else None,
                "n_infeasible": n_inf,
                "trials": int(B.size),
            }
        )
    out = Path(out_dir)
    write_json(summary, out / "convergence.json")
    plot_convergence(summary, out / "convergence.png")
    return summary


def plot_convergence(summary: dict, path: str | Path) -> Path:
    """One panel per measure: the running mean ± std over processes against the iteration, one curve per grasp."""
    fig, axes = new_figure(9.0, 3.8)
    fig.clf()
    axes = fig.subplots(1, 2, sharey=True)
    for ax, key, label in zip(axes, ("b", "c"), ("DbU (Measure B)", "DcU (Measure C)")):
        for g in summary["grasps"]:
            s = g[key]
            it, m, sd = np.array(s["iterations"]), np.array(s["mean"], float), np.array(s["std"], float)
            ax.errorbar(it, m, yerr=sd, capsize=2, lw=1, label=f"grasp {g['grasp_index']}")
        ax.set_xlabel("iterations (perturbed trials)")
        ax.set_title(label)
        ax.set_ylim(-0.05, 1.05)
    axes[0].set_ylabel(f"running mean ± std over {summary['processes']} processes")
    axes[0].legend(fontsize=8)
    return save_figure(fig, path)
