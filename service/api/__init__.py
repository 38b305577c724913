"""The REST API: routes per resource (``routes/``), schemas, problem+json errors, API keys, upload limits."""
