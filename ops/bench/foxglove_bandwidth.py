"""Bytes per second one Foxglove viewer receives from the live demo robot at default rates.

    .venv/bin/python ops/bench/foxglove_bandwidth.py --seconds 20

Serves the app on 127.0.0.1 with the Foxglove view on, drives the demo hospital robot
(``server.features.demo``), subscribes one plain ``foxglove.sdk.v1`` client to every channel and
counts the message-data bytes per topic kind over ``--seconds`` after ``--settle`` seconds.
Prints one line per topic kind and the total in KiB/s.
"""

from __future__ import annotations

import argparse
import json
import socket
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path

import uvicorn
from websockets.sync.client import connect

from server.app import create_app
from server.features.demo import DemoRobot
from server.settings import Settings

SUBPROTOCOL = "foxglove.sdk.v1"


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def measure(url: str, settle_s: float, seconds: float) -> Counter:
    """Bytes per topic kind (``map``, ``scan``, ...) received over ``seconds``."""
    viewer = connect(url, subprotocols=[SUBPROTOCOL], max_size=None)
    topics: dict[int, str] = {}
    subscribed: set[int] = set()
    counts: Counter = Counter()
    start = time.monotonic()
    while time.monotonic() < start + settle_s + seconds:
        try:
            frame = viewer.recv(timeout=0.5)
        except TimeoutError:
            continue
        if isinstance(frame, str):
            message = json.loads(frame)
            if message["op"] == "advertise":
                fresh = [c for c in message["channels"] if c["id"] not in subscribed]
                for channel in fresh:
                    topics[channel["id"]] = channel["topic"].rsplit("/", 1)[-1]
                    subscribed.add(channel["id"])
                subscriptions = [{"id": c["id"], "channelId": c["id"]} for c in fresh]
                viewer.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
            continue
        if time.monotonic() >= start + settle_s:
            subscription_id = int.from_bytes(frame[1:5], "little")
            counts[topics[subscription_id]] += len(frame)
    viewer.close()
    return counts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="measured time (s)")
    parser.add_argument("--settle", type=float, default=5.0, help="time before measuring (s)")
    args = parser.parse_args()
    port, foxglove_port = free_port(), free_port()
    with tempfile.TemporaryDirectory() as data:
        settings = Settings(
            port=port, data_dir=Path(data), viser_enabled=False, foxglove_port=foxglove_port
        )
        robot_box: dict[str, DemoRobot] = {}

        def on_ready(app) -> None:
            robot_box["robot"] = DemoRobot(f"http://127.0.0.1:{port}")
            robot_box["robot"].start()

        app = create_app(settings, on_ready=on_ready)
        server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="error"))
        thread = threading.Thread(target=server.run, daemon=True)
        thread.start()
        while not (server.started and app.state.ready.is_set() and "robot" in robot_box):
            time.sleep(0.1)
        counts = measure(f"ws://127.0.0.1:{foxglove_port}", args.settle, args.seconds)
        robot_box["robot"].stop()
        server.should_exit = True
        thread.join(30)
    for kind, total in sorted(counts.items()):
        print(f"{kind:>10}: {total / args.seconds / 1024:8.1f} KiB/s")
    print(f"{'total':>10}: {sum(counts.values()) / args.seconds / 1024:8.1f} KiB/s per viewer")


if __name__ == "__main__":
    main()
