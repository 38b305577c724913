#!/usr/bin/env bash
# The README's first command: the main job on the embedded default (a SQLite file + local worker processes, no
# Redis). Creates .venv if needed, installs graspset and runs, on the shipped mug (80 g, metres; examples/mug.stl)
#   graspset generate examples/mug.stl --units m --mass 0.08 --hand barrett
# with small numbers so it finishes in minutes on two cores, printing the grasp set and where it is stored.
# The job goes to the default store that `graspset serve` and `graspset jobs` open from this directory:
# $GRASPSET_DATA_DIR/graspset.db (default ./graspset-data/graspset.db), unless GRASPSET_DATABASE_URL says otherwise.
# Environment: DEMO_MESH (default examples/mug.stl), DEMO_CANDIDATES, DEMO_SAMPLES, DEMO_WORKERS, PYTHON,
# GRASPSET_DATA_DIR, GRASPSET_DATABASE_URL. Extra arguments go to `graspset generate` (e.g. --json).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
export GRASPSET_DATA_DIR=${GRASPSET_DATA_DIR:-graspset-data}
MESH=${DEMO_MESH:-examples/mug.stl}
CANDIDATES=${DEMO_CANDIDATES:-40}
SAMPLES=${DEMO_SAMPLES:-10}
WORKERS=${DEMO_WORKERS:-2}

if [ ! -x .venv/bin/python ]; then "$PY" -m venv .venv; fi
.venv/bin/pip install -q --disable-pip-version-check -e .

set +e
.venv/bin/graspset generate "$MESH" --units m --mass 0.08 --hand barrett \
  --candidates "$CANDIDATES" --samples "$SAMPLES" --seed 1 --workers "$WORKERS" "$@"
rc=$?
set -e
echo "see it on the dashboard: run .venv/bin/graspset serve here ($PWD) and open http://127.0.0.1:8000/" >&2
exit "$rc"
