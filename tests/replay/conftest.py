"""Fixtures of the replay tests. ``UPDATE_REFS=1`` makes the process-replay tests
re-write their reference logs (then compare against what they wrote): use it, or
``make replay-refs``, when a daemon's behaviour changes on purpose."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

DATA = Path(__file__).resolve().parents[1] / "data" / "replay"


@pytest.fixture
def update_refs() -> bool:
    return os.environ.get("UPDATE_REFS", "") not in ("", "0")


@pytest.fixture
def demo_log() -> Path:
    """The 3-robot demo run recorded by `make replay-refs` (camera frames included)."""
    return DATA / "demo3.lcmlog"
