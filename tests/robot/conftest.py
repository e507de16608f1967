"""Fixtures of the robot tests: the shipped arms, loaded through the real loader.

Module scope: tests mutate the robots (configurations, limits, resolver state), so each
test module gets its own fresh robot, shared only by that module's tests."""

from __future__ import annotations

import pytest

from armservo.robot import Robot, load_robot


@pytest.fixture(scope="module")
def ur5() -> Robot:
    return load_robot("ur5")


@pytest.fixture(scope="module")
def panda() -> Robot:
    return load_robot("panda")
