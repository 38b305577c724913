"""``/v1/hands``: the hands jobs may use."""

from __future__ import annotations

import sqlalchemy as sa
from fastapi import APIRouter

from db.models import Hand
from service.api.deps import SessionDep
from service.api.schemas import HandPublic, HandsPublic
from service.api.security import ReadAccess

router = APIRouter(prefix="/v1/hands", tags=["hands"])


@router.get("", response_model=HandsPublic, dependencies=[ReadAccess])
def list_hands(session: SessionDep) -> HandsPublic:
    rows = session.scalars(sa.select(Hand).order_by(Hand.name)).all()
    data = [
        HandPublic(name=h.name, version=h.version, description=h.description, joint_names=h.joint_names) for h in rows
    ]
    return HandsPublic(data=data, count=len(data))
