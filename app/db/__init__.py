"""Persistence: SQLAlchemy 2 models, the engine/session factory, and the schema check."""
