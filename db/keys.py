"""Stable keys of stored data: a grasp's identity across jobs and a job's scoring-settings hash.

Both are data (stored in ``candidates.grasp_key`` and ``jobs.settings_hash`` and backfilled by migration 0005), so
their definitions never change: a new definition needs a new column and a migration.

* :func:`grasp_key` — the same grasp of the same hand on the same object, whichever job evaluated it: the hand pose
  ``T_obj_hand`` (metres) and the preshape joints, each rounded to 1e-6 (a micrometre / a microradian), hashed. Two
  jobs that sample the same candidate (same seed) or a refinement job re-scoring a grasp file give the same key.
* :func:`settings_hash` — what decides how a candidate is *scored*: the trial profile and overrides, the
  uncertainty model and the early-termination policy of the stored job body. Not the seed, the sampling, the
  selection or the chunking: jobs that differ only in those score a grasp the same way (up to the random draws).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from typing import Any

#: Job-body groups that change how a candidate is scored (see the module docstring).
SCORING_GROUPS = ("profile", "trial", "uncertainty", "early_termination")
#: Rounding quantum of poses (m, and the dimensionless rotation entries) and joints (rad or m).
QUANTUM = 1e-6


def _q(value: float) -> int:
    return int(round(float(value) / QUANTUM))


def grasp_key(pose: Sequence[Sequence[float]], joints: Mapping[str, float] | None) -> str:
    """32 hex digits identifying a grasp: the top three rows of the 4×4 ``pose`` and the ``joints`` by name."""
    rows = [[_q(v) for v in row] for row in list(pose)[:3]]
    js = sorted((str(k), _q(v)) for k, v in (joints or {}).items())
    text = json.dumps([rows, js], separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def settings_hash(stored_settings: Mapping[str, Any]) -> str:
    """64 hex digits: the sha256 of the scoring groups of a stored job body, as canonical JSON."""
    picked = {k: stored_settings.get(k) for k in SCORING_GROUPS}
    text = json.dumps(picked, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def profile_of(stored_settings: Mapping[str, Any]) -> str:
    """The trial-settings profile of a stored job body (``default`` when the body predates profiles)."""
    return str(stored_settings.get("profile") or "default")
