"""The ``ray`` study engine: one Ray task per run, dependencies passed as ObjectRefs.

Each run (all iterations and episodes of one task x method x stage x patient) is one task
(``num_cpus=1``) that runs :func:`server.therapy.study.runs.execute_run`; a ``reproduced``
run's task takes its ``proposed`` run's ObjectRef as an argument, so Ray starts it as soon as
that run has finished and its skill model exists -- the driver submits everything at once and
never waits on a stage. Critical runs are submitted first. Inside a task BLAS is pinned to one
thread. Results are bit-identical to the local engine's (same code, same seeds); each run
records the id of the Ray node it ran on.

Connecting: no address starts a local Ray instance with ``workers`` CPUs (or joins the
cluster named by ``RAY_ADDRESS`` if that is set); an address (``auto``, ``ray://head:10001``,
``head:6379``) joins that cluster. Every node needs this project installed (same checkout,
``uv sync``); Ray's ``uv run`` working-directory upload is switched off for that reason.
If Ray is already initialised in this process (e.g. by a test), that connection is used.

A local instance gets no ``runtime_env``: it starts with the BLAS variables in its environment
(its workers inherit them), so the workers the raylet prestarts while ``ray.init`` is still
bringing the node up serve the tasks. A job ``runtime_env`` (even ``env_vars`` alone) makes
Ray start new workers for it at the first task instead, ~1 s of worker start-up on every CPU
before any episode runs. A cluster's nodes do not inherit the driver's environment: there the
variables go in the job's ``runtime_env``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any, Protocol
from unittest.mock import patch

import policy
from server.therapy.study.jobs import BLAS_ENV, init_worker
from server.therapy.study.population import VirtualPatient
from server.therapy.study.protocol import RunSpec, StudyConfig
from server.therapy.study.runs import RunOutput, execute_run


class Study(Protocol):
    """What the engine needs of :class:`server.therapy.study.scheduler.StudyScheduler`."""

    config: StudyConfig
    specs: list[RunSpec]
    engine_profile: dict[str, float]
    progress: Callable[[int], None]
    on_run: Callable[[dict[str, Any]], None]

    def patient_of(self, spec: RunSpec) -> VirtualPatient: ...

    def dependents(self, key: str) -> list[RunSpec]: ...


def run_on_ray(study: Study) -> list[RunOutput]:
    """Submit every run of ``study`` as a Ray task; returns their outputs."""
    ray = _ray()
    start = time.perf_counter()
    started = _connect(ray, study.config)
    study.engine_profile["ray_start"] = time.perf_counter() - start
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(_run_task)
        refs: dict[str, Any] = {}
        for spec in sorted(study.specs, key=lambda s: (not s.critical, s.depends_on is not None)):
            upstream = refs.get(spec.depends_on) if spec.depends_on else None
            fit = bool(study.dependents(spec.key))
            refs[spec.key] = remote.remote(
                spec, study.config, study.patient_of(spec), upstream, fit
            )
        return _gather(ray, list(refs.values()), study)
    finally:
        if started:
            stopping = time.perf_counter()
            _kill_autoscaler_monitor(ray)
            ray.shutdown()
            study.engine_profile["ray_stop"] = time.perf_counter() - stopping


def _kill_autoscaler_monitor(ray: Any) -> bool:
    """Kill the autoscaler monitor of the Ray node this process started, before shutdown.

    ``ray.shutdown()`` stops the GCS before the monitor and then sends the monitor SIGTERM;
    its handler tries to report to the stopped GCS until Ray's one-second grace period ends
    and it is killed (1.1-1.3 s of every shutdown, measured; 0.3 s without). A local
    instance of fixed size has nothing to autoscale. A driver that joined a cluster holds a
    node object that is not the head, and nothing is killed there. Uses Ray's node object
    (``_global_node``, not public API): without it the shutdown just takes its second. True if
    the monitor was killed."""
    worker = getattr(getattr(ray, "_private", None), "worker", None)
    node: Any = getattr(worker, "_global_node", None)
    if not (callable(getattr(node, "kill_monitor", None)) and node.is_head()):
        return False
    node.kill_monitor(check_alive=False)
    return True


def _gather(ray: Any, refs: list[Any], study: Study) -> list[RunOutput]:
    per_run = study.config.iterations * study.config.episodes
    outputs: list[RunOutput] = []
    pending = refs
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        finished: list[RunOutput] = ray.get(done)
        outputs += finished
        study.progress(per_run * len(done))
        for output in finished:
            study.on_run(output.record)
    return outputs


def _run_task(
    spec: RunSpec,
    config: StudyConfig,
    patient: VirtualPatient,
    upstream: RunOutput | None,
    fit_skill: bool,
) -> RunOutput:
    """The body of one Ray task: a whole run on one BLAS thread."""
    import ray

    init_worker()
    skill: policy.SkillModel | None = None if upstream is None else upstream.skill_model
    node = ray.get_runtime_context().get_node_id()
    return execute_run(spec, config, patient, skill, fit_skill, node)


def _ray() -> Any:
    """Import Ray with its ``uv run`` working-directory upload off (nodes have the project)."""
    os.environ.setdefault("RAY_ENABLE_UV_RUN_RUNTIME_ENV", "0")
    try:
        import ray
    except ImportError as exc:  # pragma: no cover - ray is a dependency of the project
        raise RuntimeError("the ray engine needs the 'ray' package (uv sync)") from exc
    return ray


def _connect(ray: Any, config: StudyConfig) -> bool:
    """Connect to (or start) Ray; True if this call started the connection."""
    if ray.is_initialized():
        return False
    common = {"log_to_driver": False, "configure_logging": False}
    address = config.ray_address or os.environ.get("RAY_ADDRESS")
    if address:
        ray.init(address=address, runtime_env={"env_vars": dict(BLAS_ENV)}, **common)
    else:
        with patch.dict(os.environ, BLAS_ENV):  # inherited by the local raylet and its workers
            ray.init(num_cpus=config.workers, include_dashboard=False, **common)
    return True
