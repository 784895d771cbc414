"""Shared fixtures: dataset location (tests skip clearly when it is absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

from slamcore.datasets import datasets_dir


@pytest.fixture(scope="session")
def datasets() -> Path:
    root = datasets_dir()
    if root is None:
        pytest.skip("CARMEN datasets not found: set SLAM_DATASETS or provide ../shared/datasets")
    return root
