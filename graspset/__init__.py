"""The graspset Python client (:class:`graspset.client.Client`): upload, submit, wait, query, export over REST.

Imports nothing of graspset's server side (only httpx and the standard library), so a planner can use it
without the simulator installed.
"""

from .client import Client, GraspsetError

__all__ = ["Client", "GraspsetError"]
