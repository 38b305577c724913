# graspset on one host: the API, N workers, Redis (work queue) and PostgreSQL (the store, source of truth).
#   docker compose -f docker/compose.yaml up -d --build
#   docker compose -f docker/compose.yaml up -d --scale worker=4      # more workers on this host
# To scale across hosts, add docker/compose.multihost.yaml on this host (it publishes PostgreSQL and Redis, with
# passwords) and run workers elsewhere pointing at them (see README, "Scale out").

x-graspset-env: &graspset-env
  GRASPSET_DATABASE_URL: postgresql+psycopg://graspset:${POSTGRES_PASSWORD:-graspset}@postgres:5432/graspset
  GRASPSET_REDIS_URL: redis://redis:6379/0
  # Shared by the API and the workers on this host: rendered grasp pictures (dashboard) and decomposition caches.
  GRASPSET_DATA_DIR: /data
  GRASPSET_CACHE_DIR: /data/cache
  # API keys (JSON lists); both empty = an open API, fine while it is published on 127.0.0.1 only.
  GRASPSET_API_KEYS_READ: ${GRASPSET_API_KEYS_READ:-[]}
  GRASPSET_API_KEYS_SUBMIT: ${GRASPSET_API_KEYS_SUBMIT:-[]}

services:
  redis:
    image: redis:7.2-bookworm
    # AOF so queued work survives a Redis restart; noeviction so Redis never silently drops queued jobs.
    command: ["redis-server", "--appendonly", "yes", "--appendfsync", "everysec", "--maxmemory-policy", "noeviction"]
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  postgres:
    image: postgres:16-bookworm
    environment:
      POSTGRES_USER: graspset
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-graspset}
      POSTGRES_DB: graspset
    volumes:
      - pg-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U graspset -d graspset"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  # One-shot: apply the Alembic migrations before the API and the workers start.
  migrate:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: graspset:latest
    command: ["db", "upgrade"]
    environment: *graspset-env
    depends_on:
      postgres:
        condition: service_healthy
    restart: "no"

  api:
    image: graspset:latest
    command: ["serve", "--host", "0.0.0.0", "--port", "8000"]
    environment: *graspset-env
    # Published on 127.0.0.1 only: set GRASPSET_API_BIND=0.0.0.0 to open it to the network (then set API keys:
    # GRASPSET_API_KEYS_READ / GRASPSET_API_KEYS_SUBMIT, see README "REST API").
    ports:
      - "${GRASPSET_API_BIND:-127.0.0.1}:${GRASPSET_API_PORT:-8000}:8000"
    volumes:
      - graspset-data:/data
    depends_on:
      migrate:
        condition: service_completed_successfully
      redis:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "curl", "-fsS", "http://127.0.0.1:8000/healthz"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 20s
    restart: unless-stopped

  worker:
    image: graspset:latest
    command: ["worker", "--max-jobs", "50"]
    environment: *graspset-env
    deploy:
      replicas: ${GRASPSET_WORKERS:-2}
    volumes:
      - graspset-data:/data
    # SIGTERM = warm shutdown (the current chunk finishes); after the grace period the chunk is retried elsewhere.
    stop_grace_period: 2m
    depends_on:
      migrate:
        condition: service_completed_successfully
      redis:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "graspset", "worker", "--check"]
      interval: 30s
      timeout: 10s
      retries: 3
      start_period: 30s
    restart: unless-stopped

volumes:
  redis-data:
  pg-data:
  graspset-data:
