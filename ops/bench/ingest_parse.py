"""Event-loop cost of one ingest WebSocket scan message, before it reaches the session's queue.

Times (CPU seconds, so that a shared machine inflates them less) the steps the ingest socket
runs on the event loop for an 811-beam TiM781 scan message: parsing (``json`` with the
``Infinity`` literals older clients sent, orjson with ``null``), validation (``ScanIn``), the
field dict, and the float32 array; the rate-limited path (parse, then drop); and the largest
REST scan batch (2 MiB, 300 scans): parse, then parse and validate as ``ScanBody``.

    .venv/bin/python ops/bench/ingest_parse.py --repeat 2000
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from pydantic import TypeAdapter  # noqa: E402

from server.api import wire  # noqa: E402
from server.api.schemas import ScanBody, ScanIn  # noqa: E402
from server.sessions.rate_limit import TokenBucket  # noqa: E402

N_BEAMS = 811
NO_RETURN_EVERY = 10  # one beam in ten without a return
BATCH_SCANS = 300  # 2 MiB of 811-beam scans: the default body_limit_bytes


def scan_texts() -> tuple[str, str]:
    """The same scan message written with ``Infinity`` literals and with ``null``."""
    rng = np.random.default_rng(0)
    ranges = np.round(rng.uniform(0.1, 25.0, N_BEAMS), 4)
    ranges[::NO_RETURN_EVERY] = np.inf
    literal = json.dumps({"type": "scan", "id": 7, "timestamp": 123.4, "ranges": ranges.tolist()})
    as_null = [None if not np.isfinite(r) else float(r) for r in ranges]
    null = json.dumps({"type": "scan", "id": 7, "timestamp": 123.4, "ranges": as_null})
    return literal, null


def batch_text(null_text: str) -> bytes:
    """A REST body of ``BATCH_SCANS`` scans (the scan fields only, stamps 0.1 s apart)."""
    scan = json.loads(null_text)
    del scan["type"], scan["id"]
    batch = [dict(scan, timestamp=100.0 + 0.1 * i) for i in range(BATCH_SCANS)]
    return json.dumps(batch).encode()


def per_message_us(step, repeat: int) -> float:
    started = time.process_time()
    for _ in range(repeat):
        step()
    return round(1e6 * (time.process_time() - started) / repeat, 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=2000)
    args = parser.parse_args()
    literal, null = scan_texts()

    def before() -> None:  # json.loads, validate, model_dump, array (the loop's work until now)
        data = json.loads(literal)
        data.pop("id"), data.pop("type")
        fields = ScanIn.model_validate(data).model_dump()
        np.asarray(fields["ranges"], dtype=np.float32)

    def now(text: str):
        def step() -> None:  # wire.loads (orjson, json if it must), validate, dict, array
            data = wire.loads(text)
            data.pop("id"), data.pop("type")
            fields = dict(ScanIn.model_validate(data))
            np.asarray(fields["ranges"], dtype=np.float32)

        return step

    bucket = TokenBucket(rate_hz=1e-9, capacity=1.0)
    bucket.take(1)

    def dropped() -> None:  # over the rate limit: parsed, refused, never validated
        data = wire.loads(null)
        data.pop("id"), data.pop("type")
        bucket.take(1)

    result = {
        "message_bytes": len(null),
        "json_loads_us": per_message_us(lambda: json.loads(literal), args.repeat),
        "orjson_loads_us": per_message_us(lambda: wire.loads(null), args.repeat),
        "before_total_us": per_message_us(before, args.repeat),
        "now_null_total_us": per_message_us(now(null), args.repeat),
        "now_infinity_literals_total_us": per_message_us(now(literal), args.repeat),
        "rate_limited_drop_us": per_message_us(dropped, args.repeat),
    }
    body = batch_text(null)
    body_adapter = TypeAdapter(ScanBody)
    batches = max(1, args.repeat // 100)
    result |= {
        "batch_bytes": len(body),
        "batch_json_ms": per_message_us(lambda: json.loads(body), batches) / 1000,
        "batch_orjson_ms": per_message_us(lambda: wire.loads(body), batches) / 1000,
        "batch_parse_validate_ms": per_message_us(
            lambda: body_adapter.validate_python(wire.loads(body)), batches
        )
        / 1000,
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
