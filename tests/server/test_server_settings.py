"""Settings refuse unsafe values and name the field; the loopback key is generated once."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from pydantic import SecretStr, ValidationError

from server.security import SECRET_KEY_FILE, load_or_create_secret_key
from server.settings import Settings

STRONG_KEY = "k3y-" + "abcdefghijklmnopqrstuvwxyz0123456789"


def _errors(**values: Any) -> str:
    with pytest.raises(ValidationError) as caught:
        Settings(**values)
    return str(caught.value)


def test_non_loopback_host_without_secret_key_is_refused(tmp_path: Path) -> None:
    message = _errors(host="0.0.0.0", data_dir=tmp_path)
    assert "secret_key" in message
    assert "TELEREHAB_SECRET_KEY" in message


@pytest.mark.parametrize("key", ["short-key", "changeme", "a" * 40])
def test_weak_or_short_secret_key_is_refused_on_any_host(key: str, tmp_path: Path) -> None:
    assert "secret_key" in _errors(secret_key=key, data_dir=tmp_path)


def test_strong_secret_key_allows_non_loopback_host(tmp_path: Path) -> None:
    settings = Settings(host="0.0.0.0", secret_key=SecretStr(STRONG_KEY), data_dir=tmp_path)
    assert not settings.loopback
    assert settings.effective_cookie_secure


def test_loopback_generates_a_key_file_once_and_reuses_it(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path)
    first = load_or_create_secret_key(settings)
    second = load_or_create_secret_key(Settings(data_dir=tmp_path))
    assert first == second
    assert len(first) >= 32
    key_file = tmp_path / SECRET_KEY_FILE
    assert key_file.stat().st_mode & 0o777 == 0o600


def test_environment_prefix_and_comma_separated_origins(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setenv("TELEREHAB_DATA_DIR", str(tmp_path))
    monkeypatch.setenv("TELEREHAB_PORT", "9001")
    monkeypatch.setenv("TELEREHAB_ALLOWED_ORIGINS", "https://clinic.example, http://localhost:5173")
    settings = Settings()
    assert settings.port == 9001
    assert settings.allowed_origins == ["https://clinic.example", "http://localhost:5173"]
    assert settings.effective_database_url == f"sqlite:///{tmp_path / 'telerehab.db'}"


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("allowed_origins", ["*"]),
        ("allowed_origins", ["clinic.example"]),
        ("database_url", "mysql://db/telerehab"),
        ("port", 70000),
        ("token_lifetime", 5),
    ],
)
def test_invalid_values_name_the_field(field: str, value: object, tmp_path: Path) -> None:
    assert field in _errors(**{field: value, "data_dir": tmp_path})


def test_plain_postgresql_url_uses_psycopg_driver(tmp_path: Path) -> None:
    settings = Settings(database_url="postgresql://u:p@db/telerehab", data_dir=tmp_path)
    assert settings.effective_database_url == "postgresql+psycopg://u:p@db/telerehab"


def test_unknown_setting_is_refused(tmp_path: Path) -> None:
    assert "secret_kee" in _errors(secret_kee="x", data_dir=tmp_path)
