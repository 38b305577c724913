"""Stopping rules compared on the same candidates: the seed's heuristic, Wald's SPRT and a Beta-posterior rule
against full N (issue 13, item 2).

    .venv/bin/python benchmarks/stopping_rules.py --json                                # 40 candidates x N = 30
    .venv/bin/python benchmarks/stopping_rules.py --json --candidates 80 --samples 50 --processes 2
    .venv/bin/python benchmarks/stopping_rules.py --json --replay benchmarks/results/stopping_rules_mug_sequences.json
    .venv/bin/python benchmarks/stopping_rules.py --json --extend benchmarks/results/stopping_rules_mug_sequences.json \
        --samples 100 --processes 2 --sequences benchmarks/results/stopping_rules_mug_n100_sequences.json --bootstrap 0

Results kept: ``benchmarks/results/stopping_rules_mug.json`` (40 candidates x N = 30, seed 1; with the N = 100
bootstrap estimate) from ``stopping_rules_mug_sequences.json``, ``stopping_rules_mug_n100.json`` (the same
candidates' 27 nominal passers extended to N = 100; ``job_*`` adds one trial per left-out nominal failure) from
``stopping_rules_mug_n100_sequences.json``, and ``stopping_rules_cylinder_n100.json`` (30 cylinder candidates x
N = 100). Recorded with ``--processes 2`` (the cylinder: ``--object cylinder --candidates 30 --samples 100``); the
``command`` in a JSON is the last one that wrote it (a ``--replay`` after the recording).

**Recording** (the slow part, skipped with ``--replay``): the generated mug (``tests.conftest.make_mug``, 80 g,
mu 0.47 / 0.19: ``tests.physics.known_grasps.physics_object("mug")``; ``--object box|cylinder`` for the others), the
Barrett hand, ``--candidates`` candidates
from :func:`sim.sampler.sample_candidate_pool` with ``default_rng(seed)``; each candidate is evaluated by
:func:`sim.methods.evaluate_candidate` (pre-filter on, Db/Dc/DbU/DcU) with early termination OFF and
``candidate_rng(seed, i)``, i.e. the nominal trial and all ``--samples`` perturbed trials, drawn exactly as a job's
evaluator draws them. Per trial B, C, C_max, diverged, infeasible are saved (``--sequences``, JSON, rewritten after
every candidate, so a partial run is usable).

**Replay** (milliseconds): every rule is applied by running :func:`sim.evaluation.evaluate_grasp` itself with the
rule's :class:`~sim.evaluation.EvaluationPolicy` and a ``trial_fn`` that hands back the recorded trials in order —
because perturbation i is always the i-th draw of the candidate's generator, a policy that stops after k trials sees
exactly the first k recorded trials, so the replay gives the scores a real run of that policy would give. Reported per
rule: perturbed + nominal trials run (and share of the full-N count), how each candidate stopped, the selected set of
``DcU|DbU>=0.9`` top ``--top-k`` against full N's (overlap), its mean DbU (rule's scores and full-N scores), and the
good candidates (full-N p_success ≥ p*) the rule dropped / bad ones it kept ("dropped": stopped at the nominal
trial, the stage-2 check or by a reject decision; "kept": ran to the cap or accepted).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DEFAULT_SEQUENCES = ROOT / "benchmarks" / "results" / "stopping_rules_mug_sequences.json"
RECORD_METHODS = frozenset({"db", "dc", "dbu", "dcu"})
_STATE: dict = {}


# ---------------------------------------------------------------------------------------------------- recording


def object_label(name: str) -> str:
    from tests.physics.known_grasps import MASS_KG, MU

    mu_hand, mu_table = MU[name]
    return (
        f"generated {name} (tests.physics.known_grasps.physics_object), {MASS_KG[name] * 1000:.0f} g, "
        f"mu {mu_hand} / {mu_table}"
    )


def _init(seed: int, samples: int, object_name: str = "mug") -> None:
    from sim.evaluation import EvaluationPolicy
    from sim.hands import get_hand
    from sim.trial_settings import TrialSettings
    from tests.physics.known_grasps import physics_object

    _STATE.update(
        obj=physics_object(object_name),
        hand=get_hand("barrett"),
        settings=TrialSettings.profile("default"),
        policy=EvaluationPolicy(n_samples=samples, early_termination=False, keep_trials=True),
        seed=seed,
    )


def _trial_json(b: float, c: float, c_max: float, diverged: str | None, infeasible: bool) -> dict:
    return {"b": b, "c": c, "c_max": c_max, "diverged": diverged, "infeasible": bool(infeasible)}


def _record_one(job: tuple[int, dict]) -> dict:
    import numpy as np

    from sim.evaluation import _measures, candidate_rng
    from sim.grasp import Grasp
    from sim.methods import evaluate_candidate

    i, g = job
    t0 = time.perf_counter()
    grasp = Grasp(np.asarray(g["pose"], float), g["joints"])
    s = evaluate_candidate(
        _STATE["obj"],
        _STATE["hand"],
        grasp,
        settings=_STATE["settings"],
        policy=_STATE["policy"],
        rng=candidate_rng(_STATE["seed"], i),
        methods=RECORD_METHODS,
    )
    out: dict[str, Any] = {"index": i, "grasp": g, "prefilter_passed": s.stopped_early != "prefilter"}
    gs = s.grasp_score
    if gs is not None:
        nb, nc, ncm = _measures(gs.nominal)
        out["nominal"] = _trial_json(nb, nc, ncm, gs.nominal.diverged, gs.nominal.infeasible)
        out["trials"] = [
            _trial_json(t.measure_b, t.measure_c, t.measure_c_max, t.diverged, t.infeasible) for t in gs.trials
        ]
    out["wall_s"] = round(time.perf_counter() - t0, 2)
    return out


def record(
    candidates: int, samples: int, seed: int, processes: int, path: Path, log: bool, object_name: str = "mug"
) -> dict:
    """Simulate every candidate's nominal + ``samples`` perturbed trials; save and return the sequences."""
    import numpy as np

    from sim.hands import get_hand
    from sim.sampler import SamplerSettings, sample_candidate_pool
    from tests.physics.known_grasps import physics_object

    t0 = time.perf_counter()
    summary: dict = {}
    pool = sample_candidate_pool(
        physics_object(object_name),
        get_hand("barrett"),
        candidates,
        np.random.default_rng(seed),
        SamplerSettings(),
        summary=summary,
    )
    jobs = [(i, {"pose": c.grasp.pose.tolist(), "joints": dict(c.grasp.joints)}) for i, c in enumerate(pool)]
    data: dict[str, Any] = {
        "object": object_label(object_name),
        "object_name": object_name,
        "hand": "barrett",
        "candidates_requested": candidates,
        "samples": samples,
        "seed": seed,
        "processes": processes,
        "sampler": summary,
        "trial_profile": "default",
        "complete": False,
        "candidates": [],
    }

    def save() -> None:
        _save(data, path)

    def done(row: dict) -> None:
        data["candidates"].append(row)
        data["record_wall_s"] = round(time.perf_counter() - t0, 1)
        save()
        if log:
            p = _p_full(row)
            print(
                f"[{len(data['candidates'])}/{len(jobs)}] candidate {row['index']}: "
                f"prefilter {'pass' if row['prefilter_passed'] else 'fail'}, "
                f"nominal B {row.get('nominal', {}).get('b')}, p {p}, {row['wall_s']} s",
                file=sys.stderr,
                flush=True,
            )

    if processes <= 1:
        _init(seed, samples, object_name)
        for job in jobs:
            done(_record_one(job))
    else:
        with ProcessPoolExecutor(max_workers=processes, initializer=_init, initargs=(seed, samples, object_name)) as ex:
            for row in ex.map(_record_one, jobs, chunksize=1):
                done(row)
    data["complete"] = True
    data["load_average_end"] = list(os.getloadavg())
    save()
    return data


