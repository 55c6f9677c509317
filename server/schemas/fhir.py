"""The subset of HL7 FHIR R4 used by the export (Bundle of Observation resources).

An Observation has exactly one ``effective[x]`` (Period or DateTime) and at most one
``value[x]`` (Quantity for metrics, String for incidents).
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict


class FhirModel(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Coding(FhirModel):
    system: str
    code: str
    display: str | None = None


class CodeableConcept(FhirModel):
    coding: list[Coding] | None = None
    text: str | None = None


class Reference(FhirModel):
    reference: str | None = None
    display: str | None = None


class Period(FhirModel):
    start: str
    end: str


class Quantity(FhirModel):
    value: float
    unit: str
    system: Literal["http://unitsofmeasure.org"] = "http://unitsofmeasure.org"
    code: str


class Identifier(FhirModel):
    system: str
    value: str


class ObservationComponent(FhirModel):
    code: CodeableConcept
    valueInteger: int | None = None
    valueString: str | None = None
    valueQuantity: Quantity | None = None
    valueDateTime: str | None = None


class Observation(FhirModel):
    resourceType: Literal["Observation"] = "Observation"
    identifier: list[Identifier]
    status: Literal["final"] = "final"
    category: list[CodeableConcept]
    code: CodeableConcept
    subject: Reference
    effectivePeriod: Period | None = None
    effectiveDateTime: str | None = None
    issued: str
    valueQuantity: Quantity | None = None
    valueString: str | None = None
    device: Reference
    component: list[ObservationComponent]


class BundleEntry(FhirModel):
    fullUrl: str
    resource: Observation


class Bundle(FhirModel):
    resourceType: Literal["Bundle"] = "Bundle"
    identifier: Identifier
    type: Literal["collection"] = "collection"
    timestamp: str
    entry: list[BundleEntry]
