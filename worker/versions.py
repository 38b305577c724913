"""The software versions recorded with every job for provenance (read from package metadata; nothing imported)."""

from __future__ import annotations

from importlib import metadata

#: The distributions whose versions decide a job's numbers.
DISTRIBUTIONS = ("graspset", "dartpy", "numpy", "scipy", "trimesh", "coacd")


def software_versions() -> dict[str, str]:
    """``{distribution: version}`` of the installed :data:`DISTRIBUTIONS` (missing ones left out)."""
    out: dict[str, str] = {}
    for dist in DISTRIBUTIONS:
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            pass
    return out