class _Resume:
    """A ``trial_fn`` that hands back a candidate's recorded nominal and first ``n0`` perturbed trials and simulates
    the rest; it re-simulates recorded trial ``n0`` too and keeps both, as a determinism check."""

    def __init__(self, nominal: dict, trials: list[dict]) -> None:
        self.nominal, self.trials, self.i, self.check = nominal, trials, 0, None

    def __call__(self, obj, hand, grasp, settings, perturbation=None):
        from sim.trial import run_trial

        if perturbation is None:
            return _Recorded.from_json(self.nominal)
        self.i += 1
        if self.i < len(self.trials):
            return _Recorded.from_json(self.trials[self.i - 1])
        r = run_trial(obj, hand, grasp, settings, perturbation=perturbation)
        if self.i == len(self.trials):
            from sim.evaluation import _measures

            b, c, cm = _measures(r)
            self.check = {"recorded": self.trials[-1], "resimulated": _trial_json(b, c, cm, r.diverged, r.infeasible)}
        return r


def _extend_one(row: dict) -> dict:
    import numpy as np

    from sim.evaluation import candidate_rng
    from sim.grasp import Grasp
    from sim.methods import evaluate_candidate

    t0 = time.perf_counter()
    g = row["grasp"]
    resume = _Resume(row["nominal"], row["trials"])
    s = evaluate_candidate(
        _STATE["obj"],
        _STATE["hand"],
        Grasp(np.asarray(g["pose"], float), g["joints"]),
        settings=_STATE["settings"],
        policy=_STATE["policy"],
        rng=candidate_rng(_STATE["seed"], row["index"]),
        methods=RECORD_METHODS,
        trial_fn=resume,
    )
    gs = s.grasp_score
    out = dict(row)
    out["trials"] = [
        _trial_json(t.measure_b, t.measure_c, t.measure_c_max, t.diverged, t.infeasible) for t in gs.trials
    ]
    out["resume_check"] = resume.check
    out["wall_s"] = round(row.get("wall_s", 0.0) + time.perf_counter() - t0, 2)
    return out


