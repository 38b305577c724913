"""graspset.worker — job functions and the two executors (RQ on Redis, local process pool)."""
