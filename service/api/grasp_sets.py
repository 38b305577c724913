"""``/v1/grasp-sets/{id}``: a job's ranked grasps with every score, as JSON or CSV, or exported in the formats other
tools read (ACRONYM HDF5, GraspGen JSON, ``moveit_msgs/Grasp`` JSON; :mod:`service.exports`)."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query, Response

from service import views
from service.api.deps import IdPath, SessionDep
from service.api.problems import problem_responses
from service.api.schemas import GraspSetPublic
from service.api.security import ReadAccess
from service.exports import FORMATS, export_grasp_set

router = APIRouter(prefix="/v1/grasp-sets", tags=["grasp sets"])

ExportFormat = Literal["json", "csv", "acronym", "graspgen", "moveit"]


@router.get(
    "/{grasp_set_id}",
    response_model=GraspSetPublic,
    dependencies=[ReadAccess],
    responses={
        200: {
            "content": {
                "text/csv": {},
                "application/x-hdf5": {},
                "application/json": {},
            },
            "description": "json (default): the grasp set; csv: one row per grasp; acronym: ACRONYM-layout HDF5; "
            "graspgen: GraspGen grasp JSON; moveit: a JSON list of moveit_msgs/Grasp",
        },
        **problem_responses(404),
    },
)
def get_grasp_set(
    grasp_set_id: IdPath,
    session: SessionDep,
    format: Annotated[
        ExportFormat,
        Query(description="json | csv | acronym (HDF5) | graspgen (JSON) | moveit (JSON list of moveit_msgs/Grasp)"),
    ] = "json",
) -> GraspSetPublic | Response:
    """Ranked grasps (rank 1 = best) with all scores and their executable records; ``format`` picks the layout
    (every pose in the object mesh frame, m; the exporters convert to each format's gripper frame)."""
    if format == "json":
        return views.grasp_set_public(session, grasp_set_id)
    out = export_grasp_set(session, grasp_set_id, format)
    return Response(
        out.content,
        media_type=FORMATS[format][0],
        headers={"Content-Disposition": f'attachment; filename="{out.filename}"'},
    )
