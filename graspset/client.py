"""A small client of the graspset REST API (``graspset serve``): upload a mesh or a grasp file, submit a job, wait for
it with progress, fetch the best grasps, export a grasp set.

Every method returns the API's JSON as plain ``dict``/``list`` (see the README's "REST API" section and ``/docs``);
an error answer raises :class:`GraspsetError` carrying the RFC 9457 problem body. Units as in the API: metres,
kilograms, poses ``T_obj_hand`` in the object mesh frame.

    from graspset import Client

    c = Client("http://127.0.0.1:8000")
    obj = c.upload_object("mug.stl", units="m", mass_kg=0.08, mu_hand=0.47, mu_table=0.19)
    job = c.wait(c.submit(obj["id"], "barrett", sampling={"n_candidates": 40, "seed": 1})["id"], progress=True)
    best = c.top_grasps(obj["id"], "barrett", min_dbu=0.9, limit=10)["data"]
    c.export(job["grasp_set_id"], "csv", "mug-grasps.csv")
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

import httpx

TERMINAL = ("succeeded", "failed", "canceled")


class GraspsetError(Exception):
    """An error answer of the API: ``status`` (HTTP), ``problem`` (the problem+json body, or ``{}``), ``slug`` (the
    last part of the problem ``type``, e.g. ``invalid-mesh``)."""

    def __init__(self, status: int, problem: dict[str, Any], text: str = "") -> None:
        self.status, self.problem = status, problem
        self.slug = str(problem.get("type", "")).rsplit(":", 1)[-1] or None
        super().__init__(f"HTTP {status} {self.slug or ''}: {problem.get('detail') or text[:300]}".strip())


class Client:
    """A graspset API at ``base_url``; ``api_key`` is sent as ``X-API-Key`` (when the server has keys)."""

    def __init__(self, base_url: str = "http://127.0.0.1:8000", *, api_key: str | None = None, timeout_s: float = 60.0):
        headers = {"X-API-Key": api_key} if api_key else {}
        self._http = httpx.Client(base_url=base_url.rstrip("/"), headers=headers, timeout=timeout_s)

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- plumbing
    def _call(self, method: str, path: str, **kw: Any) -> httpx.Response:
        r = self._http.request(method, path, **kw)
        if r.status_code >= 400:
            try:
                problem = r.json()
            except ValueError:
                problem = {}
            raise GraspsetError(r.status_code, problem if isinstance(problem, dict) else {}, r.text)
        return r

    def _json(self, method: str, path: str, **kw: Any) -> Any:
        return self._call(method, path, **kw).json()

    @staticmethod
    def _file(source: str | Path | bytes | IO[bytes], name: str | None) -> tuple[str, bytes]:
        if isinstance(source, (str, Path)):
            return (name or Path(source).name, Path(source).read_bytes())
        if isinstance(source, bytes):
            return (name or "upload", source)
        return (name or Path(getattr(source, "name", "upload")).name, source.read())

    # -- uploads
    def upload_object(
        self,
        mesh: str | Path | bytes | IO[bytes],
        *,
        units: str,
        mass_kg: float,
        mu_hand: float | None = None,
        mu_table: float | None = None,
        name: str | None = None,
        filename: str | None = None,
        allow_multiple_bodies: bool = False,
    ) -> dict[str, Any]:
        """``POST /v1/objects``: a mesh file (path, bytes or file object; ``filename`` names bytes, e.g. "mug.stl")
        with the unit of its coordinates, mass (kg) and frictions. Returns the object (the stored one for a known
        mesh)."""
        form: dict[str, Any] = {
            "units": units,
            "mass_kg": str(mass_kg),
            "allow_multiple_bodies": str(allow_multiple_bodies).lower(),
        }
        for key, value in (("mu_hand", mu_hand), ("mu_table", mu_table), ("name", name)):
            if value is not None:
                form[key] = str(value)
        return self._json("POST", "/v1/objects", files={"file": self._file(mesh, filename)}, data=form)

    def upload_grasp_file(
        self, grasps: str | Path | bytes | IO[bytes], *, format: str | None = None, filename: str | None = None
    ) -> dict[str, Any]:
        """``POST /v1/grasp-files``: our JSON grasp file or an ACRONYM HDF5 file. Returns its metadata (``id``)."""
        data = {"format": format} if format else {}
        return self._json("POST", "/v1/grasp-files", files={"file": self._file(grasps, filename)}, data=data)

    # -- jobs
    def submit(self, object_id: int, hand: str, *, idempotency_key: str | None = None, **groups: Any) -> dict[str, Any]:
        """``POST /v1/jobs`` with ``object_id``, ``hand`` and any job-body groups as keyword arguments
        (``sampling={...}``, ``uncertainty={...}``, ``selection={...}``, ``grasp_file={"id": ...}``,
        ``callback_url=...``). Returns the queued job (``id``)."""
        headers = {"Idempotency-Key": idempotency_key} if idempotency_key else {}
        return self._json("POST", "/v1/jobs", json={"object_id": object_id, "hand": hand, **groups}, headers=headers)

    def refine(self, object_id: int, hand: str, grasps: str | Path | bytes, **groups: Any) -> dict[str, Any]:
        """Upload a grasp file and submit a refinement job that scores its grasps (in file order)."""
        gf = self.upload_grasp_file(grasps)
        return self.submit(object_id, hand, grasp_file={"id": gf["id"], **groups.pop("grasp_file", {})}, **groups)

    def job(self, job_id: str) -> dict[str, Any]:
        return self._json("GET", f"/v1/jobs/{job_id}")

    def cancel(self, job_id: str) -> dict[str, Any]:
        return self._json("DELETE", f"/v1/jobs/{job_id}")

    def wait(
        self,
        job_id: str,
        *,
        timeout_s: float | None = None,
        poll_s: float = 1.0,
        progress: bool = False,
        on_progress: Callable[[dict[str, Any]], None] | None = None,
    ) -> dict[str, Any]:
        """Poll the job until it is succeeded, failed or canceled and return it; ``TimeoutError`` after
        ``timeout_s``. ``progress=True`` draws a progress line on stderr; ``on_progress(job)`` sees every poll."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            job = self.job(job_id)
            if on_progress is not None:
                on_progress(job)
            if progress:
                _draw(job)
            if job["status"] in TERMINAL:
                return job
            if deadline is not None and time.monotonic() > deadline:
                raise TimeoutError(f"job {job_id} still {job['status']} after {timeout_s} s")
            time.sleep(poll_s)

    # -- results
    def top_grasps(
        self,
        object_id: int,
        hand: str,
        *,
        limit: int = 30,
        order_by: str = "dcu",
        min_dbu: float | None = None,
        min_success_lo: float | None = None,
        **filters: Any,
    ) -> dict[str, Any]:
        """``GET /v1/objects/{id}/grasps``: the best grasps (one per distinct grasp, newest score) with provenance;
        more filters as keyword arguments (``min_dcu``, ``min_success``, ``job_id``, ``profile``, ``settings_hash``,
        ``offset``, ``cursor``, ``distinct``, ``count_limit``). Returns ``{"data", "count", "count_is_lower_bound",
        "limit", "offset", "next_cursor"}``: ``count`` is exact up to ``count_limit`` (server default 1000), beyond it
        ``count_is_lower_bound`` is true."""
        params = {
            "hand": hand,
            "limit": limit,
            "order_by": order_by,
            "min_dbu": min_dbu,
            "min_success_lo": min_success_lo,
        }
        params.update(filters)
        return self._json(
            "GET", f"/v1/objects/{object_id}/grasps", params={k: v for k, v in params.items() if v is not None}
        )

    def iter_grasps(
        self, object_id: int, hand: str, *, page_size: int = 500, **filters: Any
    ) -> Iterator[dict[str, Any]]:
        """Every grasp the planner query matches, following ``next_cursor`` page by page."""
        cursor = None
        while True:
            page = self.top_grasps(object_id, hand, limit=page_size, cursor=cursor, **filters)
            yield from page["data"]
            cursor = page.get("next_cursor")
            if not cursor:
                return

    def grasp_set(self, grasp_set_id: int) -> dict[str, Any]:
        return self._json("GET", f"/v1/grasp-sets/{grasp_set_id}")

    def export(self, grasp_set_id: int, format: str = "json", out: str | Path | None = None) -> bytes:
        """``GET /v1/grasp-sets/{id}?format=…`` (json, csv and the formats the server adds: acronym, graspgen,
        moveit). Returns the bytes, and writes them to ``out`` when given."""
        data = self._call("GET", f"/v1/grasp-sets/{grasp_set_id}", params={"format": format}).content
        if out is not None:
            Path(out).write_bytes(data)
        return data


def _draw(job: dict[str, Any]) -> None:
    """One progress line on stderr (redrawn in place on a terminal, a new line otherwise)."""
    done, planned = job["counts"]["candidates_done"], job["counts"]["candidates_planned"] or 0
    width = 30
    filled = int(width * done / planned) if planned else 0
    rate = f", {job['trials_per_s']:.1f} trials/s" if job.get("trials_per_s") else ""
    eta = f", ETA {job['eta_s']:.0f} s" if job.get("eta_s") else ""
    bar = "#" * filled + "." * (width - filled)
    line = f"job {job['id'][:8]} {job['status']:<9} [{bar}] {done}/{planned} candidates, {job['trials_done']} trials"
    line += rate + eta
    tty = sys.stderr.isatty()
    end = "\n" if not tty or job["status"] in TERMINAL else ""
    print(("\r" if tty else "") + line, end=end, file=sys.stderr, flush=True)
