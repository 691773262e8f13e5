"""Shared fixtures of the simulator tests: the shipped robot and a 1 m frame."""

from __future__ import annotations

import numpy as np
import pytest

from cubix_mission.environment import Environment
from cubix_mission.robot import Robot, load_robot

#: Corners of a 1 m cube frame standing on the ground, centred on the origin,
#: ordered like the exit points: 4 upper (z = 1) then 4 lower (z = 0).
FRAME_CORNERS = np.array(
    [[sx * 0.5, sy * 0.5, z] for z in (1.0, 0.0) for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1))]
)


@pytest.fixture(scope="session")
def robot() -> Robot:
    return load_robot("cubix")


@pytest.fixture
def empty_env() -> Environment:
    return Environment()
