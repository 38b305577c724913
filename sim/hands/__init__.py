"""Built-in robot hands as engine-neutral :class:`HandSpec` descriptions (frames documented in :mod:`.spec`)."""

from __future__ import annotations

from functools import cache

from ..errors import InvalidHand
from .barrett import barrett_bh8_280
from .parallel_jaw import franka_parallel_jaw
from .spec import BoxGeom, HandSpec, JointSpec, LinkSpec, MotorSpec, PreshapeDof

HAND_NAMES: tuple[str, ...] = ("barrett", "parallel_jaw")

_BUILDERS = {"barrett": barrett_bh8_280, "parallel_jaw": franka_parallel_jaw}


@cache
def get_hand(name: str) -> HandSpec:
    """The built-in hand ``name`` (one of :data:`HAND_NAMES`); raises :class:`InvalidHand` otherwise."""
    try:
        return _BUILDERS[name]()
    except KeyError:
        raise InvalidHand(f"unknown hand {name!r}; built-in hands: {', '.join(HAND_NAMES)}") from None


__all__ = ["HAND_NAMES", "get_hand", "HandSpec", "JointSpec", "LinkSpec", "MotorSpec", "PreshapeDof", "BoxGeom"]
