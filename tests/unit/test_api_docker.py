"""docker/compose.yaml: the services the deployment needs, and `docker compose config` when a client exists."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
COMPOSE = ROOT / "docker" / "compose.yaml"


def _compose_cmd() -> list[str] | None:
    if shutil.which("docker"):
        probe = subprocess.run(["docker", "compose", "version"], capture_output=True, text=True)
        if probe.returncode == 0:
            return ["docker", "compose"]
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    return None


def test_compose_config_validates():
    cmd = _compose_cmd()
    if cmd is None:
        pytest.skip("no docker compose client on this machine")
    out = subprocess.run([*cmd, "-f", str(COMPOSE), "config"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    rendered = out.stdout
    for service in ("redis:", "postgres:", "api:", "worker:", "migrate:"):
        assert f"  {service}" in rendered
    assert "noeviction" in rendered and "appendonly" in rendered
    assert rendered.count("healthcheck:") >= 4


def test_compose_file_declares_the_deployment():
    text = COMPOSE.read_text()
    # Redis: AOF on and never evict queued work; a scalable worker; health checks on every long-running service.
    assert '"--appendonly", "yes"' in text and '"--maxmemory-policy", "noeviction"' in text
    assert "replicas: ${GRASPSET_WORKERS:-2}" in text
    assert text.count("healthcheck:") == 4
    assert "GRASPSET_DATABASE_URL: postgresql+psycopg://" in text and "GRASPSET_REDIS_URL: redis://redis:6379/0" in text
    dockerfile = (ROOT / "docker" / "Dockerfile").read_text()
    assert 'ENTRYPOINT ["graspset"]' in dockerfile and "pip install --no-deps ." in dockerfile


def test_docker_build_context_and_layers():
    """.dockerignore keeps .venv/.git/data out; dependencies are installed before the sources are copied."""
    ignore = (ROOT / ".dockerignore").read_text().split()
    assert (
        ignore[ignore.index("*")] == "*"
        and "!sim/" in ignore
        and ".venv" not in " ".join(line for line in ignore if line.startswith("!"))
    )
    dockerfile = (ROOT / "docker" / "Dockerfile").read_text()
    deps = dockerfile.index("pip install -r /tmp/requirements.txt")
    assert deps < dockerfile.index("COPY sim ./sim") < dockerfile.index("pip install --no-deps .")
    assert dockerfile.index("COPY pyproject.toml") < deps


def test_api_published_on_localhost_unless_configured():
    text = COMPOSE.read_text()
    assert '"${GRASPSET_API_BIND:-127.0.0.1}:${GRASPSET_API_PORT:-8000}:8000"' in text
    # the one-host file publishes neither Redis nor PostgreSQL; the multi-host override does, with passwords
    assert "6379:6379" not in text and "5432:5432" not in text
    multi = (ROOT / "docker" / "compose.multihost.yaml").read_text()
    assert "6379:6379" in multi and "5432:5432" in multi
    assert "--requirepass" in multi and "${POSTGRES_PASSWORD:?" in multi
    readme = (ROOT / "README.md").read_text()
    assert "docker/compose.multihost.yaml" in readme and "graspset db upgrade" in readme
