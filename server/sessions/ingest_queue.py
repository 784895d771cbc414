"""The bounded per-session queue between the event loop and the session's worker thread.

Odometry, IMU and commands are small and always kept (up to a hard memory cap); scans are
bounded: when ``max_scans`` are waiting, the oldest unprocessed scan is dropped and returned to
the caller to be counted. Replay jobs use ``block=True`` instead, which waits for room.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any

SCAN = "scan"
ODOMETRY = "odometry"
IMU = "imu"
CALL = "call"

SMALL_ITEMS_PER_SCAN = 64


class QueueClosed(RuntimeError):
    """The session is stopping and takes no more input."""


@dataclass(slots=True)
class Item:
    kind: str
    payload: Any
    received: float = field(default_factory=time.monotonic)
    future: Future | None = None


class IngestQueue:
    def __init__(self, max_scans: int) -> None:
        self.max_scans = max_scans
        self.max_items = max(1024, max_scans * SMALL_ITEMS_PER_SCAN)
        self._items: deque[Item] = deque()
        self._scans = 0
        self._closed = False
        self._cond = threading.Condition()
        self._getters = 0  # threads waiting in get() for an item
        self._putters = 0  # threads waiting in put(block=True) for room

    def put(self, item: Item, block: bool = False, timeout: float | None = None) -> list[Item]:
        """Enqueue ``item``; return the items dropped to make room (oldest scans first)."""
        dropped: list[Item] = []
        with self._cond:
            if self._closed:
                raise QueueClosed("session is stopping")
            if item.kind == SCAN:
                if block and self._scans >= self.max_scans:
                    deadline = None if timeout is None else time.monotonic() + timeout
                    while self._scans >= self.max_scans and not self._closed:
                        remaining = None if deadline is None else deadline - time.monotonic()
                        if remaining is not None and remaining <= 0:
                            break
                        self._putters += 1
                        try:
                            self._cond.wait(remaining)
                        finally:
                            self._putters -= 1
                    if self._closed:
                        raise QueueClosed("session is stopping")
                while self._scans >= self.max_scans:
                    dropped.append(self._remove_oldest(SCAN))
            elif item.kind != CALL and len(self._items) >= self.max_items:
                # Memory guard only: a robot flooding odometry without scans loses its oldest.
                oldest = self._remove_oldest(item.kind)
                if oldest is not None:
                    dropped.append(oldest)
            self._items.append(item)
            if item.kind == SCAN:
                self._scans += 1
            if self._getters:
                # Only a waiting worker needs waking: notifying a busy one costs a GIL handoff
                # per message (the load profile's largest item on the event loop).
                self._cond.notify_all()
        return dropped

    def _remove_oldest(self, kind: str) -> Item | None:
        for index, queued in enumerate(self._items):
            if queued.kind == kind:
                del self._items[index]
                if kind == SCAN:
                    self._scans -= 1
                return queued
        return None

    def get(self, timeout: float) -> Item | None:
        """Next item in arrival order, or None after ``timeout`` seconds (or when closed)."""
        with self._cond:
            if not self._items and not self._closed:
                self._getters += 1
                try:
                    self._cond.wait(timeout)
                finally:
                    self._getters -= 1
            if not self._items:
                return None
            item = self._items.popleft()
            if item.kind == SCAN:
                self._scans -= 1
                if self._putters:
                    self._cond.notify_all()
            return item

    def close(self) -> list[Item]:
        """Refuse further input and return what was still waiting."""
        with self._cond:
            self._closed = True
            remaining = list(self._items)
            self._items.clear()
            self._scans = 0
            self._cond.notify_all()
            return remaining

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def depth(self) -> int:
        return len(self._items)

    @property
    def scans_waiting(self) -> int:
        return self._scans

    def oldest_age(self) -> float:
        with self._cond:
            if not self._items:
                return 0.0
            return max(0.0, time.monotonic() - self._items[0].received)
