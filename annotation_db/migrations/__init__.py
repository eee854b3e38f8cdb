"""Alembic migration scripts of the annotation store."""
