"""HL7 FHIR R4 export: one ``Observation`` per metric of every complete episode and one per
incident, in a ``collection`` Bundle.

Codes come from local CodeSystems (no standard LOINC code exists for SPARC, robot
corrective force or a therapy robot's stop events); units are UCUM (``N``, ``m``, ``1``,
``s``). The subject is the pseudonymous patient code, never a name. Observation ids are
deterministic (UUID v5 of the identifier), so re-exporting a session yields the same
``fullUrl`` values. Episodes cut short by a stop (``partial``) have no metrics, so no metric
Observation; their incidents say so. An episode whose 1 kHz record the retention policy
pruned keeps its metric Observations, with a ``1 kHz record`` component saying when it was
pruned. Iterations (blocks) and episodes (repetitions) count
from 1, as on the screens: the ``iteration`` and ``episode`` components and the identifiers
(``session-7-iteration-1-episode-1-...``) of the first episode say 1, while the REST API
addresses it as ``/iterations/0/episodes/0``.

Incidents (pause, stop, e-stop, the patient's "Stop now", faults, safety-limit events,
interruptions, link losses) are **Observations** (category ``safety``, code = the incident
kind, ``valueString`` = the message, components: reason code, actor role, time into the
episode, iteration, episode, duration; identifier ``session-7-incident-1`` for the session's
first incident in the order they were recorded), not ``AdverseEvent`` or ``Flag``
resources: an AdverseEvent asserts harm or its potential with a seriousness and outcome
that only a clinician can assess, and most incidents (a pause, a clamped force) are routine
safety behaviour; a Flag is a prospective alert about the patient, not a record of what
happened during a procedure. An Observation records what happened, when and by whom, and
lets a receiving system select the kinds it treats as adverse events by code.
"""

from __future__ import annotations

import uuid
from collections.abc import Sequence
from datetime import timedelta
from typing import Any, NamedTuple

from server.db.models import Episode, Incident, TherapySession
from server.db.types import iso_z, utcnow
from server.export.metrics import numeric
from server.schemas.fhir import (
    Bundle,
    BundleEntry,
    CodeableConcept,
    Coding,
    Identifier,
    Observation,
    ObservationComponent,
    Period,
    Quantity,
    Reference,
)

CATEGORY_SYSTEM = "http://terminology.hl7.org/CodeSystem/observation-category"
METRICS_SYSTEM = "urn:telerehab:codesystem:metrics"
INCIDENTS_SYSTEM = "urn:telerehab:codesystem:incidents"
INCIDENT_CATEGORY = "urn:telerehab:codesystem:observation-category"
OBSERVATION_ID_SYSTEM = "urn:telerehab:observation"
BUNDLE_ID_SYSTEM = "urn:telerehab:export"
DEVICE = Reference(display="patient-side robot (simulated Franka Emika Panda, MuJoCo)")


class MetricCode(NamedTuple):
    code: str
    display: str
    unit: str  # UCUM


METRIC_CODES: dict[str, MetricCode] = {
    "M1": MetricCode("M1-corrective-force", "Mean corrective force of the patient-side robot", "N"),
    "M2": MetricCode("M2-SPARC", "Movement smoothness (SPARC)", "1"),
    "rms_error": MetricCode("rms-tracking-error", "RMS tracking error", "m"),
    "keypoint_error": MetricCode("keypoint-error", "Key-point error", "m"),
    "therapist_force_mean": MetricCode("therapist-force-mean", "Mean therapist force", "N"),
    "interventions": MetricCode("therapist-interventions", "Therapist interventions", "1"),
    "path_length_ratio": MetricCode("path-length-ratio", "Path-length ratio", "1"),
}


def _period(episode: Episode) -> Period:
    meta = episode.record_meta
    duration = meta.get("n_samples", 0) / max(float(meta.get("sample_rate", 1000.0)), 1e-9)
    start = episode.started_at or episode.created_at - timedelta(seconds=duration)
    return Period(start=iso_z(start), end=iso_z(episode.created_at))


def _components(session: TherapySession, episode: Episode) -> list[ObservationComponent]:
    def text(label: str) -> CodeableConcept:
        return CodeableConcept(text=label)

    components = [
        ObservationComponent(code=text("iteration"), valueInteger=episode.iteration + 1),
        ObservationComponent(code=text("episode"), valueInteger=episode.index + 1),
        ObservationComponent(code=text("stage"), valueInteger=session.stage),
        ObservationComponent(code=text("method"), valueString=session.method),
        ObservationComponent(code=text("task"), valueString=session.task_key),
    ]
    if episode.pruned_at is not None:  # the metric stays; its 1 kHz source is gone
        pruned = f"pruned {iso_z(episode.pruned_at)} (retention policy)"
        components.append(ObservationComponent(code=text("1 kHz record"), valueString=pruned))
    return components