def extend(source: dict, samples: int, processes: int, path: Path, log: bool) -> dict:
    """Extend a recording to ``samples`` perturbed trials for the candidates whose nominal trial held the object
    (only they are affected by the choice of stage-2 rule: every rule keeps the nominal stop); the others are left out
    of the result (``excluded_nominal_failures``). Perturbation i is the i-th draw of ``candidate_rng`` whatever N is,
    so the recorded trials are the first ones of the longer run; the last recorded one is re-simulated as a check."""
    n0 = int(source["samples"])
    if samples <= n0:
        raise SystemExit(f"--samples {samples} must exceed the recorded {n0} to extend")
    rows = sorted(source["candidates"], key=lambda r: r["index"])
    keep = [r for r in rows if r["prefilter_passed"] and not r["nominal"]["infeasible"] and r["nominal"]["b"] >= 0.5]
    t0 = time.perf_counter()
    data = {k: v for k, v in source.items() if k != "candidates"}
    passers = [r for r in rows if r["prefilter_passed"]]
    data.update(
        samples=samples,
        extended_from_samples=n0,
        nominal_passers_only=True,
        processes=processes,
        excluded_nominal_failures=len(passers) - len(keep),
        excluded_prefilter_rejects=len(rows) - len(passers),
        complete=False,
        candidates=[],
    )

    def done(row: dict) -> None:
        data["candidates"].append(row)
        data["record_wall_s"] = round(float(source.get("record_wall_s") or 0.0) + time.perf_counter() - t0, 1)
        _save(data, path)
        if log:
            print(
                f"[{len(data['candidates'])}/{len(keep)}] candidate {row['index']}: p {_p_full(row)}, check "
                f"{row['resume_check']}, {row['wall_s']} s",
                file=sys.stderr,
                flush=True,
            )

    if processes <= 1:
        _init(int(source["seed"]), samples, source.get("object_name", "mug"))
        for r in keep:
            done(_extend_one(r))
    else:
        with ProcessPoolExecutor(
            max_workers=processes,
            initializer=_init,
            initargs=(int(source["seed"]), samples, source.get("object_name", "mug")),
        ) as ex:
            for row in ex.map(_extend_one, keep, chunksize=1):
                done(row)
    data["complete"] = True
    data["load_average_end"] = list(os.getloadavg())
    _save(data, path)
    return data


def _save(data: dict, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data))
    tmp.replace(path)


def _p_full(row: dict) -> float | None:
    """Full-N p_success of a recorded candidate (share of counted perturbed trials with B > 0; infeasible left out)."""
    counted = [t for t in row.get("trials", []) if not t["infeasible"]]
    return sum(1 for t in counted if t["b"] > 0) / len(counted) if counted else None


# ------------------------------------------------------------------------------------------------------- replay


@dataclass(frozen=True)
class _Recorded:
    """The fields of a TrialResult that :func:`sim.evaluation.evaluate_grasp` reads."""

    measure_b: float
    measure_c: float
    measure_c_max: float
    diverged: str | None
    infeasible: bool

    @classmethod
    def from_json(cls, t: dict) -> _Recorded:
        return cls(float(t["b"]), float(t["c"]), float(t["c_max"]), t["diverged"], bool(t["infeasible"]))


class _Playback:
    """A ``trial_fn`` returning a candidate's recorded nominal trial, then its perturbed trials in order."""

    def __init__(self, nominal: _Recorded, trials: list[_Recorded]) -> None:
        self.nominal, self.trials, self.next = nominal, trials, 0

    def __call__(self, obj, hand, grasp, settings, perturbation=None) -> _Recorded:
        if perturbation is None:
            return self.nominal
        if self.next >= len(self.trials):
            raise RuntimeError("the policy asked for more perturbed trials than were recorded")
        self.next += 1
        return self.trials[self.next - 1]


class _Com:
    """The object as far as the evaluator needs it during a replay (the perturbation pivot; irrelevant here)."""

    com = None


def rule_policies(samples: int) -> dict[str, Any]:
    """The policies replayed: full N (early termination off), the seed's rule, SPRT and Beta (with their defaults,
    with ``stop_on_accept=False``, and one looser α = β = 0.10 variant each)."""
    from sim.evaluation import EvaluationPolicy

    base = EvaluationPolicy(n_samples=samples, keep_trials=False)
    return {
        "full": replace(base, early_termination=False),
        "seed": replace(base, stopping="seed"),
        "sprt": replace(base, stopping="sprt"),
        "sprt_no_accept": replace(base, stopping="sprt", stop_on_accept=False),
        "sprt_a10_b10": replace(base, stopping="sprt", alpha=0.10, beta=0.10),
        "beta": replace(base, stopping="beta"),
        "beta_no_accept": replace(base, stopping="beta", stop_on_accept=False),
        "beta_a10_b10": replace(base, stopping="beta", alpha=0.10, beta=0.10),
    }


def replay_candidate(row: dict, policy: Any, seed: int, trials: list[dict] | None = None) -> Any:
    """The :class:`~sim.evaluation.GraspScore` ``policy`` gives on a recorded candidate (None: pre-filter reject)."""
    from sim.evaluation import candidate_rng, evaluate_grasp

    if not row["prefilter_passed"]:
        return None
    recorded = [_Recorded.from_json(t) for t in (row["trials"] if trials is None else trials)]
    play = _Playback(_Recorded.from_json(row["nominal"]), recorded)
    return evaluate_grasp(
        _Com(),
        None,
        None,
        settings="recorded",
        policy=replace(policy, n_samples=len(recorded)),
        rng=candidate_rng(seed, row["index"]),
        trial_fn=play,
    )


def _dropped(stopped: str | None) -> bool:
    from sim.evaluation import DROP_REASONS

    return stopped in DROP_REASONS


def _mean(xs: list[float]) -> float | None:
    return round(float(sum(xs) / len(xs)), 4) if xs else None


