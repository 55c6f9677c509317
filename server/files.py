"""Private files: the data directory (0700) and the secrets and database in it (0600).

The database holds clinical records and password hashes, the key files sign tokens and the
audit log; none of it is for other accounts on the machine, whatever the process umask.
SQLite creates a database's ``-wal`` and ``-shm`` files with the database file's own mode,
so creating the database file 0600 before SQLite opens it is enough; files a previous
version left readable are tightened at start-up.
"""

from __future__ import annotations

import os
from pathlib import Path

DIRECTORY_MODE = 0o700
FILE_MODE = 0o600
SQLITE_COMPANIONS = ("-wal", "-shm", "-journal")


def private_directory(path: Path) -> Path:
    """Create ``path`` (and parents) if needed and make it owner-only (0700)."""
    path.mkdir(parents=True, exist_ok=True, mode=DIRECTORY_MODE)
    os.chmod(path, DIRECTORY_MODE)
    return path


def private_file(path: Path) -> Path:
    """Create ``path`` empty if it does not exist; make it owner read/write only (0600)."""
    os.close(os.open(path, os.O_CREAT | os.O_WRONLY, FILE_MODE))
    os.chmod(path, FILE_MODE)
    return path


def private_sqlite(database: Path) -> Path:
    """The SQLite file and any companion file it already has, owner-only."""
    private_file(database)
    for suffix in SQLITE_COMPANIONS:
        companion = database.with_name(database.name + suffix)
        if companion.exists():
            os.chmod(companion, FILE_MODE)
    return database
