"""The REST API: one router module per resource (``jobs``, ``objects``, ``grasp_sets``, ``hands``, ``health``), the
request/response schemas, problem+json errors, API keys, upload limits and browser-facing security headers."""
