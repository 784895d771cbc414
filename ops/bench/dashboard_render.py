"""Dashboard rendering benchmark: a large map at 20 poses/s in headless Chromium.

Serves the real ``web/`` dashboard next to a synthetic live stream that follows the schema in
docs/architecture.md ("Live stream schema"): one ``map_full`` of a W x H cell floor plan, then
``map_delta`` tiles at 2 Hz as a robot "explores" it, ``pose`` at 20 Hz and ``scene`` at 5 Hz.
The stream is synthetic so that the numbers measure the browser side only (decode, tile blits,
overlay drawing), not the SLAM engine.

Usage: .venv/bin/python ops/bench/dashboard_render.py [--cells 2000] [--seconds 10]
Prints JSON: poses handled per second, animation frames per second, the worst frame gap, and
the time spent drawing the base (map) and overlay (pose, scan, trail) layers per frame.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import socket
import threading
import time
from pathlib import Path

import numpy as np
import uvicorn
from fastapi import FastAPI, WebSocket, WebSocketDisconnect
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles
from uvicorn.protocols.utils import ClientDisconnected

from server.sessions.tiles import encode_cells

ROOT = Path(__file__).resolve().parents[2]
RESOLUTION = 0.05
TILE = 64
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]


def floor_plan(cells: int) -> np.ndarray:
    """Boolean walls: an outer wall, a corridor grid and rooms with door gaps."""
    walls = np.zeros((cells, cells), dtype=bool)
    walls[:4], walls[-4:], walls[:, :4], walls[:, -4:] = True, True, True, True
    for start in range(160, cells - 80, 160):
        walls[start : start + 3, :] = True
        walls[:, start : start + 3] = True
        for door in range(60, cells, 160):
            walls[start : start + 3, door : door + 24] = False
            walls[door : door + 24, start : start + 3] = False
    return walls


class SyntheticRobot:
    """Explores the floor plan on a loop; cells within the sensor radius become known."""

    def __init__(self, cells: int) -> None:
        self.cells = cells
        self.walls = floor_plan(cells)
        self.ros = np.full((cells, cells), -1, dtype=np.int8)
        self.extent = cells * RESOLUTION
        self.version = 1
        self.trajectory: list[list[float]] = []
        self.rng = np.random.default_rng(0)

    def pose(self, t: float) -> tuple[float, float, float]:
        angle = 0.05 * t
        radius = 0.35 * self.extent
        x = self.extent / 2 + radius * math.cos(angle)
        y = self.extent / 2 + radius * math.sin(angle)
        return x, y, angle + math.pi / 2

    def reveal(self, x: float, y: float, radius_m: float = 8.0) -> list[dict]:
        """Mark cells near (x, y) known; return the changed tiles' payloads."""
        r = int(radius_m / RESOLUTION)
        col, row = int(x / RESOLUTION), int(y / RESOLUTION)
        r0, r1 = max(0, row - r), min(self.cells, row + r)
        c0, c1 = max(0, col - r), min(self.cells, col + r)
        rr, cc = np.mgrid[r0:r1, c0:c1]
        near = (rr - row) ** 2 + (cc - col) ** 2 <= r * r
        block = self.ros[r0:r1, c0:c1]
        values = np.where(self.walls[r0:r1, c0:c1], 100, 0).astype(np.int8)
        changed = near & (block != values)
        block[changed] = values[changed]
        tiles = []
        for tr in range(r0 // TILE, (r1 - 1) // TILE + 1):
            for tc in range(c0 // TILE, (c1 - 1) // TILE + 1):
                sr, sc = tr * TILE, tc * TILE
                if not changed[
                    max(0, sr - r0) : sr + TILE - r0, max(0, sc - c0) : sc + TILE - c0
                ].any():
                    continue
                tile = self.ros[sr : sr + TILE, sc : sc + TILE]
                tiles.append({"col": sc, "row": sr, "width": tile.shape[1],
                              "height": tile.shape[0], "data": encode_cells(tile)})  # fmt: skip
        self.version += 1
        return tiles

    def scan(self, x: float, y: float, theta: float, beams: int = 541) -> list[list[float]]:
        angles = theta + np.linspace(-2.35, 2.35, beams)
        ranges = 4.0 + 2.0 * np.sin(angles * 3.0)
        return np.column_stack([x + ranges * np.cos(angles), y + ranges * np.sin(angles)]).tolist()


def make_app(robot: SyntheticRobot) -> FastAPI:
    app = FastAPI()
    app.mount("/assets", StaticFiles(directory=ROOT / "web" / "assets"), name="assets")
    session = {
        "id": "bench",
        "robot_id": "bench-robot",
        "mode": "mapping",
        "status": "running",
        "created_at": time.time(),
        "stats": {"scans_per_s": 20.0},
        "map_version": 1,
    }

    @app.get("/")
    async def index():
        return FileResponse(ROOT / "web" / "index.html")

    @app.get("/readyz")
    async def readyz():
        return {"ready": True}

    @app.get("/api/v1/config")
    async def config():
        return {"auth_required": False, "viser_url": None, "version": "bench"}

    @app.get("/api/v1/sessions")
    async def sessions():
        return {"sessions": [session]}

    @app.get("/api/v1/{anything:path}")
    async def empty(anything: str):
        return {"logs": [], "jobs": [], "maps": []}

    @app.websocket("/api/v1/sessions/{session_id}/stream")
    async def stream(websocket: WebSocket, session_id: str):
        await websocket.accept()
        try:
            await send_forever(websocket)
        except (WebSocketDisconnect, ClientDisconnected):
            pass

    async def send_forever(websocket: WebSocket) -> None:
        meta = {"resolution": RESOLUTION, "origin": [0.0, 0.0], "width": robot.cells,
                "height": robot.cells, "tile_size": TILE}  # fmt: skip
        x, y, _ = robot.pose(0.0)
        robot.reveal(x, y)
        await websocket.send_json({"type": "map_full", **meta, "version": robot.version,
                                   "data": encode_cells(robot.ros)})  # fmt: skip
        start = time.monotonic()
        tick = 0
        while True:
            t = time.monotonic() - start
            x, y, theta = robot.pose(t)
            if tick % 10 == 0:
                tiles = await asyncio.to_thread(robot.reveal, x, y)
                await websocket.send_json({"type": "map_delta", **meta, "version": robot.version,
                                           "tiles": tiles})  # fmt: skip
            if tick % 4 == 0:
                robot.trajectory.append([x, y])
                particles = robot.rng.normal([x, y, theta], [0.1, 0.1, 0.05], (300, 3)).tolist()
                await websocket.send_json({"type": "scene", "particles": particles,
                                           "weights": [1 / 300] * 300,
                                           "trajectory": robot.trajectory[-5000:],
                                           "scan": robot.scan(x, y, theta)})  # fmt: skip
            pose = {"type": "pose", "timestamp": t, "x": x, "y": y, "theta": theta,
                    "n_effective": 20.0, "match_score": 0.8, "elapsed_s": 0.01, "latency_s": 0.015,
                    "covariance": [0.01, 0, 0, 0, 0.01, 0, 0, 0, 0.001],
                    "sensor_weights": {"odometry": 0.7, "imu": 0.3}}  # fmt: skip
            await websocket.send_json(pose)
            tick += 1
            await asyncio.sleep(max(0.0, tick * 0.05 - (time.monotonic() - start)))

    return app


MEASURE_JS = """(seconds) => new Promise((resolve) => {
  const stats = () => ({ ...window.wardslam.live.view.stats });
  const before = stats();
  let frames = 0, worst = 0, last = performance.now();
  const t0 = last;
  function frame(now) {
    frames += 1; worst = Math.max(worst, now - last); last = now;
    if (now - t0 < seconds * 1000) { requestAnimationFrame(frame); return; }
    const after = stats();
    const elapsed = (now - t0) / 1000;
    const overlay = after.overlayFrames - before.overlayFrames;
    const base = after.baseFrames - before.baseFrames;
    resolve({ seconds: elapsed, poses_per_s: (after.poses - before.poses) / elapsed,
      animation_fps: frames / elapsed, worst_frame_gap_ms: worst,
      overlay_frames: overlay,
      overlay_ms_per_frame: (after.overlayMs - before.overlayMs) / Math.max(1, overlay),
      base_frames: base,
      base_ms_per_frame: (after.baseMs - before.baseMs) / Math.max(1, base) });
  }
  requestAnimationFrame(frame);
})"""


DECODE_JS = """async ([data, side]) => {
  const { inflateCells } = await import("/assets/stream.js");
  const { paintCells } = await import("/assets/gridimage.js");
  const t0 = performance.now();
  const cells = await inflateCells(data);
  const t1 = performance.now();
  const pixels = new Uint32Array(side * side);
  paintCells(cells, side, side, pixels);
  const t2 = performance.now();
  return { map_full_inflate_ms: t1 - t0, map_full_paint_ms: t2 - t1 };
}"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cells", type=int, default=2000, help="map side in cells (5 cm)")
    parser.add_argument("--seconds", type=float, default=10.0, help="measurement window (s)")
    parser.add_argument("--particles", action="store_true", help="show the particle layer")
    args = parser.parse_args()

    # playwright is a dev extra: imported here so that --help and the module import without it
    from playwright.sync_api import sync_playwright

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    robot = SyntheticRobot(args.cells)
    server = uvicorn.Server(uvicorn.Config(make_app(robot), host="127.0.0.1",
                                           port=port, log_level="warning"))  # fmt: skip
    threading.Thread(target=server.run, daemon=True).start()
    while not server.started:
        time.sleep(0.05)
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS
        )
        page = browser.new_page(viewport={"width": 1440, "height": 900})
        page.on("pageerror", lambda error: print("page error:", error))
        page.on("console", lambda m: print("console:", m.text) if m.type == "error" else None)
        page.goto(f"http://127.0.0.1:{port}/")
        page.wait_for_function(
            "window.wardslam?.live.view.meta && window.wardslam.live.view.stats.poses > 20",
            timeout=60_000,
        )
        if args.particles:
            page.click("label.toggle:has(#layer-particles)")
        page.wait_for_timeout(1000)
        result = page.evaluate(MEASURE_JS, args.seconds)
        half_known = robot.ros.copy()
        half_known[: args.cells // 2] = np.where(robot.walls[: args.cells // 2], 100, 0)
        result.update(page.evaluate(DECODE_JS, [encode_cells(half_known), args.cells]))
        result["map_cells"] = [args.cells, args.cells]
        result["particles_shown"] = args.particles
        browser.close()
    server.should_exit = True
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
