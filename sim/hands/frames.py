"""The published root frames of the built-in hands, in our hand frame, for exports that name them.

A built-in hand's hand file fixes our hand frame to its URDF root link (``[frame]``: xyz, rpy in that link's frame), so
the root link's pose in the hand frame is the inverse of that origin: HERB ``hand_base`` for the BH8-280 (the palm
face 79.3 mm above it, ``bh280.hand.toml``), franka_description ``panda_hand`` for the parallel jaw (turned 90° about
+Z, ``franka_hand.hand.toml``). Planners that command that link use ``T_obj_link = T_obj_hand @ root_link_pose(hand)``.
"""

from __future__ import annotations

from functools import cache

import numpy as np

from . import BUILT_IN_HAND_FILES
from .handfile import parse_hand_file
from .spec import urdf_origin


@cache
def _root_link_pose(hand_name: str) -> tuple[tuple[float, ...], ...]:
    path = BUILT_IN_HAND_FILES[hand_name]
    frame = parse_hand_file(path.read_bytes(), path.name).frame
    return tuple(map(tuple, np.linalg.inv(urdf_origin(frame.xyz, frame.rpy))))


def root_link_pose(hand_name: str) -> np.ndarray:
    """4×4 pose (m) of built-in ``hand_name``'s URDF root link in its hand frame (KeyError for other hands)."""
    return np.array(_root_link_pose(hand_name), float)
