# The database/queue host of a multi-host deployment: the one-host compose file plus PostgreSQL and Redis published
# so worker hosts can reach them, both with passwords. Use it on a private network (or firewall 5432/6379 to the
# worker hosts); GRASPSET_PUBLISH_BIND picks the interface (default: all).
#
#   export POSTGRES_PASSWORD=… REDIS_PASSWORD=…
#   docker compose -f docker/compose.yaml -f docker/compose.multihost.yaml up -d --build
#
# Worker hosts then use
#   GRASPSET_DATABASE_URL=postgresql+psycopg://graspset:$POSTGRES_PASSWORD@<this host>:5432/graspset
#   GRASPSET_REDIS_URL=redis://:$REDIS_PASSWORD@<this host>:6379/0

x-graspset-env: &graspset-env
  GRASPSET_REDIS_URL: redis://:${REDIS_PASSWORD:?set REDIS_PASSWORD}@redis:6379/0

services:
  redis:
    command: ["redis-server", "--appendonly", "yes", "--appendfsync", "everysec", "--maxmemory-policy", "noeviction",
              "--requirepass", "${REDIS_PASSWORD:?set REDIS_PASSWORD}"]
    environment:
      REDISCLI_AUTH: ${REDIS_PASSWORD:?set REDIS_PASSWORD}   # lets the health check's redis-cli authenticate
    ports:
      - "${GRASPSET_PUBLISH_BIND:-0.0.0.0}:6379:6379"

  postgres:
    environment:
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}
    ports:
      - "${GRASPSET_PUBLISH_BIND:-0.0.0.0}:5432:5432"

  migrate:
    environment: *graspset-env
  api:
    environment: *graspset-env
  worker:
    environment: *graspset-env
