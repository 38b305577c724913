"""Executable grasp records are stored by the workers at evaluation time, on SQLite and PostgreSQL: a tiny job runs
through ``plan_job`` / ``run_chunk`` and every evaluated candidate's record is checked against its own row and against
a fresh nominal trial (deterministic, so bit-identical); ``records.per_trial`` adds one record per trial row."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from db import queries
from db.migrate import upgrade
from db.models import CandidateStatus, Trial
from worker import commands as enqueue
from worker.jobs import plan_job, run_chunk
from worker.runtime import get_database
from worker.settings import Settings

from .service_data_helpers import job_body, store_object

pytest.importorskip("dartpy")


@pytest.fixture(params=["sqlite", "postgres"])
def store(request, tmp_path):
    url = f"sqlite:///{tmp_path / 'records.db'}" if request.param == "sqlite" else request.getfixturevalue("pg_url")
    upgrade(url)
    return get_database(url), url


def _run_job(db, url, oid, *, hand, per_trial, n=2, samples=2):
    body = {**job_body(oid, n=n, samples=samples, chunk_size=n, hand=hand, early=False)}
    body["records"] = {"per_trial": per_trial}
    job, _ = enqueue.create_job(db, body, settings=Settings(database_url=url, redis_url=None))
    for chunk in plan_job(job.id, url)["chunks"]:
        run_chunk(job.id, chunk, url)
    return job.id


def _nominal(db, oid, hand_name, cand):
    from sim.grasp import Grasp
    from sim.hands import get_hand
    from sim.trial import run_trial
    from worker.sim_inputs import load_object_model
    from worker.spec import JobSettings

    with db.session() as s:
        obj_row = s.get_one(queries.Object, oid)
        job = queries.get_job(s, cand.job_id)
        model = load_object_model(obj_row, Settings())
        ts = JobSettings.from_stored(job.settings).trial_settings()
    return run_trial(model, get_hand(hand_name), Grasp(np.asarray(cand.pose), cand.joints), ts)


@pytest.mark.parametrize("hand", ["barrett", "parallel_jaw"])
def test_every_evaluated_candidate_has_a_record_of_its_nominal_trial(store, box_mesh, hand):
    db, url = store
    oid = store_object(db, box_mesh, mass_kg=0.1, name="box")
    job_id = _run_job(db, url, oid, hand=hand, per_trial=False)
    with db.session() as s:
        cands = [c for c in queries.list_candidates(s, job_id) if c.status == CandidateStatus.done]
        trials = list(s.query(Trial).filter(Trial.candidate_id.in_([c.id for c in cands])))
    assert cands and trials
    assert all(t.record is None for t in trials)  # per-trial records are off by default
    for c in cands:
        rec = c.record
        T = np.asarray(c.pose)
        assert rec["version"] == 1 and rec["hand"] == hand
        assert rec["grasp"]["matrix"] == c.pose
        q = rec["grasp"]["quaternion_xyzw"]
        assert Rotation.from_quat(q).as_matrix() == pytest.approx(T[:3, :3]) and q[3] >= 0
        assert rec["approach_direction"] == pytest.approx(T[:3, 2].tolist())
        pre = np.asarray(rec["pre_grasp"]["matrix"])
        assert pre[:3, :3] == pytest.approx(T[:3, :3])
        assert pre[:3, 3] == pytest.approx(T[:3, 3] - rec["approach_distance_m"] * T[:3, 2])
        assert rec["approach_distance_m"] == pytest.approx(0.05)
        fresh = _nominal(db, oid, hand, c)
        nominal = rec["nominal"]
        assert nominal["contact_links"] == fresh.contact_links
        assert nominal["measure_b"] == fresh.measure_b == c.db
        if fresh.infeasible or fresh.diverged:
            assert nominal["final_joints"] is None and nominal["failure"]
            continue
        assert nominal["final_joints"] == {k: float(v) for k, v in fresh.final_joints.items()}
        assert nominal["object_pose_in_hand_final"]["matrix"] == np.asarray(fresh.object_pose_in_hand_final).tolist()
        if hand == "parallel_jaw":
            width = nominal["final_width_m"]
            assert width == pytest.approx(
                sum(fresh.final_joints[j] for j in ("left_finger_joint", "right_finger_joint"))
            )
            assert 0.0 <= width <= rec["pre_grasp_width_m"] + 1e-9 <= 0.08 + 1e-9
        else:
            assert nominal["final_width_m"] is None


def test_per_trial_records_hold_each_trials_perturbed_hand_pose(store, box_mesh):
    from sim.uncertainty import perturbation_matrix

    db, url = store
    oid = store_object(db, box_mesh, mass_kg=0.1, name="box")
    job_id = _run_job(db, url, oid, hand="parallel_jaw", per_trial=True, n=1, samples=2)
    with db.session() as s:
        (cand,) = queries.list_candidates(s, job_id)
        com = np.asarray(s.get_one(queries.Object, oid).com_m or [0, 0, 0], float)
        trials = sorted(s.query(Trial).filter(Trial.candidate_id == cand.id), key=lambda t: t.trial_index)
    assert [t.trial_index for t in trials] == [0, 1, 2]
    T = np.asarray(cand.pose)
    assert trials[0].record["hand_pose"]["matrix"] == cand.pose
    assert trials[0].record["final_joints"] == cand.record["nominal"]["final_joints"]
    for t in trials[1:]:
        delta = perturbation_matrix(t.perturbation[:3], t.perturbation[3:], com)
        assert np.asarray(t.record["hand_pose"]["matrix"]) == pytest.approx(delta @ T, abs=1e-12)
        assert t.record["measure_b"] == t.b
        assert (t.record["final_joints"] is None) == bool(t.infeasible or t.diverged)
