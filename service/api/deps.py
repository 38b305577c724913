"""Request-scoped dependencies: a DB session per request (``SessionDep``), the app's settings and executor."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Path, Query, Request
from sqlalchemy.orm import Session

from db.session import Database
from worker.executors import Executor
from worker.settings import Settings


def get_database(request: Request) -> Database:
    return request.app.state.db


def get_session(request: Request) -> Iterator[Session]:
    db: Database = request.app.state.db
    with db.session() as session:
        yield session


def get_settings_dep(request: Request) -> Settings:
    return request.app.state.settings


def get_executor(request: Request) -> Executor:
    return request.app.state.executor


DatabaseDep = Annotated[Database, Depends(get_database)]
SessionDep = Annotated[Session, Depends(get_session)]
SettingsDep = Annotated[Settings, Depends(get_settings_dep)]
ExecutorDep = Annotated[Executor, Depends(get_executor)]


#: Largest id the database stores (64-bit signed); larger path/query values are a 422, never a driver overflow.
MAX_DB_INT = 2**63 - 1
#: Largest list offset accepted (far beyond any table here; keeps OFFSET inside every driver's range).
MAX_OFFSET = 1_000_000_000

IdPath = Annotated[int, Path(ge=1, le=MAX_DB_INT, description="row id")]
RankPath = Annotated[int, Path(ge=1, le=1_000_000, description="grasp rank (1 = best)")]
JobIdPath = Annotated[str, Path(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_-]+$", description="job id")]
OffsetQuery = Annotated[int, Query(ge=0, le=MAX_OFFSET)]
