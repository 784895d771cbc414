"""What the server keeps: the index (SQLite or Postgres), robot ownership, crash-safe files,
saved maps."""
