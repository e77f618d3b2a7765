"""Shared fixtures (the one robot model from the MJCF in assets/, a MuJoCo world of the same file) and the units
the suite's two workers take."""

from __future__ import annotations

import numpy as np
import pytest

from app.world.sim import Sim
from controllers import RobotModel
from tests.gen3 import Q0_PAPER, ROBOT_XML, SCENE_XML


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The units pytest-xdist hands its workers (`--dist loadgroup`, pyproject.toml): a test file, so its module
    fixtures start once, and the browser tests of every file together, so one Chromium draws at a time."""
    for item in items:
        group = "browser" if item.get_closest_marker("browser") else item.path.stem
        item.add_marker(pytest.mark.xdist_group(group))


@pytest.fixture(scope="session")
def robot() -> RobotModel:
    return RobotModel.from_mjcf(ROBOT_XML)


@pytest.fixture()
def sim(robot: RobotModel) -> Sim:
    return Sim(robot.joint_names, SCENE_XML)


def random_states(n: int, seed: int = 0, spread: float = 1.0) -> list[tuple[np.ndarray, np.ndarray]]:
    """n random (q, v) around the paper's q₀, inside the joint ranges, with |v| ~ 1 rad/s."""
    rng = np.random.default_rng(seed)
    states = []
    for _ in range(n):
        q = Q0_PAPER + spread * rng.uniform(-1, 1, 7)
        q[[1, 3, 5]] = np.clip(q[[1, 3, 5]], -2.0, 2.0)
        states.append((q, rng.normal(0.0, 1.0, 7)))
    return states
