"""Shared fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "missions"


@pytest.fixture
def paper_mission_path() -> Path:
    return MISSIONS / "paper_rectangle.toml"


@pytest.fixture
def demo_mission_path() -> Path:
    return MISSIONS / "quick_demo.toml"
