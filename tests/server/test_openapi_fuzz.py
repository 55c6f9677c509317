"""Property-based fuzz of the OpenAPI schema (schemathesis) against a live server: no 5xx.

Every operation gets positive (schema-valid) and negative (schema-violating) cases, once
with generated path ids and once with ids of real stored rows, authenticated as a
therapist. Bounded by ``TELEREHAB_FUZZ_EXAMPLES`` examples per operation and mode.
"""

from __future__ import annotations

import os
import re
from typing import Any

import numpy as np
import schemathesis
from hypothesis import HealthCheck, given, settings
from hypothesis.errors import Unsatisfiable
from schemathesis import GenerationMode
from schemathesis.core.result import Ok

from server.db.crud.records import add_episode, add_iteration
from tests.server.server_testkit import LiveServer, sample_metrics, sample_record, session_body

EXAMPLES = int(os.environ.get("TELEREHAB_FUZZ_EXAMPLES", "20"))


def _seed(live: LiveServer) -> dict[str, Any]:
    live.add_user("therapist-a", "therapist")
    live.add_user("patient-a", "patient")
    client = live.as_user("therapist-a")
    patient = {"id": live.add_patient("therapist-a", "p-1", "patient-a")}
    session_id = client.post("/api/sessions", json=session_body(patient["id"])).json()["id"]
    with live.db() as db:
        add_episode(db, session_id, 0, 0, sample_metrics(0, 0), sample_record(200))
        add_iteration(
            db, session_id, 0, reference={"t": np.linspace(0, 1, 50)}, via_points=[], metrics={}
        )
    return {
        "session_id": session_id,
        "patient_id": patient["id"],
        "index": 0,
        "episode": 0,
        "user_id": 1,
        "skill_id": 1,
    }


def _fuzz(
    operation: Any,
    mode: GenerationMode,
    base_url: str,
    headers: dict[str, str],
    path_parameters: dict[str, Any] | None,
) -> str | None:
    strategy = operation.as_strategy(generation_mode=mode, path_parameters=path_parameters)

    @settings(
        max_examples=EXAMPLES, deadline=None, database=None, suppress_health_check=list(HealthCheck)
    )
    @given(case=strategy)
    def check(case: Any) -> None:
        response = case.call(base_url=base_url, headers=headers, timeout=30)
        assert response.status_code < 500, (
            f"{case.method} {case.formatted_path} query={case.query} body={case.body!r:.300} "
            f"-> {response.status_code} {response.text[:300]}"
        )

    try:
        check()
    except AssertionError as failure:
        return str(failure)
    except Unsatisfiable:
        return None  # nothing to generate: an operation without inputs cannot be violated
    return None


def test_no_operation_answers_5xx_to_generated_requests(live: LiveServer) -> None:
    ids = _seed(live)
    headers = {"Authorization": f"Bearer {live.login('therapist-a')}"}
    schema = schemathesis.openapi.from_url(f"{live.base_url}/openapi.json")
    failures: list[str] = []
    operations = 0
    for result in schema.get_all_operations():
        assert isinstance(result, Ok), result.err()
        operation = result.ok()
        operations += 1
        names = re.findall(r"{(\w+)}", operation.path)
        fixed = {name: ids[name] for name in names} if names else None
        for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):
            for path_parameters in [None, fixed] if fixed else [None]:
                failure = _fuzz(operation, mode, live.base_url, headers, path_parameters)
                if failure:
                    failures.append(failure)
    assert operations >= 30
    assert not failures, "\n".join(failures)
