"""What names a ROS bag, its topics, and its errors: the light half of :mod:`slamcore.io.rosbag`.

Importing ``rosbags`` costs about 8 MB of resident memory, so code that only has to tell a bag
from a CARMEN log (replay, the CLI, the server) imports this module and loads the reader
(:mod:`slamcore.io.rosbag`) only when it is given a bag.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

__all__ = ["BAG_SUFFIXES", "BagFormatError", "BagTopics", "is_bag"]

BAG_SUFFIXES = (".bag", ".db3", ".mcap")


@dataclass(frozen=True, slots=True)
class BagTopics:
    """Which topics and frame of a bag hold the robot's data (ROS defaults)."""

    scan: str = "/scan"
    odom: str = "/odom"
    imu: str = "/imu"
    base_frame: str = "base_link"


class BagFormatError(ValueError):
    """A bag that lacks what replay needs; the message says what the bag has."""

    def __init__(self, path: Path, reason: str) -> None:
        self.path = path
        self.reason = reason
        super().__init__(f"{path}: {reason}")


def is_bag(path: str | Path) -> bool:
    """Whether ``path`` names a ROS bag: a ``.bag``/``.db3``/``.mcap`` file or a bag folder."""
    path = Path(path)
    if path.suffix.lower() in BAG_SUFFIXES:
        return True
    return path.is_dir() and (path / "metadata.yaml").is_file()
