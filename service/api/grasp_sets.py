"""``/v1/grasp-sets/{id}``: a job's ranked grasps with every score, as JSON or CSV."""

from __future__ import annotations

from typing import Annotated, Literal

import sqlalchemy as sa
from fastapi import APIRouter, Query, Response

from db.models import Candidate, GraspSet, GraspSetMember, Hand
from service.api.deps import IdPath, SessionDep
from service.api.grasp_views import grasp_public, grasps_csv
from service.api.problems import ProblemError, problem_responses
from service.api.schemas import GraspSetPublic
from service.api.security import ReadAccess

router = APIRouter(prefix="/v1/grasp-sets", tags=["grasp sets"])


def load_grasp_set(session, grasp_set_id: int) -> GraspSetPublic:
    row = session.execute(
        sa.select(GraspSet, Hand.name).join(Hand, Hand.id == GraspSet.hand_id).where(GraspSet.id == grasp_set_id)
    ).first()
    if row is None:
        raise ProblemError(404, "not-found", f"no grasp set {grasp_set_id}")
    gs, hand_name = row
    members = session.execute(
        sa.select(GraspSetMember.rank, Candidate)
        .join(Candidate, Candidate.id == GraspSetMember.candidate_id)
        .where(GraspSetMember.grasp_set_id == gs.id)
        .order_by(GraspSetMember.rank)
    ).all()
    return GraspSetPublic(
        id=gs.id,
        job_id=gs.job_id,
        object_id=gs.object_id,
        hand=hand_name,
        rule=gs.rule,
        n_members=gs.n_members,
        created_at=gs.created_at,
        grasps=[grasp_public(c, rank) for rank, c in members],
        links={
            "self": f"/v1/grasp-sets/{gs.id}",
            "job": f"/v1/jobs/{gs.job_id}",
            "csv": f"/v1/grasp-sets/{gs.id}?format=csv",
        },
    )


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
    gs = load_grasp_set(session, grasp_set_id)
    if format == "csv":
        return Response(
            grasps_csv(gs.grasps),
            media_type="text/csv",
            headers={"Content-Disposition": f'attachment; filename="grasp-set-{gs.id}.csv"'},
        )
    return gs
