"""Request-scoped dependencies: a DB session per request (``SessionDep``), the app's settings and executor."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated, Any

from fastapi import Depends, Request
from sqlalchemy.orm import Session

from db.session import Database


def get_database(request: Request) -> Database:
    return request.app.state.db


def get_session(request: Request) -> Iterator[Session]:
    db: Database = request.app.state.db
    with db.session() as session:
        yield session


def get_settings_dep(request: Request) -> Any:
    return request.app.state.settings


def get_executor(request: Request) -> Any:
    return request.app.state.executor


DatabaseDep = Annotated[Database, Depends(get_database)]
SessionDep = Annotated[Session, Depends(get_session)]
SettingsDep = Annotated[Any, Depends(get_settings_dep)]
ExecutorDep = Annotated[Any, Depends(get_executor)]
