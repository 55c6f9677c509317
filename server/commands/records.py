"""``telerehab records usage|prune``: the storage the 1 kHz records take, and the retention
policy that removes old ones.

``prune [--older-than DAYS] [--keep N] [--dry-run]`` removes the 1 kHz arrays of episodes
of ended sessions (completed, stopped, faulted) stored more than DAYS days ago and not among
their patient's N newest stored records (either bound alone, or both), and marks them pruned:
their metrics, incidents, iterations (references, policy updates) and the checksum of what
was stored stay, the record download then answers 410 and the FHIR export names the
episode's record as pruned. Each run is audited (``records.prune``: cut-off, episodes,
sessions, bytes). Live, interrupted and not yet started sessions are never touched, so a
resume always finds its records. SQLite reuses the freed pages for later records; the file
itself shrinks only after ``VACUUM``.
"""

from __future__ import annotations

import argparse
from datetime import timedelta
from pathlib import Path
from typing import Any

from server.commands._common import CommandError, fail, open_database, settings_from


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "records", help="storage of the 1 kHz records: usage, retention (prune)"
    )
    parser.add_argument("--data-dir", type=Path, help="directory of the default SQLite database")
    parser.add_argument("--database-url", help="override TELEREHAB_DATABASE_URL")
    actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    actions.add_parser("usage", help="bytes the stored records take, against the quota")
    prune = actions.add_parser("prune", help="remove the 1 kHz arrays of old episodes")
    prune.add_argument(
        "--older-than", type=float, metavar="DAYS", help="only records stored DAYS (> 0) ago"
    )
    prune.add_argument(
        "--keep",
        type=int,
        metavar="N",
        help="keep each patient's N (>= 0) newest records whatever their age",
    )
    prune.add_argument(
        "--dry-run", action="store_true", help="say what would be removed; change nothing"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        return _run(args)
    except CommandError as exc:
        return fail(str(exc))


def _run(args: argparse.Namespace) -> int:
    settings = settings_from(data_dir=args.data_dir, database_url=args.database_url)
    factory, engine = open_database(settings)
    try:
        with factory() as db:
            if args.action == "usage":
                return _usage(db, settings)
            return _prune(db, args.older_than, args.keep, args.dry_run)
    finally:
        engine.dispose()


def _usage(db: Any, settings: Any) -> int:
    from server.db.crud.records import stored_bytes

    used = stored_bytes(db) / 1e6
    quota = settings.storage_quota_mb
    limit = f"of a {quota:.0f} MB quota" if quota > 0 else "(no quota)"
    print(f"stored records: {used:.1f} MB {limit}")
    return 0


def _prune(db: Any, days: float | None, keep: int | None, dry_run: bool) -> int:
    from server.db.audit import append_audit
    from server.db.crud.records import prune_records
    from server.db.types import utcnow

    age = _age_bound(days, keep)
    cutoff = None if age is None else utcnow() - age
    result = prune_records(db, cutoff, keep=keep, dry_run=dry_run)
    what = f"{result.episodes} episode record(s) of {result.sessions} session(s), " + (
        f"{result.bytes / 1e6:.1f} MB" + _scope(result.cutoff, keep)
    )
    if dry_run:
        db.rollback()
        print(f"would prune {what}; nothing changed (dry run)")
        return 0
    details = {
        "older_than_days": days,
        "keep": keep,
        "cutoff": result.cutoff.isoformat() if result.cutoff else None,
        "episodes": result.episodes,
        "sessions": result.sessions,
        "bytes": result.bytes,
        "via": "cli",
    }
    append_audit(db, "records.prune", target="episodes", details=details)
    db.commit()
    print(f"pruned {what}; metrics and incidents kept")
    return 0


def _age_bound(days: float | None, keep: int | None) -> timedelta | None:
    """The age bound, after checking the options (CommandError: what would have worked)."""
    if days is None and keep is None:
        raise CommandError("say what to prune: --older-than DAYS, --keep N, or both")
    if days is not None and not days > 0:
        raise CommandError(f"--older-than must be a positive number of days, not {days:g}")
    if keep is not None and keep < 0:
        raise CommandError(f"--keep must be 0 or more records per patient, not {keep}")
    return None if days is None else timedelta(days=days)


def _scope(cutoff: Any, keep: int | None) -> str:
    age = f", stored before {cutoff:%Y-%m-%d %H:%M} UTC" if cutoff is not None else ""
    count = f", beyond each patient's {keep} newest" if keep is not None else ""
    return age + count
