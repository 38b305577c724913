#!/usr/bin/env bash
# The README's first command: the main job on the embedded default (a SQLite file + local worker processes, no
# Redis). Creates .venv if needed, installs graspset, writes a generated mug (80 g, seed Table I) as an STL, and runs
#   graspset generate mug.stl --mass 0.08 --hand barrett
# with small numbers so it finishes in minutes on two cores, printing the grasp set and where it is stored.
# Environment: DEMO_DIR (default graspset-data/demo), DEMO_CANDIDATES, DEMO_SAMPLES, DEMO_WORKERS, PYTHON.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
DEMO_DIR=${DEMO_DIR:-graspset-data/demo}
CANDIDATES=${DEMO_CANDIDATES:-40}
SAMPLES=${DEMO_SAMPLES:-10}
WORKERS=${DEMO_WORKERS:-2}

if [ ! -x .venv/bin/python ]; then "$PY" -m venv .venv; fi
.venv/bin/pip install -q --disable-pip-version-check -e .

mkdir -p "$DEMO_DIR"
DEMO_DIR=$(cd "$DEMO_DIR" && pwd)   # absolute, for the SQLite URL
# A thin-walled mug with a handle (outer radius 40 mm, height 95 mm), one watertight body, metres.
.venv/bin/python - "$DEMO_DIR/mug.stl" <<'PYEOF'
import sys

import numpy as np
import trimesh

outer, height, wall, bottom = 0.04, 0.095, 0.004, 0.006
profile = np.array([[0.0, 0.0], [outer, 0.0], [outer, height], [outer - wall, height],
                    [outer - wall, bottom], [0.0, bottom]])
cup = trimesh.creation.revolve(profile, sections=48)
handle = trimesh.creation.torus(major_radius=0.028, minor_radius=0.006, major_sections=32, minor_sections=12)
handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
handle.apply_translation([outer + 0.008, 0.0, height / 2])
mug = trimesh.boolean.union([cup, handle], engine="manifold")
mug.export(sys.argv[1])
print(f"wrote {sys.argv[1]}: {len(mug.faces)} faces, watertight={mug.is_watertight}", file=sys.stderr)
PYEOF

exec .venv/bin/graspset generate "$DEMO_DIR/mug.stl" --mass 0.08 --hand barrett \
  --candidates "$CANDIDATES" --samples "$SAMPLES" --seed 1 --workers "$WORKERS" \
  --db "sqlite:///$DEMO_DIR/graspset.db" "$@"
