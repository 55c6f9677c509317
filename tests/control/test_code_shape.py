"""control/ stays readable: short functions, no type-only imports, one vocabulary."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CONTROL = sorted((ROOT / "control").glob("*.py"))


def _functions(path: Path) -> list[ast.FunctionDef | ast.AsyncFunctionDef]:
    tree = ast.parse(path.read_text(), str(path))
    return [n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)]


def test_every_function_in_control_is_at_most_60_lines() -> None:
    long = [
        f"{path.name}:{fn.name} ({(fn.end_lineno or fn.lineno) - fn.lineno + 1} lines)"
        for path in CONTROL
        for fn in _functions(path)
        if (fn.end_lineno or fn.lineno) - fn.lineno + 1 > 60
    ]
    assert long == []


def test_control_has_no_type_checking_only_imports() -> None:
    assert [p.name for p in CONTROL if "TYPE_CHECKING" in p.read_text()] == []


def test_float_array_and_the_home_pose_are_spelled_once() -> None:
    # policy/ may not import control/ (layering), so it keeps its own FloatArray
    sources = [p for pkg in ("control", "server", "web") for p in (ROOT / pkg).rglob("*.py")]
    definition = re.compile(r"^FloatArray\s*=", re.MULTILINE)
    defined = [p.relative_to(ROOT).as_posix() for p in sources if definition.search(p.read_text())]
    assert defined == ["control/types.py"]
    home = [p.name for p in CONTROL if "-2.356" in p.read_text()]
    assert home == ["types.py"]
