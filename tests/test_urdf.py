"""The shipped URDF is the generator's output for the frozen default parameters."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cfsr_gym.dynamics import RobotModel
from cfsr_gym.params import RobotParams, ScenarioParams
from cfsr_gym.urdf import default_urdf_path, generate_urdf


def test_shipped_urdf_matches_dataclass() -> None:
    assert default_urdf_path().read_text() == generate_urdf(RobotParams()), (
        "cfsr_gym/assets/cfsr.urdf is stale: regenerate it with `python -m cfsr_gym.urdf`"
    )


def test_user_urdf_with_other_arm(tmp_path) -> None:
    """A user-supplied URDF (here: longer links) loads and changes the kinematics accordingly."""
    params = dataclasses.replace(RobotParams(), link_lengths=(0.2, 0.3, 0.1, 0.16, 0.1))
    path = tmp_path / "long.urdf"
    path.write_text(generate_urdf(params))
    robot = RobotModel(params, urdf_path=path)
    # EE at theta = 0: x = 1.4 - 0.25 - 0.2 - (0.1 + 0.16 + 0.1), z = 0.5 + 0.3.
    np.testing.assert_allclose(robot.ee_position(ScenarioParams().q0), [0.59, 0.0, 0.8], atol=1e-12)


def test_generated_inertias_are_cylinders() -> None:
    robot = RobotModel()
    p = RobotParams()
    inertia = robot.model.inertias[3]  # link2, along +Z
    m, length, r = p.link_masses[1], p.link_lengths[1], p.link_radius
    np.testing.assert_allclose(
        np.diag(inertia.inertia), [m * (3 * r**2 + length**2) / 12] * 2 + [m * r**2 / 2]
    )
    np.testing.assert_allclose(inertia.lever, [0, 0, length / 2])
    assert inertia.mass == pytest.approx(m)
