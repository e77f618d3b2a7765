"""The Gen3's files and figures as the tests use them, read from its description (assets/gen3/robot.toml)."""

from __future__ import annotations

from app.world.robots import load_robot

GEN3 = load_robot("gen3")
ROBOT_XML = GEN3.mjcf
SCENE_XML = GEN3.scene
Q0_PAPER = GEN3.q0
SCENARIOS = GEN3.scenarios
