"""Sub-commands of the telerehab CLI (see server/cli.py)."""
