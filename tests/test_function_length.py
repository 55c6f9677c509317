"""Every function in the four packages is at most 60 lines (docstring and body, from ``def``
to its last line), so no function grows past what one screen shows (design rule: small
typed pieces, median ~7 lines). Nothing is exempt, migrations included."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("control", "policy", "server", "web")
MAX_LINES = 60


def long_functions(source: str, name: str, limit: int = MAX_LINES) -> list[str]:
    """``name:line function (n lines)`` for every function of ``source`` longer than ``limit``."""
    found = []
    for node in ast.walk(ast.parse(source, name)):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            length = (node.end_lineno or node.lineno) - node.lineno + 1
            if length > limit:
                found.append(f"{name}:{node.lineno} {node.name} ({length} lines)")
    return found


def test_the_length_check_finds_a_planted_long_function() -> None:
    body = "".join(f"        x{i} = {i}\n" for i in range(MAX_LINES))
    source = f"def short():\n    return 1\n\n\nclass C:\n    def long(self):\n{body}"
    assert long_functions(source, "planted.py") == [f"planted.py:6 long ({MAX_LINES + 1} lines)"]


def test_every_function_is_at_most_60_lines() -> None:
    found = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            found += long_functions(path.read_text(), path.relative_to(ROOT).as_posix())
    assert found == [], "\n".join(found)
