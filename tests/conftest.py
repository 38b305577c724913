"""Shared fixtures: generated test objects (never ../shared), and the real services the test command started."""

from __future__ import annotations

import os
import shutil
import tempfile
import uuid

import numpy as np
import pytest
import trimesh

ARTIFACTS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "test-artifacts")
_TEST_DATA_ROOT: str | None = None


def pytest_configure(config: pytest.Config) -> None:
    """Tests write only under temporary directories: every process of the session — in-process ``Settings()``,
    the API under test, RQ workers started with ``cwd`` = the checkout (they render grasp pictures into
    ``<data dir>/artefacts`` when they finalize a job) — gets ``GRASPSET_DATA_DIR`` in a fresh temporary directory
    instead of the default ``./graspset-data``, which is the checkout's when run from its root. Set here, before any
    test module reads the settings, and overriding a developer's own ``GRASPSET_DATA_DIR``."""
    global _TEST_DATA_ROOT
    _TEST_DATA_ROOT = tempfile.mkdtemp(prefix="graspset-tests-")
    os.environ["GRASPSET_DATA_DIR"] = os.path.join(_TEST_DATA_ROOT, "data")


def pytest_unconfigure(config: pytest.Config) -> None:
    if _TEST_DATA_ROOT:
        shutil.rmtree(_TEST_DATA_ROOT, ignore_errors=True)


def make_box(extents=(0.05, 0.09, 0.14)) -> trimesh.Trimesh:
    """A Pop-Tarts-like box (seed Table I), metres, centred on the origin."""
    return trimesh.creation.box(extents=extents)


def make_cylinder(radius=0.0365, height=0.2) -> trimesh.Trimesh:
    """A Fuze-bottle-like cylinder (seed Table I), metres, centred on the origin, axis +Z."""
    return trimesh.creation.cylinder(radius=radius, height=height, sections=48)


def make_mug(outer_radius=0.04, height=0.095, wall=0.004, bottom=0.006) -> trimesh.Trimesh:
    """A thin-walled mug with a handle (seed Table I: plastic mug, 80 g), metres, base at z = 0, axis +Z.

    Built as one watertight body: an annular wall + bottom (a revolved profile) and a torus-segment handle
    merged by a boolean union (manifold3d).
    """
    r_in = outer_radius - wall
    profile = np.array(
        [
            [0.0, 0.0],
            [outer_radius, 0.0],
            [outer_radius, height],
            [r_in, height],
            [r_in, bottom],
            [0.0, bottom],
        ]
    )
    cup = trimesh.creation.revolve(profile, sections=48)
    handle = trimesh.creation.torus(major_radius=0.028, minor_radius=0.006, major_sections=32, minor_sections=12)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([outer_radius + 0.008, 0.0, height / 2])
    # Cut the part of the torus that would sit inside the cup so the union is a clean single body.
    mug = trimesh.boolean.union([cup, handle], engine="manifold")
    assert mug.is_volume and mug.body_count == 1
    return mug


@pytest.fixture(scope="session")
def box_mesh() -> trimesh.Trimesh:
    return make_box()


@pytest.fixture(scope="session")
def cylinder_mesh() -> trimesh.Trimesh:
    return make_cylinder()


@pytest.fixture(scope="session")
def mug_mesh() -> trimesh.Trimesh:
    return make_mug()


@pytest.fixture(scope="session")
def artifacts_dir() -> str:
    os.makedirs(ARTIFACTS, exist_ok=True)
    return ARTIFACTS


@pytest.fixture(scope="session")
def redis_url() -> str:
    """The Redis the test command started (a dedicated DB number); skip if there is none."""
    url = os.environ.get("GRASPSET_REDIS_URL")
    if not url:
        pytest.skip("no Redis: run the tests through scripts/test.sh or set GRASPSET_REDIS_URL")
    return url


def _postgres_database(prefix: str):
    """Generator body: a new, empty PostgreSQL database on the test command's server, dropped afterwards."""
    admin = os.environ.get("GRASPSET_TEST_PG_URL")
    if not admin:
        pytest.skip("no PostgreSQL: run the tests through scripts/test.sh or set GRASPSET_TEST_PG_URL")
    import sqlalchemy as sa

    name = f"{prefix}_{uuid.uuid4().hex[:10]}"
    engine = sa.create_engine(admin, isolation_level="AUTOCOMMIT")
    with engine.connect() as conn:
        conn.execute(sa.text(f'CREATE DATABASE "{name}"'))
    url = engine.url.set(database=name).render_as_string(hide_password=False)
    try:
        yield url
    finally:
        from worker import runtime

        runtime.reset()  # close this process's pooled connections to it
        with engine.connect() as conn:
            conn.execute(sa.text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        engine.dispose()


@pytest.fixture(scope="session")
def postgres_url():
    """A freshly created PostgreSQL database shared by the session's tests, dropped afterwards; skip if no server."""
    yield from _postgres_database("graspset_test")


@pytest.fixture()
def pg_url():
    """A new, empty PostgreSQL database for one test (tests that count every row or kill workers use it, so they
    never share the session's tables), dropped afterwards."""
    yield from _postgres_database("graspset_sd")
