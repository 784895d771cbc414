"""Live robot sessions: the engine contact (``engine_io``), queue, worker, snapshots, stream."""
