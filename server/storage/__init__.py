"""What the server keeps on disk: the SQLite index, crash-safe files, saved maps."""
