"""graspset.worker — the application layer: the job body and its defaults (``spec``, ``defaults``), the use cases
(``commands``), the error tree (``errors``), the two executors (RQ on Redis, local processes) and the job steps they
run (``jobs``, ``visual_jobs``). The enqueue side (``commands``, ``spec``, ``executors``, ``settings``) imports no
``sim``."""
