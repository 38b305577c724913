"""Robot hands as engine-neutral :class:`HandSpec` descriptions (frames documented in :mod:`.spec`).

Every hand is a URDF plus a hand file (:mod:`.handfile`), built by :mod:`.loader`; the built-in ones ship in
``sim/hands/data/`` with their sources and licences.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

from ..errors import InvalidHand
from .loader import load_hand_file
from .spec import BoxGeom, HandSpec, JointSpec, LinkSpec, MotorSpec, PreshapeDof

DATA_DIR = Path(__file__).parent / "data"

#: The built-in hands' hand files.
BUILT_IN_HAND_FILES: dict[str, Path] = {
    "barrett": DATA_DIR / "bh280" / "bh280.hand.toml",
    "parallel_jaw": DATA_DIR / "franka" / "franka_hand.hand.toml",
    "robotiq_2f85": DATA_DIR / "robotiq_2f85" / "robotiq_2f85.hand.toml",
}
HAND_NAMES: tuple[str, ...] = tuple(BUILT_IN_HAND_FILES)


@cache
def get_hand(name: str) -> HandSpec:
    """The built-in hand ``name`` (one of :data:`HAND_NAMES`); raises :class:`InvalidHand` otherwise."""
    try:
        path = BUILT_IN_HAND_FILES[name]
    except KeyError:
        raise InvalidHand(f"unknown hand {name!r}; built-in hands: {', '.join(HAND_NAMES)}") from None
    return load_hand_file(path, source="built-in")


__all__ = [
    "BUILT_IN_HAND_FILES",
    "HAND_NAMES",
    "get_hand",
    "load_hand_file",
    "HandSpec",
    "JointSpec",
    "LinkSpec",
    "MotorSpec",
    "PreshapeDof",
    "BoxGeom",
]