def replay(data: dict, top_ks: tuple[int, ...] = (30,), p_star: float = 0.9, bootstrap: int = 0) -> dict:
    """Apply every rule of :func:`rule_policies` to the recorded sequences and compare with full N."""
    from sim.selection import SelectionRule

    seed, samples = int(data["seed"]), int(data["samples"])
    rows = sorted(data["candidates"], key=lambda r: r["index"])
    passers = [r for r in rows if r["prefilter_passed"]]
    policies = rule_policies(samples)
    scores = {name: [replay_candidate(r, pol, seed) for r in passers] for name, pol in policies.items()}
    full = scores["full"]
    p_full = [s.p_success for s in full]
    good = [p is not None and p >= p_star for p in p_full]
    n_full_trials = sum(s.trials_run for s in full)

    def table(ss: list[Any]) -> list[dict]:
        return [{"dbu": s.dbu, "dcu": s.dcu} for s in ss]

    out_rules: dict[str, dict] = {}
    for name, ss in scores.items():
        trials = sum(s.trials_run for s in ss)
        stops: dict[str, int] = {}
        for s in ss:
            key = s.stopped_early or "none (ran N)"
            stops[key] = stops.get(key, 0) + 1
        dropped = [_dropped(s.stopped_early) for s in ss]
        entry: dict[str, Any] = {
            "trials_run": trials,
            "perturbed_trials_run": sum(s.perturbed_run for s in ss),
            "share_of_full": round(trials / n_full_trials, 4) if n_full_trials else None,
            "stops": stops,
            "good_wrongly_dropped": sum(1 for g, d in zip(good, dropped) if g and d),
            "good_wrongly_dropped_at_nominal": sum(1 for g, s in zip(good, ss) if g and s.stopped_early == "nominal"),
            "bad_wrongly_kept": sum(1 for g, d, p in zip(good, dropped, p_full) if not g and not d and p is not None),
            "selection": {},
        }
        for k in top_ks:
            rule = SelectionRule.parse("DcU|DbU>=0.9", top_n=k)
            sel, sel_full = rule.apply(table(ss)), rule.apply(table(full))
            entry["selection"][f"top{k}"] = {
                "selected": len(sel),
                "overlap_with_full": len(set(sel) & set(sel_full)),
                "full_selected": len(sel_full),
                "overlap_share": round(len(set(sel) & set(sel_full)) / len(sel_full), 4) if sel_full else None,
                "mean_dbu": _mean([ss[i].dbu for i in sel]),  # the rule's own (possibly shorter) scores
                "mean_dbu_full_n": _mean([full[i].dbu for i in sel]),  # the same set scored with all N trials
                "mean_p_full_n": _mean([full[i].p_success for i in sel]),
                "selected_bad_full_n": sum(1 for i in sel if not good[i]),  # full-N p < p*
                "selected_candidates": [passers[i]["index"] for i in sel],
            }
        out_rules[name] = entry
    result: dict[str, Any] = {
        "candidates": len(rows),
        "prefilter_passers": len(passers),
        "samples": samples,
        "seed": seed,
        "p_star": p_star,
        "good_full_n": sum(good),
        "bad_full_n": sum(1 for g, p in zip(good, p_full) if not g and p is not None),
        "nominal_failures": sum(1 for r in passers if r["nominal"]["b"] < 0.5),
        "full_n_trials": n_full_trials,
        "excluded_nominal_failures": data.get("excluded_nominal_failures", 0),
        "policies": {name: _policy_json(pol) for name, pol in policies.items()},
        "rules": out_rules,
    }
    # With a recording extended for the nominal passers only, the left-out nominal failures cost every rule one
    # trial each (full N: samples + 1): the whole job's trials.
    excluded = int(data.get("excluded_nominal_failures", 0))
    job_full = n_full_trials + excluded * (samples + 1)
    for name, e in out_rules.items():
        e["job_trials_run"] = e["trials_run"] + (excluded * (samples + 1) if name == "full" else excluded)
        e["job_share_of_full"] = round(e["job_trials_run"] / job_full, 4) if job_full else None
    result["per_candidate"] = {
        str(r["index"]): {
            "p_full_n": p_full[j],
            "dbu_full_n": full[j].dbu,
            **{
                name: [scores[name][j].stopped_early, scores[name][j].perturbed_run]
                for name in policies
                if name != "full"
            },
        }
        for j, r in enumerate(passers)
    }
    kmax = max(top_ks)
    result["summary"] = {
        name: {
            "trials_run": e["trials_run"],
            "share_of_full": e["share_of_full"],
            "job_trials_run": e["job_trials_run"],
            "job_share_of_full": e["job_share_of_full"],
            f"top{kmax}_overlap": e["selection"][f"top{kmax}"]["overlap_with_full"],
            f"top{kmax}_selected": e["selection"][f"top{kmax}"]["selected"],
            "top10_overlap": e["selection"]["top10"]["overlap_with_full"] if "top10" in e["selection"] else None,
            "selected_mean_dbu": e["selection"][f"top{kmax}"]["mean_dbu"],
            "selected_mean_dbu_full_n": e["selection"][f"top{kmax}"]["mean_dbu_full_n"],
            "good_wrongly_dropped": e["good_wrongly_dropped"],
            "bad_wrongly_kept": e["bad_wrongly_kept"],
        }
        for name, e in out_rules.items()
    }
    if bootstrap > 0:
        result["bootstrap_n100"] = bootstrap_n100(passers, policies, seed, bootstrap, good, p_star)
    return result


def _policy_json(pol: Any) -> dict:
    """The policy fields that matter for its rule."""
    out: dict[str, Any] = {"stopping": pol.stopping, "early_termination": pol.early_termination}
    if not pol.early_termination:
        return out
    out["nominal_min_b"] = pol.nominal_min_b
    if pol.stopping == "seed":
        out.update(stage2_samples=pol.stage2_samples, stage2_threshold=pol.stage2_threshold)
    else:
        out.update(p_star=pol.p_star, alpha=pol.alpha, beta=pol.beta, stop_on_accept=pol.stop_on_accept)
        if pol.stopping == "sprt":
            out.update(sprt_delta=pol.sprt_delta)
        else:
            out.update(prior_a=pol.prior_a, prior_b=pol.prior_b)
    return out


