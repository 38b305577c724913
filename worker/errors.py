"""The application's error tree (outside ``sim``, whose errors derive from ``sim.errors.SimError``).

Every error a use case of :mod:`worker.commands` raises for its caller derives from :class:`AppError` and carries
what an HTTP front end needs to answer with an RFC 9457 problem (``status``, ``slug``, ``title``, extension members):
``service.api.problems`` maps the whole tree in one handler, the CLI prints ``str(error)``. Failures the worker
records on a job row are problem-shaped dicts made by :func:`job_problem`. Imports nothing of ours.
"""

from __future__ import annotations

from typing import Any


class AppError(Exception):
    """Base of the application errors. ``str(error)`` is the message for people; :meth:`problem_detail` adds the
    hint an API client needs (which endpoint to use instead)."""

    status: int = 500
    slug: str = "internal-error"
    title: str | None = None  # None: the HTTP reason phrase of ``status``
    hint: str | None = None

    def problem_detail(self) -> str:
        return f"{self}; {self.hint}" if self.hint else str(self)

    def problem_extra(self) -> dict[str, Any]:
        """Extension members of the problem body (``errors``, ``job_id`` …)."""
        return {}


class UnknownObject(AppError, LookupError):
    """The job names an object id that is not in the database."""

    status, slug, hint = 422, "unknown-object", "upload it with POST /v1/objects"


class UnknownHand(AppError, LookupError):
    """The job names a hand that is not in the database (see ``GET /v1/hands``)."""

    status, slug, hint = 422, "unknown-hand", "see GET /v1/hands"


class NotFound(AppError, LookupError):
    """No row with this id (a job, a grasp set, an object)."""

    status, slug = 404, "not-found"


class JobNotFound(NotFound):
    """No job with this id."""


class JobFinished(AppError):
    """The job is already terminal (succeeded, failed or canceled), so it cannot be canceled."""

    status, slug = 409, "job-finished"

    def __init__(self, job_id: str, job_status: str) -> None:
        super().__init__(f"job {job_id} is already {job_status}")
        self.job_status = job_status

    def problem_extra(self) -> dict[str, Any]:
        return {"job_status": self.job_status}


class IdempotencyKeyReused(AppError):
    """The ``Idempotency-Key`` was used before for a different job body."""

    status, slug = 409, "idempotency-key-reused"

    def __init__(self, job_id: str) -> None:
        super().__init__("this Idempotency-Key was used for a different job body")
        self.job_id = job_id

    def problem_extra(self) -> dict[str, Any]:
        return {"job_id": self.job_id}


class JobLimitError(AppError, ValueError):
    """The job asks for more than the limits allow, or for something that cannot run. ``errors`` lists each
    problem as ``{"loc": [...], "msg": ...}`` (the shape of request-validation errors)."""

    status, slug, title = 422, "job-limits", "Job outside the limits"

    def __init__(self, errors: list[dict[str, Any]]) -> None:
        self.errors = errors
        super().__init__("; ".join(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in errors[:5]))

    def problem_extra(self) -> dict[str, Any]:
        return {"errors": self.errors}


class UnknownGraspFile(AppError, LookupError):
    """The refinement job names a grasp file id that is not in the database."""

    status, slug, hint = 422, "unknown-grasp-file", "upload it with POST /v1/grasp-files"


class GraspsDoNotFitHand(JobLimitError):
    """The grasps of a refinement job's file cannot be run with its hand (``errors`` lists each grasp)."""

    status, slug, title = 422, "grasps-do-not-fit-hand", "The grasp file does not fit the hand"


class CallbackNotAllowed(AppError, ValueError):
    """The job's ``callback_url`` is malformed or its host is not in the configured allow-list."""

    status, slug, title = 422, "callback-url-not-allowed", "Callback URL not allowed"


def job_problem(title: str, status: int, detail: str) -> dict[str, Any]:
    """The problem-shaped ``jobs.error`` the worker stores when it fails a job (``type`` is ``about:blank``: the
    title says what happened; ``status`` is the HTTP status the failure would have had at submit time)."""
    return {"type": "about:blank", "title": title, "status": status, "detail": detail}
