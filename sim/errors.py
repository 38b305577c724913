"""The exception hierarchy of :mod:`sim`. Every error raised by the library derives from :class:`SimError`."""

from __future__ import annotations


class SimError(Exception):
    """Base class of every error raised by :mod:`sim`."""


class InvalidMesh(SimError):
    """A mesh that cannot be used as a rigid object.

    ``defect`` is a short machine-readable tag (``empty``, ``non-finite``, ``not-a-volume``, ``several-bodies``,
    ``absurd-size``, ``too-many-faces``, ``unreadable``, ``bad-units``); the message says it for a person.
    """

    def __init__(self, defect: str, message: str) -> None:
        super().__init__(message)
        self.defect = defect
        self.message = message


class InvalidGrasp(SimError):
    """A grasp description that does not fit the hand (unknown joint, bad pose matrix, out-of-range value)."""


class InvalidHand(SimError):
    """A hand description (built-in or URDF) that cannot be built."""


class SimulationDiverged(SimError):
    """Raised inside the engine when a state check fails; the trial turns it into a failed result with a reason."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class InvalidSettings(SimError):
    """Science settings out of their documented range."""
