"""Persistence: models, engine, migrations and the crud functions (``server.db.crud``)."""