def _observation(
    session: TherapySession, episode: Episode, key: str, value: float, issued: str
) -> BundleEntry:
    spec = METRIC_CODES[key]
    ident = (
        f"session-{session.id}-iteration-{episode.iteration + 1}"
        f"-episode-{episode.index + 1}-{spec.code}"
    )
    observation = Observation(
        identifier=[Identifier(system=OBSERVATION_ID_SYSTEM, value=ident)],
        category=[
            CodeableConcept(
                coding=[Coding(system=CATEGORY_SYSTEM, code="therapy", display="Therapy")]
            )
        ],
        code=CodeableConcept(
            coding=[Coding(system=METRICS_SYSTEM, code=spec.code, display=spec.display)]
        ),
        subject=Reference(reference=f"Patient/{session.patient.code}"),
        effectivePeriod=_period(episode),
        issued=issued,
        valueQuantity=Quantity(value=value, unit=spec.unit, code=spec.unit),
        device=DEVICE,
        component=_components(session, episode),
    )
    full_url = f"urn:uuid:{uuid.uuid5(uuid.NAMESPACE_URL, OBSERVATION_ID_SYSTEM + ':' + ident)}"
    return BundleEntry(fullUrl=full_url, resource=observation)


def _incident_components(incident: Incident) -> list[ObservationComponent]:
    def text(label: str) -> CodeableConcept:
        return CodeableConcept(text=label)

    parts = [
        ObservationComponent(code=text("reason code"), valueString=incident.reason_code),
        ObservationComponent(code=text("actor role"), valueString=incident.actor_role),
    ]
    for label, index in (("iteration", incident.iteration), ("episode", incident.episode)):
        if index is not None:  # stored 0-based, exported from 1 like every other number here
            parts.append(ObservationComponent(code=text(label), valueInteger=index + 1))
    for label, seconds in (
        ("time into episode", incident.session_time),
        ("duration", incident.duration),
    ):
        if seconds is not None:
            quantity = Quantity(value=seconds, unit="s", code="s")
            parts.append(ObservationComponent(code=text(label), valueQuantity=quantity))
    return parts


def _incident_observation(
    session: TherapySession, incident: Incident, number: int, issued: str
) -> BundleEntry:
    """``number``: the incident's place among the session's incidents, from 1 (oldest)."""
    ident = f"session-{session.id}-incident-{number}"
    timing: dict[str, Any] = (
        {"effectivePeriod": Period(start=iso_z(incident.at), end=iso_z(incident.ended_at))}
        if incident.ended_at is not None
        else {"effectiveDateTime": iso_z(incident.at)}
    )
    observation = Observation(
        identifier=[Identifier(system=OBSERVATION_ID_SYSTEM, value=ident)],
        category=[CodeableConcept(coding=[Coding(system=INCIDENT_CATEGORY, code="safety")])],
        code=CodeableConcept(
            coding=[Coding(system=INCIDENTS_SYSTEM, code=incident.kind, display=incident.kind)]
        ),
        subject=Reference(reference=f"Patient/{session.patient.code}"),
        issued=issued,
        valueString=incident.message,
        device=DEVICE,
        component=_incident_components(incident),
        **timing,
    )
    full_url = f"urn:uuid:{uuid.uuid5(uuid.NAMESPACE_URL, OBSERVATION_ID_SYSTEM + ':' + ident)}"
    return BundleEntry(fullUrl=full_url, resource=observation)


def session_bundle(
    session: TherapySession,
    episodes: Sequence[Episode],
    incidents: Sequence[Incident] = (),
) -> Bundle:
    """The Bundle for every finite, known metric of every complete episode of ``session``
    and for each of its incidents."""
    issued = iso_z(utcnow())
    entries = [
        _observation(session, episode, key, value, issued)
        for episode in episodes
        if not episode.partial
        for key in METRIC_CODES
        if (value := numeric(episode.metrics.get(key))) is not None
    ]
    in_order = sorted(incidents, key=lambda i: i.id)  # as recorded: append-only, numbers stay
    entries += [
        _incident_observation(session, incident, number, issued)
        for number, incident in enumerate(in_order, start=1)
    ]
    return Bundle(
        identifier=Identifier(system=BUNDLE_ID_SYSTEM, value=str(uuid.uuid4())),
        timestamp=issued,
        entry=entries,
    )
