"""A contact between a hand link and the object or the table, in the object mesh frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Contact:
    """One contact point.

    ``point`` (m) and ``normal`` (unit, pointing *out of the object*, toward the hand) are in the object mesh frame.
    ``depth`` is the penetration depth (m). ``force`` is the contact force on the object (N, object mesh frame)
    when a dynamic trial measured it, else None. ``other`` is ``"object"`` or ``"table"``.
    """

    link: str
    other: str
    point: np.ndarray
    normal: np.ndarray
    depth: float = 0.0
    force: np.ndarray | None = None

    def to_json(self) -> dict:
        return {
            "link": self.link,
            "other": self.other,
            "point": [float(x) for x in self.point],
            "normal": [float(x) for x in self.normal],
            "depth": float(self.depth),
            "force": None if self.force is None else [float(x) for x in self.force],
        }
