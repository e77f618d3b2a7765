"""Named scenarios: initial posture, initial reference pose and goal pose (world frame, m and rad)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Q0_PAPER = np.pi * np.array([-0.1, 0.1, 0.6, -0.5, 0.2, -0.5, 0.0])
RECOVERY_POSTURE = Q0_PAPER  # well-conditioned (μ ≈ 0.039): where the QP controllers head out of a degenerate singularity


@dataclass(frozen=True)
class Scenario:
    """An experiment's set-up. `reference_*` None means the reference starts at the tool pose at q0."""

    name: str
    description: str
    q0: np.ndarray
    goal_rpy: np.ndarray
    goal_position: np.ndarray
    reference_rpy: np.ndarray | None = None
    reference_position: np.ndarray | None = None


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario(
            name="paper",
            description="The paper's experiment: a goal 1.5 m from the base, beyond the ~0.9 m reach.",
            q0=Q0_PAPER,
            goal_rpy=np.array([np.pi, 0.0, np.pi / 2]),
            goal_position=np.array([0.2, 1.4, 0.5]),
            reference_rpy=np.array([np.pi - 0.5, 0.0, np.pi / 2]),
            reference_position=np.array([0.2, 0.3, 0.4]),
        ),
        Scenario(
            name="reachable",
            description="A reachable goal 25 cm from the start, away from singularities.",
            q0=Q0_PAPER,
            goal_rpy=np.array([np.pi, 0.0, np.pi / 2]),
            goal_position=np.array([0.35, 0.45, 0.3]),
        ),
        Scenario(
            name="overhead",
            description="A goal straight above the base at full reach: the shoulder and elbow align.",
            q0=Q0_PAPER,
            goal_rpy=np.array([0.0, 0.0, np.pi / 2]),
            goal_position=np.array([0.0, 0.0, 1.35]),
        ),
    )
}


def get_scenario(name: str) -> Scenario:
    """The scenario called `name`, or KeyError listing the known ones."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise KeyError(f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)}") from None
