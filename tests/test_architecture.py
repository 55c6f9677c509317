"""The dependency direction of the packages (architecture.md): checked in fresh interpreters.

server -> {web, control, policy}; web -> control's pure data modules only; control -> none of
policy/web/server; policy -> nothing of ours and never mujoco, viser, fastapi or pydantic.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
OURS = {"control", "policy", "web", "server"}
ALLOWED = {
    "policy": set(),
    "control": set(),
    "web": {"control"},
    "server": {"control", "policy", "web"},
}
FORBIDDEN_THIRD_PARTY = {"policy": {"mujoco", "viser", "fastapi", "pydantic", "starlette"}}


def _imports(package: str) -> set[str]:
    found: set[str] = set()
    for path in (ROOT / package).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                found.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                found.add(node.module.split(".")[0])
    return found


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_package_imports_only_the_packages_it_may_depend_on(package: str) -> None:
    ours = (_imports(package) & OURS) - {package}
    assert ours <= ALLOWED[package], f"{package} imports {sorted(ours - ALLOWED[package])}"
    bad = _imports(package) & FORBIDDEN_THIRD_PARTY.get(package, set())
    assert not bad, f"{package} imports {sorted(bad)}"


def _loaded_after_import(module: str) -> set[str]:
    code = (
        f"import sys, {module}; print(' '.join(sorted({{m.split('.')[0] for m in sys.modules}})))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return set(out.stdout.split())


def test_importing_policy_loads_no_simulation_web_or_api_framework() -> None:
    loaded = _loaded_after_import("policy")
    assert not loaded & {"mujoco", "viser", "fastapi", "pydantic", "control", "server", "web"}


def test_control_pure_data_modules_do_not_load_mujoco() -> None:
    loaded = _loaded_after_import("control.record, control.tasks, control.config")
    assert "mujoco" not in loaded
    assert not loaded & {"policy", "server", "web"}


def test_control_never_loads_policy_web_or_server() -> None:
    loaded = _loaded_after_import("control.episode")
    assert not loaded & {"policy", "server", "web", "viser", "fastapi"}
