"""Shared fixtures: the robot description of this checkout, loaded once per session."""

from __future__ import annotations

import pytest

from gaits.robot import Robot
from snakectl.config import load_robot


@pytest.fixture(scope="session")
def robot() -> Robot:
    return load_robot()
