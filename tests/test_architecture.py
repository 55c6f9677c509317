"""The dependency direction of the packages (docs/architecture.md), checked on the source and in
fresh interpreters.

server -> {web, control, policy}; server/therapy (the engine) -> {control, policy} only and
never FastAPI, SQLAlchemy or viser; web -> control's pure data modules only; control -> none
of policy/web/server; policy -> nothing of ours and never mujoco, viser, fastapi or pydantic.
The service never imports server/bench (measurement only). No import circles anywhere.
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


ENGINE = "server/therapy"
ENGINE_DOT = "server.therapy"
ENGINE_FORBIDDEN = {"fastapi", "starlette", "sqlalchemy", "alembic", "viser", "uvicorn", "web"}


def _imports(package: str) -> set[str]:
    """Top-level names imported anywhere in ``package`` (a folder under the root)."""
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


def _module_imports(package: str) -> set[str]:
    """Full dotted names imported anywhere in ``package`` (absolute imports only)."""
    found: set[str] = set()
    for path in (ROOT / package).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                found.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                found.add(node.module)
    return found


def test_engine_imports_only_control_policy_and_itself() -> None:
    names = _module_imports(ENGINE)
    server = {n for n in names if n.split(".")[0] == "server"}
    assert all(n.startswith("server.therapy") for n in server), sorted(server)
    top = {n.split(".")[0] for n in names}
    assert not top & ENGINE_FORBIDDEN, sorted(top & ENGINE_FORBIDDEN)


def _loaded_modules_after_import(modules: str) -> set[str]:
    code = f"import sys, {modules}; print(' '.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return set(out.stdout.split())


def _engine_modules() -> list[str]:
    paths = sorted((ROOT / ENGINE).rglob("*.py"))
    names = [".".join(p.relative_to(ROOT).with_suffix("").parts) for p in paths]
    return [n.removesuffix(".__init__") for n in names]


def test_the_engine_runs_without_the_web_stack() -> None:
    loaded = _loaded_modules_after_import(", ".join(_engine_modules()))
    top = {m.split(".")[0] for m in loaded}
    assert not top & ENGINE_FORBIDDEN, sorted(top & ENGINE_FORBIDDEN)
    service = {m for m in loaded if m.startswith("server.") and not m.startswith(ENGINE_DOT)}
    assert not service, sorted(service)


def test_the_service_never_loads_the_benchmarks() -> None:
    loaded = _loaded_modules_after_import("server.app, server.cli, server.execution.manager")
    assert not {m for m in loaded if m.startswith("server.bench")}


def test_the_cli_loads_the_benchmarks_only_when_a_bench_command_runs() -> None:
    code = (
        "import sys, server.cli; server.cli.build_parser(); "
        "print(' '.join(m for m in sys.modules if m.startswith('server.bench')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == []


def test_only_the_bench_command_imports_the_benchmarks() -> None:
    for path in (ROOT / "server").rglob("*.py"):
        rel = path.relative_to(ROOT).as_posix()
        if rel.startswith("server/bench/") or rel == "server/commands/bench.py":
            continue
        tree = ast.parse(path.read_text(), rel)
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("server.bench"):
                raise AssertionError(f"{rel} imports {node.module}")


def _import_graph() -> dict[str, set[str]]:
    """Module -> our modules it imports anywhere (module level, functions, TYPE_CHECKING)."""
    files = {}
    for package in sorted(OURS):
        for path in (ROOT / package).rglob("*.py"):
            if "migrations" in path.parts:
                continue
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
            files[name] = path
    graph = {name: _resolved_imports(name, path, files) for name, path in files.items()}
    return graph


def _resolved_imports(name: str, path: Path, files: dict[str, Path]) -> set[str]:
    def resolve(dotted: str) -> str | None:
        while dotted and dotted not in files:
            dotted = dotted.rpartition(".")[0]
        return dotted or None

    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    deps: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            deps.update(filter(None, (resolve(a.name) for a in node.names)))
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                parts = parts[: len(parts) - node.level + 1]
                base = ".".join([*parts, base] if base else parts)
            deps.update(filter(None, (resolve(f"{base}.{a.name}") for a in node.names)))
    deps.discard(name)
    return deps


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        top = stack.pop()
                        on_stack.discard(top)
                        component.append(top)
                        if top == node:
                            break
                    if len(component) > 1:
                        found.append(sorted(component))
            elif child not in index:
                index[child] = low[child] = len(index)
                stack.append(child)
                on_stack.add(child)
                work.append((child, iter(sorted(graph[child]))))
            elif child in on_stack:
                low[node] = min(low[node], index[child])
    return found


def test_cycle_finder_finds_a_planted_circle() -> None:
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_circles_anywhere() -> None:
    assert _cycles(_import_graph()) == []
