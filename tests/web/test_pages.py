"""The dashboard, the patient page and their static files: served same-origin, no CDN, a
strict content security policy, and the task catalogue the editor draws."""

from __future__ import annotations

import re

import httpx
import pytest

from tests.web.conftest import World
from web import static_dir

EXTERNAL = re.compile(r"""(src|href)\s*=\s*["']?(https?:)?//""", re.IGNORECASE)


@pytest.mark.parametrize(
    ("path", "marker"),
    [("/app/", "dashboard.js"), ("/app/patient", "patient.js"), ("/app/report", "report.js")],
)
def test_pages_are_served_with_a_strict_content_security_policy(
    world: World, path: str, marker: str
) -> None:
    response = httpx.get(world.live.base_url + path)
    assert response.status_code == 200
    assert marker in response.text
    csp = response.headers["content-security-policy"]
    assert "default-src 'self'" in csp
    assert "script-src 'self'" in csp
    assert response.headers["x-frame-options"] == "SAMEORIGIN"


def test_root_redirects_to_the_dashboard(world: World) -> None:
    response = httpx.get(world.live.base_url + "/")
    assert response.status_code == 307
    assert response.headers["location"] == "/app/"


def test_every_static_file_is_served_and_nothing_else(world: World) -> None:
    for path in static_dir().iterdir():
        response = httpx.get(f"{world.live.base_url}/static/{path.name}")
        assert response.status_code == 200, path.name
    missing = httpx.get(f"{world.live.base_url}/static/..%2Fviews.py")
    assert missing.status_code == 404


def test_static_files_load_nothing_from_other_hosts() -> None:
    for path in static_dir().iterdir():
        text = path.read_text()
        assert not EXTERNAL.search(text), f"{path.name} references another host"
        assert "import(" not in text, path.name
        assert "cdn" not in text.lower(), path.name


def test_pages_have_no_inline_scripts_or_styles() -> None:
    for path in static_dir().glob("*.html"):
        text = path.read_text()
        assert "<script>" not in text
        assert " style=" not in text
        assert " onclick=" not in text


def test_task_catalogue_lists_named_tasks_and_the_workspace(world: World) -> None:
    cat = httpx.get(world.live.base_url + "/app/tasks.json").json()
    assert set(cat["named"]) == {"triangle", "rectangle"}
    assert cat["workspace"] == {"x": [0.25, 0.75], "y": [-0.35, 0.35]}
    assert cat["corners"] == {"min": 3, "max": 32}
