"""Turning stored rows into answers: metric aggregates, CSV records, the FHIR bundle."""
