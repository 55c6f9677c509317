"""Each closed vocabulary is spelled once, and the database admits exactly its values.

Sources: methods and sides in ``control/types.py``, session statuses in the state machine
(``server/sessions/state_machine.py``), roles and paces in ``server/vocabulary.py``. The
check constraints of the models (compiled) and of the migrated SQLite schema must list exactly
those values: a method added to ``METHODS`` without a migration fails here.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import get_args

import pytest
from pydantic import BaseModel
from sqlalchemy import text
from sqlalchemy.dialects import sqlite
from sqlalchemy.schema import CreateTable

from control.types import METHODS, SIDES, Method, Side
from server.cli import build_parser
from server.db.engine import make_engine
from server.db.migrate import upgrade_to_head
from server.db.models import Base
from server.schemas.sessions import SessionCreate, SessionPublic
from server.schemas.users import UserCreate
from server.sessions.state_machine import Status
from server.therapy.study.figures import STYLE
from server.therapy.study.protocol import StudyConfig
from server.vocabulary import (
    ACTOR_ROLES,
    AFFECTED_SIDES,
    INCIDENT_KINDS,
    PACES,
    ROLES,
    ActorRole,
    AffectedSide,
    IncidentKind,
    Pace,
    Role,
)

EXPECTED: dict[tuple[str, str], tuple[str, ...]] = {
    ("users", "role"): ROLES,
    ("sessions", "status"): tuple(status.value for status in Status),
    ("sessions", "method"): METHODS,
    ("sessions", "pace"): PACES,
    ("patients", "affected_side"): AFFECTED_SIDES,
    ("incidents", "kind"): INCIDENT_KINDS,
    ("incidents", "actor_role"): ACTOR_ROLES,
}
CHECK = re.compile(r"CHECK \((?:\w+ IS NULL OR )?(\w+) IN \(([^)]*)\)\)")


def _checks(table: str, sql: str) -> dict[tuple[str, str], tuple[str, ...]]:
    """Every ``CHECK ([column IS NULL OR] column IN ('a', 'b'))`` of one CREATE TABLE."""
    found = {}
    for column, values in CHECK.findall(sql):
        found[(table, column)] = tuple(v.strip().strip("'") for v in values.split(","))
    assert sql.count("CHECK") == len(found), f"a CHECK of {table} is not a list: {sql}"
    return found


def test_the_models_check_constraints_list_exactly_each_vocabulary() -> None:
    found: dict[tuple[str, str], tuple[str, ...]] = {}
    for table in Base.metadata.sorted_tables:
        ddl = str(CreateTable(table).compile(dialect=sqlite.dialect()))
        found |= _checks(table.name, ddl)
    assert found == EXPECTED


def test_the_migrated_schema_checks_list_exactly_each_vocabulary(tmp_path: Path) -> None:
    engine = make_engine(f"sqlite:///{tmp_path / 'vocabulary.sqlite'}")
    upgrade_to_head(engine)
    with engine.connect() as connection:
        rows = connection.execute(
            text("SELECT name, sql FROM sqlite_master WHERE type = 'table' AND sql IS NOT NULL")
        ).all()
    engine.dispose()
    found: dict[tuple[str, str], tuple[str, ...]] = {}
    for name, sql in rows:
        found |= _checks(name, sql)
    assert found == EXPECTED


def test_each_literal_type_and_its_tuple_agree() -> None:
    assert get_args(Method) == METHODS
    assert get_args(AffectedSide) == AFFECTED_SIDES
    assert get_args(IncidentKind) == INCIDENT_KINDS
    assert set(ROLES) < set(get_args(ActorRole)) == set(ACTOR_ROLES)
    assert get_args(Side) == SIDES
    assert get_args(Role) == ROLES
    assert get_args(Pace) == PACES


def test_the_api_schemas_accept_exactly_the_vocabularies() -> None:
    def allowed(model: type[BaseModel], field: str) -> tuple[str, ...]:
        schema = model.model_json_schema()
        prop = schema["properties"][field]
        if "$ref" in prop:
            prop = schema["$defs"][prop["$ref"].rsplit("/", 1)[-1]]
        return tuple(prop["enum"])

    assert allowed(SessionCreate, "method") == METHODS
    assert allowed(SessionCreate, "pace") == PACES
    assert allowed(SessionPublic, "status") == EXPECTED[("sessions", "status")]
    assert allowed(UserCreate, "role") == ROLES


def test_the_cli_accepts_exactly_the_roles(capsys: pytest.CaptureFixture[str]) -> None:
    parser = build_parser(("users",))
    add = ["users", "add", "--username", "someone", "--password-stdin", "--role"]
    assert [parser.parse_args([*add, role]).role for role in ROLES] == list(ROLES)
    with pytest.raises(SystemExit):
        parser.parse_args([*add, "root"])
    assert "choose from " + ", ".join(f"'{r}'" for r in ROLES) in capsys.readouterr().err


def test_the_study_and_its_figures_cover_every_method() -> None:
    assert StudyConfig().methods == METHODS
    assert set(STYLE) == set(METHODS)
