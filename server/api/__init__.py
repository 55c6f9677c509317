"""HTTP layer: ``routes`` -> ``deps`` -> ``server.db.crud`` -> ``server.db.models``."""
