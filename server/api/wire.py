"""JSON on the ingest paths, parsed with orjson (seven times faster than ``json`` on scans).

An 811-beam scan message takes about 230 us to parse with ``json.loads`` and 32 us with orjson
(docs/benchmarks.md, "Server hardening and load"). orjson reads strict JSON only; a message it
refuses (``NaN`` or ``Infinity`` literals, which Python clients write for no-return ranges,
or integers past 64 bits) is read again by ``json.loads``, so nothing that parsed before is
refused now: it only takes the slow path.
"""

from __future__ import annotations

import json
from typing import Any

import orjson
from fastapi import Request
from fastapi.routing import APIRoute


def loads(data: str | bytes) -> Any:
    """Parse JSON; raises ``json.JSONDecodeError`` (or ``RecursionError``) like ``json.loads``."""
    try:
        return orjson.loads(data)
    except orjson.JSONDecodeError:
        return json.loads(data)


def dumps(value: Any) -> str:
    """Compact JSON text; NaN and inf must already be None (orjson would write null)."""
    return orjson.dumps(value).decode()


class _FastJsonRequest(Request):
    async def json(self) -> Any:
        if not hasattr(self, "_json"):
            self._json = loads(await self.body())
        return self._json


class FastJsonRoute(APIRoute):
    """A route whose JSON body is parsed by :func:`loads` (FastAPI's own parse: ``json``)."""

    def get_route_handler(self):
        handler = super().get_route_handler()

        async def fast_json(request: Request):
            return await handler(_FastJsonRequest(request.scope, request.receive))

        return fast_json
