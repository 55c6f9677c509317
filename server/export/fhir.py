"""HL7 FHIR R4 export: one ``Observation`` per stored episode metric, in a ``collection`` Bundle.

Codes come from a local CodeSystem (no standard LOINC code exists for SPARC or robot
corrective force); units are UCUM (``N``, ``m``, ``1``). The subject is the pseudonymous
patient code, never a name. Observation ids are deterministic (UUID v5 of the identifier),
so re-exporting the same session yields the same ``fullUrl`` values. Iterations (blocks) and
episodes (repetitions) count from 1, as on the screens: the ``iteration`` and ``episode``
components and the identifiers (``session-7-iteration-1-episode-1-...``) of the first episode
say 1, while the REST API addresses it as ``/iterations/0/episodes/0``.
"""

from __future__ import annotations

import uuid
from collections.abc import Sequence
from datetime import timedelta
from typing import NamedTuple

from server.db.models import Episode, TherapySession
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

    return [
        ObservationComponent(code=text("iteration"), valueInteger=episode.iteration + 1),
        ObservationComponent(code=text("episode"), valueInteger=episode.index + 1),
        ObservationComponent(code=text("stage"), valueInteger=session.stage),
        ObservationComponent(code=text("method"), valueString=session.method),
        ObservationComponent(code=text("task"), valueString=session.task_key),
    ]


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


def session_bundle(session: TherapySession, episodes: Sequence[Episode]) -> Bundle:
    """The Bundle for every finite, known metric of every stored episode of ``session``."""
    issued = iso_z(utcnow())
    entries = [
        _observation(session, episode, key, value, issued)
        for episode in episodes
        for key in METRIC_CODES
        if (value := numeric(episode.metrics.get(key))) is not None
    ]
    return Bundle(
        identifier=Identifier(system=BUNDLE_ID_SYSTEM, value=str(uuid.uuid4())),
        timestamp=issued,
        entry=entries,
    )
