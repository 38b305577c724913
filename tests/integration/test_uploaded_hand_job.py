"""An uploaded hand end to end on SQLite: the package goes in through the API's path (unpacked, built once, stored
by content hash), a job names it by its id, and the worker steps — planning and a chunk, with a cache directory that
has never seen the package — build it from the database and evaluate real trials with it."""

from __future__ import annotations

import math

from scipy.spatial.transform import Rotation

from db import queries
from db.migrate import upgrade
from db.models import JobStatus
from service.api.hand_upload import HandLimits, build_bounded, from_parts
from sim.geometry import make_pose
from tests.hand_package import tiny_hand_files
from worker import commands as enqueue
from worker import settings as worker_settings
from worker.hands import store_package
from worker.jobs import plan_job, run_chunk
from worker.runtime import get_database
from worker.settings import Settings

from .service_data_helpers import assert_exact_rows, job_body, store_object


def test_a_job_runs_with_an_uploaded_hand_built_from_the_database(tmp_path, box_mesh):
    url = f"sqlite:///{tmp_path / 'hands.db'}"
    upgrade(url)
    db = get_database(url)
    files = from_parts(list(tiny_hand_files().items()), HandLimits())
    summary = build_bounded(files, HandLimits())
    hand_row, created = store_package(db, files, summary)
    assert created and hand_row.name == "tiny_gripper"
    oid = store_object(db, box_mesh, mass_kg=0.1, name="box")
    body = job_body(oid, n=2, samples=1, chunk_size=2, hand=f"sha256:{summary['sha256'][:16]}")
    job, _ = enqueue.create_job(db, body)
    worker_cache = tmp_path / "worker-host-cache"  # a host that never saw the upload
    worker_settings.use_settings(Settings(database_url=url, redis_url=None, cache_dir=worker_cache))
    try:
        assert plan_job(job.id, url) == {"chunks": [0]}
        out = run_chunk(job.id, 0, url)
    finally:
        worker_settings.use_settings(None)
    assert out["evaluated"] == 2 and out["finalized"], out
    assert (worker_cache / "hands" / summary["sha256"] / "tiny.hand.toml").is_file()
    assert_exact_rows(db, job.id)
    with db.session() as s:
        j = queries.get_job(s, job.id)
        assert JobStatus(j.status) == JobStatus.succeeded, j.error
        assert j.hand_id == hand_row.id
        cands = queries.list_candidates(s, job.id)
        assert len(cands) == 2 and all(c.trials_run >= 1 for c in cands)
        assert all(set(c.joints) == {"opening"} for c in cands)


def test_the_tiny_hand_lifts_the_box(tmp_path):
    """The uploaded test hand is a working gripper, not only a valid file: from above, pads 3 cm down the box's
    5 cm sides, it lifts it with both pads."""
    from sim.grasp import Grasp
    from sim.hands.loader import load_hand_file
    from sim.trial import run_trial
    from tests.hand_package import write_tiny_hand
    from tests.physics.known_grasps import physics_object

    hand = load_hand_file(write_tiny_hand(tmp_path))
    # Closing along hand ±X, the box's 5 cm side.
    grasp = Grasp(
        make_pose([0.0, 0.0, 0.07 + hand.tcp_z_m - 0.02], Rotation.from_euler("x", math.pi)), {"opening": 0.08}
    )
    r = run_trial(physics_object("box"), hand, grasp)
    assert r.lifted and r.measure_b == 1.0 and {"left_pad", "right_pad"} <= set(r.contact_links), r
