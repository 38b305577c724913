"""``/v1/grasp-sets/{id}``: a job's ranked grasps with every score, as JSON or CSV."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query, Response

from service import views
from service.api.deps import IdPath, SessionDep
from service.api.grasp_views import grasps_csv
from service.api.problems import problem_responses
from service.api.schemas import GraspSetPublic
from service.api.security import ReadAccess

router = APIRouter(prefix="/v1/grasp-sets", tags=["grasp sets"])


@router.get(
    "/{grasp_set_id}",
    response_model=GraspSetPublic,
    dependencies=[ReadAccess],
    responses={200: {"content": {"text/csv": {}}}, **problem_responses(404)},
)
def get_grasp_set(
    grasp_set_id: IdPath, session: SessionDep, format: Annotated[Literal["json", "csv"], Query()] = "json"
) -> GraspSetPublic | Response:
    """Ranked grasps (rank 1 = best) with all scores; ``format=csv`` gives one row per grasp."""
    gs = views.grasp_set_public(session, grasp_set_id)
    if format == "csv":
        return Response(
            grasps_csv(gs.grasps),
            media_type="text/csv",
            headers={"Content-Disposition": f'attachment; filename="grasp-set-{gs.id}.csv"'},
        )
    return gs
