"""graspset.sim — the physics and the grasp science (a pure library).

Nothing here imports redis, rq, sqlalchemy, fastapi or any other graspset package; only
:mod:`sim.engine` imports dartpy. Units are SI throughout (metres, kilograms, radians, seconds).
"""
