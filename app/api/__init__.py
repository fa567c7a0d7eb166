"""The HTTP API: one router per resource under ``app.api.routes``, shared dependencies in
``app.api.deps`` (the fastapi full-stack template's shape)."""
