"""Live stream of one session to one viewer (WebSocket ``/api/v1/sessions/{id}/stream``).

Latest wins: the viewer's coroutine wakes at the pose rate, reads the newest published
snapshots and sends only what is newer than what this viewer already has. A slow viewer
therefore skips stale updates; a stalled one blocks only its own coroutine. Messages are encoded
once per snapshot and shared by every viewer (``session.message_cache``), in a worker thread.
"""

from __future__ import annotations

import asyncio
import json
import logging
import time
from typing import Any

from starlette.websockets import WebSocket

from server.sessions.session import Session
from server.sessions.tiles import encode_cells, encode_tiles

log = logging.getLogger("slam.server")

SEND_TIMEOUT_S = 30.0


def _map_header(snapshot) -> dict[str, Any]:
    return {
        "resolution": snapshot.resolution,
        "origin": [snapshot.origin[0], snapshot.origin[1]],
        "width": snapshot.width,
        "height": snapshot.height,
        "tile_size": snapshot.tile_size,
        "version": snapshot.version,
        "seq": snapshot.seq,
    }


def map_message(session: Session, have_seq: int | None) -> tuple[str | None, int | None]:
    """The map message that brings a viewer at ``have_seq`` up to date (None if it is)."""
    snapshot = session.map_snapshot()
    if snapshot is None or snapshot.seq == have_seq:
        return None, have_seq
    mask = None if have_seq is None else session.tiles_since(have_seq)
    key = ("full", snapshot.seq) if mask is None else ("delta", have_seq, snapshot.seq)
    cached = session.message_cache.get(key)
    if cached is not None:
        return cached, snapshot.seq
    if mask is None:
        body = {"type": "map_full", **_map_header(snapshot), "data": encode_cells(snapshot.cells)}
    else:
        if not mask.any():
            return None, snapshot.seq
        tiles = encode_tiles(snapshot.cells, mask, snapshot.tile_size)
        body = {"type": "map_delta", **_map_header(snapshot), "tiles": tiles}
    text = json.dumps(body, separators=(",", ":"))
    session.cache_message(key, text)
    return text, snapshot.seq


def scene_message(session: Session, have_seq: int | None) -> tuple[str | None, int | None]:
    scene = session.scene()
    if scene is None or scene.seq == have_seq:
        return None, have_seq
    key = ("scene", scene.seq)
    cached = session.message_cache.get(key)
    if cached is None:
        body = {
            "type": "scene",
            "particles": scene.particle_poses.round(4).tolist(),
            "weights": scene.particle_weights.round(6).tolist(),
            "trajectory": scene.trajectory[:, 1:3].round(3).tolist(),
            "scan": scene.scan_world.round(3).tolist(),
            "loops": scene.loops.round(3).tolist(),
        }
        cached = json.dumps(body, separators=(",", ":"), allow_nan=False)
        session.cache_message(key, cached)
    return cached, scene.seq


class StreamClient:
    """Sends one session's updates to one WebSocket at the configured rates."""

    def __init__(self, websocket: WebSocket, session: Session, settings, metrics) -> None:
        self.websocket = websocket
        self.session = session
        self.metrics = metrics
        self.pose_period = 1.0 / settings.stream_pose_hz
        self.map_period = 1.0 / settings.stream_map_hz
        self.scene_period = 1.0 / settings.stream_scene_hz
        self.status_period = 1.0 / settings.stream_status_hz
        self.bytes_sent = 0

    async def _send(self, kind: str, text: str) -> None:
        await asyncio.wait_for(self.websocket.send_text(text), SEND_TIMEOUT_S)
        self.bytes_sent += len(text)
        if self.metrics is not None:
            self.metrics.stream_bytes.labels(kind).inc(len(text))

    async def run(self) -> None:
        session = self.session
        map_seq: int | None = None
        scene_seq: int | None = None
        pose_seq = -1
        last_map = last_scene = last_status = 0.0
        await self._send("status", json.dumps({"type": "status", "session": session.public()}))
        while session.status != "stopped":
            now = time.monotonic()
            if map_seq is None or now - last_map >= self.map_period:
                text, map_seq_new = await asyncio.to_thread(map_message, session, map_seq)
                if text is not None:
                    await self._send("map", text)
                    last_map = time.monotonic()
                map_seq = map_seq_new
            if session.pose_seq != pose_seq:
                if pose_seq >= 0 and session.pose_seq - pose_seq > 1 and self.metrics is not None:
                    self.metrics.stream_skipped.inc(session.pose_seq - pose_seq - 1)
                pose_seq = session.pose_seq
                pose = session.pose_dict()
                if pose is not None:
                    pose["type"] = "pose"
                    await self._send("pose", json.dumps(pose, allow_nan=False))
            if now - last_scene >= self.scene_period:
                text, scene_seq = await asyncio.to_thread(scene_message, session, scene_seq)
                if text is not None:
                    await self._send("scene", text)
                last_scene = now
            if now - last_status >= self.status_period:
                status = {"type": "status", "session": session.public()}
                await self._send("status", json.dumps(status, allow_nan=False))
                last_status = now
            await asyncio.sleep(self.pose_period)
        closing = {"type": "status", "session": session.public()}
        await self._send("status", json.dumps(closing, allow_nan=False))
