"""The annotation store: SQLAlchemy 2 models, sessions, queries and Alembic migrations.

Selections are append-only; a correction is a new row whose ``supersedes_id`` names the old one.
Works on SQLite (WAL mode) and PostgreSQL with the same code.
"""
