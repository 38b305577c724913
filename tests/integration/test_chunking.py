"""Chunk planning and the tail split (worker.chunking) on both SQL dialects, without the simulator: the plan gives
each worker a chunk, and a finished chunk with nothing of its job left in the queue takes the later half of the
largest running chunk's pending candidates — never the one that may be running, never below the measured-time
threshold, never while work is still queued. Rows are counted."""

from __future__ import annotations

import pytest
import sqlalchemy as sa

from db import queries
from db.migrate import upgrade
from db.models import Candidate, CandidateStatus, Chunk, ChunkStatus, JobStatus
from db.session import Database
from worker.chunking import planned_chunk_size, split_point, split_tail
from worker.settings import Settings


def test_planned_chunk_size_gives_every_worker_a_chunk():
    assert planned_chunk_size(10, 10, 2) == 5  # the README's 10-candidate job on 2 workers: 2 chunks, not 1
    assert planned_chunk_size(1000, 10, 2) == 10  # large jobs keep the configured size
    assert planned_chunk_size(3, 10, 8) == 1
    assert planned_chunk_size(7, 4, None) == 4 and planned_chunk_size(7, 4, 1) == 4  # unknown / one worker
    assert planned_chunk_size(0, 4, 2) == 4


def test_split_point_keeps_the_running_candidate_and_weighs_measured_time():
    assert split_point([3], 10.0, 0.0) is None  # only the running one is left
    assert split_point([3, 4], None, 0.0) is None  # the running one and one more: left alone
    assert split_point([3, 4, 5], None, 5.0) == 5  # nothing measured yet: split
    assert split_point([3, 4, 5, 6], 1.0, 0.0) == 5
    assert split_point([3, 4, 5, 6, 7], 1.0, 0.0) == 6  # the later half (2 of the 4 behind the running one)
    assert split_point([3, 4, 5, 6, 7], 2.0, 5.0) is None  # 2 candidates × 2 s < 5 s: not worth a queue hop
    assert split_point([3, 4, 5, 6, 7], 3.0, 5.0) == 6


@pytest.fixture(params=["sqlite", "postgres"])
def database(request, tmp_path):
    url = f"sqlite:///{tmp_path / 'chunks.db'}" if request.param == "sqlite" else request.getfixturevalue("pg_url")
    upgrade(url)
    db = Database(url)
    yield db
    db.dispose()


def _planned_job(db: Database, n: int, chunk_size: int) -> str:
    with db.write() as s:
        obj, _ = queries.get_or_create_object(s, sha256="cd" * 32, mesh_bytes=b"ply", mass_kg=0.08, name="mug")
        hand = queries.get_hand(s, "barrett")
        job, _ = queries.create_job(
            s,
            object_id=obj.id,
            hand_id=hand.id,
            settings={},
            seed=1,
            chunk_size=chunk_size,
            n_candidates=n,
            n_samples=1,
        )
        rows = [
            {
                "index": i,
                "chunk_index": i // chunk_size,
                "object_id": obj.id,
                "hand_id": hand.id,
                **dict(px=0.0, py=0.0, pz=0.0, qw=1.0, qx=0.0, qy=0.0, qz=0.0),
                "pose": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
                "joints": {},
            }
            for i in range(n)
        ]
        queries.insert_candidates(s, job.id, rows)
        queries.create_chunks(s, job.id, n, chunk_size)
        queries.mark_job_running(s, job.id)
        return job.id


def _done(db: Database, job_id: str, indices: list[int], wall_s: float) -> None:
    with db.write() as s:
        s.execute(
            sa.update(Candidate)
            .where(Candidate.job_id == job_id, Candidate.index.in_(indices))
            .values(status=CandidateStatus.done, wall_time_s=wall_s)
        )


def _chunk_rows(db: Database, job_id: str) -> list[tuple[int, int, int, str]]:
    with db.session() as s:
        return [(c.index, c.start, c.stop, ChunkStatus(c.status).value) for c in queries.list_chunks(s, job_id)]


def test_tail_split_moves_the_later_half_of_the_largest_running_chunk(database):
    db = database
    settings = Settings(database_url=db.url, tail_split_min_s=5.0)
    job_id = _planned_job(db, n=12, chunk_size=6)  # chunks [0, 6) and [6, 12)
    with db.write() as s:
        queries.claim_chunk(s, job_id, 0, "w-a")
    assert split_tail(db, settings, job_id) == []  # chunk 1 still waits in the queue: nobody idles
    with db.write() as s:
        queries.claim_chunk(s, job_id, 1, "w-b")
    _done(db, job_id, [0], 4.0)  # chunk 0 runs candidate 1 and has 2..5 behind it; chunk 1 is on 6 of 6..11
    _done(db, job_id, [6, 7, 8, 9], 4.0)  # chunk 1 is on candidate 10
    assert split_tail(db, settings, job_id) == [2]
    assert _chunk_rows(db, job_id) == [(0, 0, 4, "running"), (1, 6, 12, "running"), (2, 4, 6, "queued")]
    with db.session() as s:
        job = queries.get_job(s, job_id)
        assert job.n_chunks == 3 and JobStatus(job.status) == JobStatus.running
        moved = s.scalars(sa.select(Candidate.index).where(Candidate.job_id == job_id, Candidate.chunk_index == 2))
        assert sorted(moved) == [4, 5]
        assert queries.count_candidates(s, job_id) == 12  # nothing duplicated or lost
    # Work is queued again (the new chunk): no further split until it is taken.
    assert split_tail(db, settings, job_id) == []
    with db.write() as s:
        queries.claim_chunk(s, job_id, 2, "w-c")
    # The largest is chunk 0 [0, 4) with 1..3 pending: moving 1 candidate × 4 s is under 5 s.
    assert split_tail(db, settings, job_id) == []
    assert split_tail(db, settings.model_copy(update={"tail_split_min_s": 0.0}), job_id) == [3]
    rows = _chunk_rows(db, job_id)
    assert rows[0] == (0, 0, 3, "running") and rows[3] == (3, 3, 4, "queued")


def test_no_tail_split_for_a_canceled_job_or_when_disabled(database):
    db = database
    job_id = _planned_job(db, n=8, chunk_size=8)
    with db.write() as s:
        queries.claim_chunk(s, job_id, 0, "w-a")
    assert split_tail(db, Settings(database_url=db.url, tail_split=False, tail_split_min_s=0.0), job_id) == []
    with db.write() as s:
        queries.request_cancel(s, job_id)
    assert split_tail(db, Settings(database_url=db.url, tail_split_min_s=0.0), job_id) == []
    with db.session() as s:
        assert s.scalar(sa.select(sa.func.count()).select_from(Chunk).where(Chunk.job_id == job_id)) == 1
