"""Session execution: the session manager, per-session driver threads, control worker processes."""
