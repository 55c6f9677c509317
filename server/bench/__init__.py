"""Measurement-only code behind ``telerehab bench live|sessions|viz``: never imported by the
service (tests/test_architecture.py checks it); the CLI imports it lazily."""
