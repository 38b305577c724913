"""Servers a fault test may stop and restart: a private PostgreSQL cluster and a private Redis server, each on a free
port in a temporary directory (never the machine's shared servers, nor the test command's). Plus the row counts a
fault test reports: submitted / succeeded / lost / duplicated."""

from __future__ import annotations

import glob
import os
import shutil
import socket
import subprocess
import time
from pathlib import Path

import sqlalchemy as sa

from db.models import Candidate, GraspSet, Job, JobStatus, Trial


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _pg_bin() -> str | None:
    dirs = sorted(glob.glob("/usr/lib/postgresql/*/bin"))
    return dirs[-1] if dirs and os.path.exists(os.path.join(dirs[-1], "initdb")) else None


class PrivatePostgres:
    """``initdb`` + ``pg_ctl`` on a free port; :meth:`stop` / :meth:`start` for outages."""

    def __init__(self, root: Path) -> None:
        self.bin = _pg_bin()
        if self.bin is None:
            raise RuntimeError("no PostgreSQL binaries")
        self.root = Path(root)
        self.data = self.root / "pg"
        self.sock = self.root / "pgsock"
        self.port = free_port()
        self.root.mkdir(parents=True, exist_ok=True)
        self.data.mkdir()
        self.sock.mkdir()
        if os.geteuid() == 0:
            shutil.chown(self.root, "postgres")
            shutil.chown(self.data, "postgres")
            shutil.chown(self.sock, "postgres")
            os.chmod(self.root, 0o755)
        self._run("initdb", "-D", str(self.data), "-U", "postgres", "-A", "trust")
        self.start()

    def _run(self, tool: str, *args: str) -> None:
        cmd = [os.path.join(self.bin, tool), *args]
        if os.geteuid() == 0:
            cmd = ["runuser", "-u", "postgres", "--", *cmd]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=120)

    @property
    def url(self) -> str:
        return f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/postgres"

    def start(self) -> None:
        self._run(
            "pg_ctl",
            "-D",
            str(self.data),
            "-l",
            str(self.root / "pg.log"),
            "-w",
            "-o",
            f"-p {self.port} -k {self.sock} -c listen_addresses=127.0.0.1 -c fsync=off -c max_connections=100",
            "start",
        )

    def stop(self, mode: str = "fast") -> None:
        self._run("pg_ctl", "-D", str(self.data), "-m", mode, "-w", "stop")

    def close(self) -> None:
        try:
            self.stop("immediate")
        except Exception:  # noqa: BLE001 - already stopped
            pass


class PrivateRedis:
    """A ``redis-server`` on a free port; restartable with AOF on or off."""

    def __init__(self, root: Path, *, aof: bool) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.port = free_port()
        self.aof = aof
        self.proc: subprocess.Popen | None = None
        self.start()

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def start(self) -> None:
        self.proc = subprocess.Popen(
            [
                "redis-server",
                "--port",
                str(self.port),
                "--bind",
                "127.0.0.1",
                "--save",
                "",
                "--appendonly",
                "yes" if self.aof else "no",
                "--appendfsync",
                "always",
                "--dir",
                str(self.root),
                "--maxmemory-policy",
                "noeviction",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        import redis

        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            try:
                if redis.Redis(port=self.port, socket_connect_timeout=0.5).ping():
                    return
            except redis.RedisError:
                time.sleep(0.1)
        raise RuntimeError("redis did not start")

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()  # SIGTERM: with AOF on, the file is complete (appendfsync always)
            self.proc.wait(timeout=20)
        self.proc = None

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=20)
        self.proc = None

    def close(self) -> None:
        self.kill()


def row_report(db, job_ids: list[str]) -> dict[str, int]:
    """submitted / succeeded / failed (with a reason) / lost (still open, or succeeded with holes) /
    duplicated (more than one row for a (job, candidate index), (candidate, trial index) or grasp set per job)."""
    out = {"submitted": len(job_ids), "succeeded": 0, "lost": 0, "duplicated": 0, "failed": 0}
    with db.session() as s:
        for job_id in job_ids:
            job = s.get(Job, job_id)
            status = JobStatus(job.status)
            out["succeeded"] += status == JobStatus.succeeded
            out["failed"] += status == JobStatus.failed
            idx = s.scalars(sa.select(Candidate.index).where(Candidate.job_id == job_id)).all()
            dup = len(idx) - len(set(idx))
            dup += len(
                s.execute(
                    sa.select(Trial.candidate_id, Trial.trial_index)
                    .join(Candidate, Trial.candidate_id == Candidate.id)
                    .where(Candidate.job_id == job_id)
                    .group_by(Trial.candidate_id, Trial.trial_index)
                    .having(sa.func.count() > 1)
                ).all()
            )
            n_sets = s.scalar(sa.select(sa.func.count()).select_from(GraspSet).where(GraspSet.job_id == job_id))
            dup += max(n_sets - 1, 0)
            pending = s.scalar(
                sa.select(sa.func.count())
                .select_from(Candidate)
                .where(Candidate.job_id == job_id, Candidate.status == "pending")
            )
            missing = max(job.candidates_planned - len(set(idx)), 0)
            # Lost = silently lost: a job still open (hung) or "succeeded" with holes. A job failed with its
            # reason is counted under "failed".
            lost = (not status.is_terminal) or (
                status == JobStatus.succeeded and (pending > 0 or missing > 0 or n_sets == 0)
            )
            out["lost"] += bool(lost)
            out["duplicated"] += dup
    return out
