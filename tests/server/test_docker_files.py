"""docker/ stays consistent with the code: settings names, CLI flags, health checks.

(No Docker engine runs in CI; these checks read the files.)
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path
from typing import Any

import yaml

from server.cli import build_parser
from server.settings import Settings

DOCKER = Path(__file__).resolve().parents[2] / "docker"
SETTING_NAMES = {f"TELEREHAB_{name.upper()}" for name in Settings.model_fields}


def _dockerfile() -> str:
    return (DOCKER / "Dockerfile").read_text()


def _compose() -> dict[str, Any]:
    loaded: dict[str, Any] = yaml.safe_load((DOCKER / "compose.yml").read_text())
    return loaded


def test_every_telerehab_variable_is_a_real_setting() -> None:
    text = _dockerfile() + (DOCKER / "compose.yml").read_text()
    used = set(re.findall(r"\bTELEREHAB_[A-Z_]+\b", text))
    assert used
    assert used <= SETTING_NAMES, used - SETTING_NAMES


def test_image_runs_locked_install_as_non_root_and_serves() -> None:
    text = _dockerfile()
    assert "uv sync --frozen" in text
    user = re.findall(r"^USER (\S+)", text, flags=re.M)
    assert user
    assert user[-1] not in ("root", "0")
    cmd = re.findall(r"^CMD \[(.*)\]$", text, flags=re.M)[-1]
    argv = [part.strip().strip('"') for part in cmd.split(",")]
    assert argv[:2] == ["telerehab", "serve"]
    args = build_parser().parse_args(argv[1:])
    assert args.host == "0.0.0.0"
    assert args.port == 8000


def test_compose_wires_postgres_with_health_checks() -> None:
    services = _compose()["services"]
    assert services["db"]["image"].startswith("postgres:16")
    assert "healthcheck" in services["db"]
    assert "healthcheck" in services["app"]
    assert services["app"]["depends_on"]["db"]["condition"] == "service_healthy"
    env = services["app"]["environment"]
    assert env["TELEREHAB_DATABASE_URL"].startswith("postgresql+psycopg://")
    assert "TELEREHAB_SECRET_KEY" in env
    assert "/api/" in shlex.join(services["app"]["healthcheck"]["test"])