def bootstrap_n100(
    passers: list[dict],
    policies: dict[str, Any],
    seed: int,
    resamples: int,
    good: list[bool],
    p_star: float,
    n: int = 100,
) -> dict:
    """An ESTIMATE (not a measurement) of each rule at the job's N = 100: every candidate's 100 perturbed trials are
    drawn with replacement from its recorded ones (``resamples`` times, ``default_rng([seed, 100])``), the recorded
    nominal trial kept; reported: mean trials per resample (and share of full), mean good / bad candidates (by the
    recorded full-N p) dropped / kept per resample."""
    import numpy as np

    rng = np.random.default_rng([seed, 100])
    totals = {name: {"trials": 0, "good_dropped": 0, "bad_kept": 0} for name in policies}
    for _ in range(resamples):
        for r, g in zip(passers, good):
            rec = r["trials"]
            pick = [rec[j] for j in rng.integers(0, len(rec), size=n)] if rec else []
            for name, pol in policies.items():
                s = replay_candidate(r, pol, seed, trials=pick)
                totals[name]["trials"] += s.trials_run
                d = _dropped(s.stopped_early)
                totals[name]["good_dropped"] += int(g and d)
                totals[name]["bad_kept"] += int(not g and not d)
    full_trials = totals["full"]["trials"]
    return {
        "resamples": resamples,
        "n_samples": n,
        "note": "bootstrap estimate from the recorded trials",
        "rules": {
            name: {
                "mean_trials": round(t["trials"] / resamples, 1),
                "share_of_full": round(t["trials"] / full_trials, 4),
                "mean_good_wrongly_dropped": round(t["good_dropped"] / resamples, 2),
                "mean_bad_wrongly_kept": round(t["bad_kept"] / resamples, 2),
            }
            for name, t in totals.items()
        },
    }


# --------------------------------------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true", help="print only the JSON result")
    ap.add_argument("--candidates", type=int, default=40, help="candidates sampled (pre-filter rejects are kept out)")
    ap.add_argument("--samples", type=int, default=30, help="perturbed trials recorded per candidate (full N)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--processes", type=int, default=1)
    from tests.physics.known_grasps import MASS_KG

    ap.add_argument("--object", default="mug", choices=sorted(MASS_KG), help="generated test object")
    ap.add_argument("--top-k", type=int, default=30, help="size of the selected set (also reported: top 10)")
    ap.add_argument("--p-star", type=float, default=0.9, help="a candidate is good if its full-N p_success ≥ this")
    ap.add_argument("--bootstrap", type=int, default=50, help="resamples for the N = 100 bootstrap estimate (0: skip)")
    ap.add_argument("--sequences", type=Path, default=DEFAULT_SEQUENCES, help="where the recorded sequences go")
    ap.add_argument("--replay", type=Path, help="replay these recorded sequences instead of simulating")
    ap.add_argument(
        "--extend", type=Path, help="extend these recorded sequences to --samples for the nominal passers, then replay"
    )
    ap.add_argument("--out", type=Path, help="also write the JSON result here")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    if args.replay is not None:
        data = json.loads(args.replay.read_text())
        source = str(args.replay)
    elif args.extend is not None:
        data = extend(json.loads(args.extend.read_text()), args.samples, args.processes, args.sequences, not args.json)
        source = str(args.sequences)
    else:
        data = record(
            args.candidates, args.samples, args.seed, args.processes, args.sequences, not args.json, args.object
        )
        source = str(args.sequences)
    ks = tuple(sorted({args.top_k, 10}))
    result = replay(data, top_ks=ks, p_star=args.p_star, bootstrap=args.bootstrap)
    result.update(
        object=data["object"],
        hand=data["hand"],
        sequences=source,
        complete=data.get("complete"),
        record_wall_s=data.get("record_wall_s"),
        processes=data.get("processes"),
        replay_wall_s=round(time.perf_counter() - t0, 1) if args.replay is not None else None,
        command="benchmarks/stopping_rules.py " + " ".join(argv if argv is not None else sys.argv[1:]),
    )
    text = json.dumps(result, indent=None if args.json else 2)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
