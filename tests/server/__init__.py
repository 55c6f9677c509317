"""Tests of the service half of server/ (REST, persistence, execution) and its CLI."""
