#!/usr/bin/env bash
# The README's test command: installs what the tests need, checks style, import boundaries and types (ruff format,
# ruff check, mypy; configured in pyproject.toml), starts throwaway Redis and PostgreSQL servers when their binaries
# exist (else uses GRASPSET_REDIS_URL / GRASPSET_TEST_PG_URL as given), runs pytest. A lint or type failure fails the
# script (after pytest has run, so one run reports both); otherwise the exit code is pytest's.
# Extra arguments go to pytest, e.g. `scripts/test.sh -m slow` or `scripts/test.sh tests/unit`.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
PY=${PYTHON:-python3}

if [ ! -x .venv/bin/python ]; then "$PY" -m venv .venv; fi
.venv/bin/pip install -q --disable-pip-version-check -e '.[test]'

# Headless Chromium for the dashboard's browser test (Debian's package; the test skips if none is found).
if ! command -v chromium >/dev/null 2>&1 && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 \
   && [ -z "${GRASPSET_NO_APT:-}" ]; then
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) \
    || echo "warning: could not install chromium; browser tests will skip"
fi

# Lint and types first: fast, and a failure here is a failure of the whole command.
lint_failed=0
.venv/bin/ruff format --check --force-exclude --quiet . || { echo "ruff format: run 'ruff format .'" >&2; lint_failed=1; }
.venv/bin/ruff check --force-exclude --quiet . || lint_failed=1
.venv/bin/mypy || lint_failed=1

RUN=$(mktemp -d /tmp/graspset-test.XXXXXX)
cleanup() {
  if [ -f "$RUN/redis.pid" ]; then kill "$(cat "$RUN/redis.pid")" 2>/dev/null || true; fi
  if [ -d "$RUN/pg" ]; then
    if [ "$(id -u)" = 0 ]; then runuser -u postgres -- "$PGBIN/pg_ctl" -D "$RUN/pg" -m immediate stop >/dev/null 2>&1 || true
    else "$PGBIN/pg_ctl" -D "$RUN/pg" -m immediate stop >/dev/null 2>&1 || true; fi
  fi
  rm -rf "$RUN"
}
trap cleanup EXIT
free_port() { .venv/bin/python -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }

# Redis: a private server on a free port (DB 9), or the URL given.
if command -v redis-server >/dev/null 2>&1; then
  RPORT=$(free_port)
  redis-server --port "$RPORT" --bind 127.0.0.1 --save "" --appendonly no --dir "$RUN" \
    --daemonize yes --pidfile "$RUN/redis.pid" --logfile "$RUN/redis.log" --maxmemory-policy noeviction
  export GRASPSET_REDIS_URL="redis://127.0.0.1:$RPORT/9"
  for _ in $(seq 50); do redis-cli -p "$RPORT" ping >/dev/null 2>&1 && break; sleep 0.1; done
fi

# PostgreSQL: a private cluster on a free port, or the URL given (tests create and drop their own database).
PGBIN=$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -1 || true)
if [ -n "$PGBIN" ] && [ -x "$PGBIN/initdb" ]; then
  PPORT=$(free_port)
  mkdir -p "$RUN/pg" "$RUN/pgsock"
  as_pg() { if [ "$(id -u)" = 0 ]; then runuser -u postgres -- "$@"; else "$@"; fi; }
  [ "$(id -u)" = 0 ] && chown postgres "$RUN" "$RUN/pg" "$RUN/pgsock" && chmod 755 "$RUN"
  as_pg "$PGBIN/initdb" -D "$RUN/pg" -U postgres -A trust >/dev/null
  as_pg "$PGBIN/pg_ctl" -D "$RUN/pg" -l "$RUN/pg.log" -w \
    -o "-p $PPORT -k $RUN/pgsock -c listen_addresses=127.0.0.1 -c fsync=off -c max_connections=200" start >/dev/null
  export GRASPSET_TEST_PG_URL="postgresql+psycopg://postgres@127.0.0.1:$PPORT/postgres"
elif [ -n "${GRASPSET_DATABASE_URL:-}" ] && [[ "$GRASPSET_DATABASE_URL" == postgresql* ]]; then
  export GRASPSET_TEST_PG_URL="$GRASPSET_DATABASE_URL"
fi
# The tests choose their own databases; an inherited default must not leak into them.
unset GRASPSET_DATABASE_URL

mkdir -p "$ROOT/test-artifacts"
set +e
.venv/bin/python -m pytest "$@"
rc=$?
set -e
if [ "$rc" = 5 ]; then
  echo "pytest collected no tests: treating that as a failure" >&2
  exit 1
fi
if [ "$rc" = 0 ] && [ "$lint_failed" = 1 ]; then
  echo "lint or type check failed (see above)" >&2
  exit 1
fi
exit "$rc"
