"""Shared test fixtures: free ports, paths to configs and to the shared real-world data."""

from __future__ import annotations

import os
import socket
from pathlib import Path

import pytest

QUICK_TIER = "not scenario and not px4"


def pytest_configure(config):
    # Plain `pytest` (no paths named, no -m) is the quick tier: the long flights and the PX4 SITL runs are
    # chosen with -m (scripts/test.sh, the README's test command, runs them; `scripts/test.sh --all` also the
    # `slow` ones).  A test named by path or node id always runs, whatever its markers.
    if not config.option.markexpr and config.args_source == pytest.Config.ArgsSource.TESTPATHS:
        config.option.markexpr = QUICK_TIER

os.environ.setdefault("MAVLINK20", "1")

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"
SHARED_DATA = ROOT.parent / "shared" / "data"


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def shared_data() -> Path:
    """../shared/data beside the project; tests that need it fail loudly if it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.fail(f"shared test data folder is missing: {SHARED_DATA} (see README, 'Test data')")
    return SHARED_DATA
