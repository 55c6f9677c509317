"""Therapy-session rules that need no database: the state machine and task geometry."""
