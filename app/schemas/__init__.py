"""Pydantic models at the API edge: one module per resource, each a ``Create`` / ``Update`` /
``Public`` family (``Public`` is what the API returns; it never holds secrets)."""
