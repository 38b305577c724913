"""How a job's candidates are cut into chunks (queue entries) so every worker has work until the job ends.

Two rules, both executor-neutral (they read and write only the SQL chunk rows, so they hold for RQ workers on
several hosts as for the embedded pool):

* **At plan time** (:func:`planned_chunk_size`) a job gets at least one chunk per worker: the chunk size is the
  job's ``chunk_size``, lowered to ``ceil(n / workers)`` when the job is small (10 candidates on 2 workers are 2
  chunks of 5, not 1 of 10).
* **At the tail** (:func:`split_tail`): when a chunk finishes and no chunk of its job is left in the queue, the
  worker would idle while others still run whole chunks. The running chunk with the most pending candidates then
  gives the later half of them to a new queued chunk, if that half is expected to take at least
  ``settings.tail_split_min_s`` at the job's mean measured candidate time (``Candidate.wall_time_s``, which
  includes every trial the candidate ran). The chunk's own worker re-reads its ``stop`` after each candidate
  (:func:`worker.jobs.run_chunk`), so no candidate runs twice; the candidate it is running never moves. Each
  finished chunk can split again, so the tail shrinks to about two candidates' time (a chunk with only its running
  candidate and one more is left alone). The local executor asks only when
  fewer steps are outstanding than it has processes (its pool lines the next chunk up before the result of the last
  one is read, so "nothing queued in the database" alone does not mean a process idles); an RQ work-horse asks after
  each chunk it finished.

Never imports ``sim``: the local executor's driver (the API process in ``graspset serve``) calls :func:`split_tail`.
"""

from __future__ import annotations

import logging
import math

import sqlalchemy as sa
from sqlalchemy.orm import Session

from db import queries
from db.models import Candidate, CandidateStatus, Chunk, ChunkStatus, Job, JobStatus
from db.session import Database

from .retry import write_retrying
from .settings import Settings

log = logging.getLogger(__name__)


def planned_chunk_size(n_candidates: int, chunk_size: int, workers: int | None) -> int:
    """Candidates per chunk for a job of ``n_candidates`` on ``workers`` workers (None: unknown, keep
    ``chunk_size``): never more than ``chunk_size``, and small enough that every worker gets a chunk."""
    size = max(1, int(chunk_size))
    if workers and workers > 1 and n_candidates > 0:
        size = min(size, math.ceil(n_candidates / int(workers)))
    return max(1, size)


def split_point(pending: list[int], mean_candidate_s: float | None, min_split_s: float) -> int | None:
    """Where to cut a running chunk whose still-pending candidate indices are ``pending`` (ascending; the first
    may be running now and always stays): the index from which the later half moves, or None when nothing should
    move — fewer than three pending (the running one and one more: moving that one saves at most one candidate's
    time, so small chunks keep their slices), or the moved half expected under ``min_split_s`` at
    ``mean_candidate_s``."""
    if len(pending) < 3:
        return None
    move = len(pending) // 2
    if mean_candidate_s is not None and move * mean_candidate_s < min_split_s:
        return None
    return pending[len(pending) - move]


def _split(s: Session, job_id: str, min_split_s: float) -> list[int]:
    job = s.scalars(sa.select(Job).where(Job.id == job_id).with_for_update()).one_or_none()
    if job is None or job.cancel_requested or JobStatus(job.status) != JobStatus.running:
        return []
    chunks = list(s.scalars(sa.select(Chunk).where(Chunk.job_id == job_id).order_by(Chunk.index).with_for_update()))
    if any(ChunkStatus(c.status) == ChunkStatus.queued for c in chunks):
        return []  # work is still waiting in the queue: no worker idles yet
    running = [c for c in chunks if ChunkStatus(c.status) == ChunkStatus.running]
    if not running:
        return []
    pending = list(
        s.scalars(
            sa.select(Candidate.index)
            .where(Candidate.job_id == job_id, Candidate.status == CandidateStatus.pending)
            .order_by(Candidate.index)
        )
    )
    by_chunk = {c.index: [i for i in pending if c.start <= i < c.stop] for c in running}
    victim = max(running, key=lambda c: (len(by_chunk[c.index]), -c.index))
    mean_s = s.scalar(
        sa.select(sa.func.avg(Candidate.wall_time_s)).where(
            Candidate.job_id == job_id, Candidate.wall_time_s.is_not(None)
        )
    )
    at = split_point(by_chunk[victim.index], None if mean_s is None else float(mean_s), min_split_s)
    if at is None:
        return []
    new = queries.split_chunk(s, job_id, victim.index, at)
    if new is None:
        return []
    log.info(
        "job %s: chunk %d [%d, %d) gives [%d, %d) to new chunk %d (mean candidate %.2f s)",
        job_id,
        victim.index,
        victim.start,
        new.stop,
        new.start,
        new.stop,
        new.index,
        float(mean_s or 0.0),
    )
    return [int(new.index)]


def split_tail(db: Database, settings: Settings, job_id: str) -> list[int]:
    """After a chunk of ``job_id`` finished (and did not finalize the job): split the job's tail if a worker would
    idle (see the module docstring). Returns the new chunk indices (to enqueue; empty when nothing was split)."""
    if not settings.tail_split:
        return []

    return write_retrying(
        db, settings, f"tail split of job {job_id}", lambda s: _split(s, job_id, settings.tail_split_min_s)
    )
