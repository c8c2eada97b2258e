"""Scenario files: the schema, loading, and the per-process configurations they resolve to."""
