"""Prometheus metrics: one registry per app, counters and histograms fed by sessions and streams.

Queue depths and live session counts are read at scrape time by a collector, so a deleted
session's series disappear with it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

from prometheus_client import (
    CollectorRegistry,
    Counter,
    Gauge,
    Histogram,
    disable_created_metrics,
    generate_latest,
)
from prometheus_client.core import GaugeMetricFamily
from prometheus_client.registry import Collector

LATENCY_BUCKETS = (0.002, 0.005, 0.01, 0.02, 0.035, 0.05, 0.075, 0.1, 0.15, 0.25, 0.5, 1.0, 2.5)


class _SessionCollector(Collector):
    def __init__(self, sessions: Callable[[], Iterable]) -> None:
        self._sessions = sessions

    def collect(self):
        depth = GaugeMetricFamily(
            "slam_session_queue_depth", "Unprocessed messages per session", labels=["session"]
        )
        lag = GaugeMetricFamily(
            "slam_session_lag_seconds", "Age of the oldest unprocessed message", labels=["session"]
        )
        warnings = GaugeMetricFamily(
            "slam_session_warnings",
            "Session warnings (laser_model: undeclared no-return code; memory: at its cap; "
            "localization: the localization score stayed low)",
            labels=["session", "topic"],
        )
        score = GaugeMetricFamily(
            "slam_session_localization_score",
            "VDA 5050 localizationScore of the latest pose (localization sessions)",
            labels=["session"],
        )
        count = 0
        for session in self._sessions():
            count += 1
            depth.add_metric([session.id], session.queue.depth)
            lag.add_metric([session.id], session.queue.oldest_age())
            for topic in ("laser_model", "memory", "localization"):
                warnings.add_metric([session.id, topic], int(topic in session.warnings))
            pose = session.pose_dict()
            if pose is not None and pose.get("localizationScore") is not None:
                score.add_metric([session.id], pose["localizationScore"])
        live = GaugeMetricFamily("slam_sessions", "Live sessions (replay jobs included)")
        live.add_metric([], count)
        yield depth
        yield lag
        yield warnings
        yield score
        yield live


class Metrics:
    """All metrics of one server instance."""

    def __init__(self) -> None:
        disable_created_metrics()
        self.registry = CollectorRegistry()
        self.messages = Counter(
            "slam_messages", "Sensor messages accepted", ["kind"], registry=self.registry
        )
        self.rejected = Counter(
            "slam_messages_rejected",
            "Sensor messages refused as bad input",
            ["kind"],
            registry=self.registry,
        )
        self.rate_limited = Counter(
            "slam_messages_rate_limited",
            "Sensor messages dropped over a session's rate limit (max_*_rate_hz)",
            ["kind"],
            registry=self.registry,
        )
        self.dropped = Counter(
            "slam_scans_dropped",
            "Scans dropped because a session queue was full",
            registry=self.registry,
        )
        self.engine_errors = Counter(
            "slam_engine_errors", "Messages the engine raised on", registry=self.registry
        )
        self.scan_latency = Histogram(
            "slam_scan_latency_seconds",
            "Scan received to pose produced",
            buckets=LATENCY_BUCKETS,
            registry=self.registry,
        )
        self.engine_time = Histogram(
            "slam_engine_scan_seconds",
            "Engine time per scan",
            buckets=LATENCY_BUCKETS,
            registry=self.registry,
        )
        self.stream_clients = Gauge(
            "slam_stream_clients", "Connected live-stream viewers", registry=self.registry
        )
        self.stream_bytes = Counter(
            "slam_stream_bytes", "Bytes sent to stream viewers", ["type"], registry=self.registry
        )
        self.stream_skipped = Counter(
            "slam_stream_skipped",
            "Stream updates a slow viewer skipped (latest wins)",
            registry=self.registry,
        )
        self.ingest_clients = Gauge(
            "slam_ingest_clients", "Connected ingest WebSockets", registry=self.registry
        )
        self.odometry_jumps = Counter(
            "slam_odometry_jumps",
            "Odometry steps too long to be driven, taken as no motion",
            registry=self.registry,
        )
        self.sessions_expired = Counter(
            "slam_sessions_expired",
            "Sessions checkpointed and stopped for lack of input",
            registry=self.registry,
        )
        self.jobs = Counter("slam_jobs", "Replay jobs finished", ["status"], registry=self.registry)

    def watch_sessions(self, sessions: Callable[[], Iterable]) -> None:
        self.registry.register(_SessionCollector(sessions))

    def render(self) -> bytes:
        return generate_latest(self.registry)
