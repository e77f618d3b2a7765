"""Shared fixtures: the one robot model (from the MJCF in assets/) and a MuJoCo world of the same file."""

from __future__ import annotations

import numpy as np
import pytest

from app.world.sim import Sim
from controllers import RobotModel
from tests.gen3 import Q0_PAPER, ROBOT_XML, SCENE_XML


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
