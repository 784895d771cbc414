"""One router per resource: sessions (with ingest and stream), maps, jobs, operations."""
