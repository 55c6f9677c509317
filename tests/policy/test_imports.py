"""policy/ is pure numerics: no simulator, web or settings packages, nothing else of ours."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import policy

FORBIDDEN = ("mujoco", "viser", "fastapi", "pydantic")
OURS = ("server", "control", "web")
ALLOWED_THIRD_PARTY = {"numpy", "scipy", "sklearn", "threadpoolctl"}


def test_importing_policy_loads_none_of_mujoco_viser_fastapi_pydantic() -> None:
    code = (
        "import json, sys, policy, policy.benchmark, policy.synthetic, policy.metrics\n"
        f"print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in {FORBIDDEN!r})))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout) == []


def test_policy_modules_import_only_numpy_scipy_sklearn_threadpoolctl() -> None:
    stdlib = set(sys.stdlib_module_names)
    for path in Path(policy.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                top = name.split(".")[0]
                assert top not in OURS, f"{path.name} imports {name}"
                assert top in stdlib | ALLOWED_THIRD_PARTY | {"policy"}, (
                    f"{path.name} imports {name}"
                )


def test_public_api_is_curated() -> None:
    assert {"update_policy", "reference_from_desired", "PolicyConfig", "sparc"} <= set(
        policy.__all__
    )
    assert all(hasattr(policy, name) for name in policy.__all__)
