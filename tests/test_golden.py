"""Physics regression: the recorded golden trajectories (tests/golden.py) are reproduced to 1e-9."""

from __future__ import annotations

import numpy as np
import pytest
from golden import CASES, PATH, key, record

#: m, rad, kg (and their rates): the tolerance the speed work must hold (issue: env speed).
TOL = 1e-9


@pytest.mark.parametrize(("env_id", "tracking"), CASES)
def test_golden_trajectory(env_id, tracking):
    ref = np.load(PATH)
    got = record(env_id, tracking)
    for field in ("q", "v", "fuel", "m_hat", "d", "min_clearance", "reward"):
        want = ref[key(env_id, tracking, field)]
        assert got[field].shape == want.shape, field
        np.testing.assert_allclose(got[field], want, rtol=0, atol=TOL, err_msg=field)
    np.testing.assert_array_equal(got["collision"], ref[key(env_id, tracking, "collision")])


def test_golden_cases_exercise_the_physics():
    """The recording moves the robot, burns fuel and feels the disturbance (else it pins nothing)."""
    ref = np.load(PATH)
    for env_id, tracking in CASES:
        q = ref[key(env_id, tracking, "q")]
        assert len(q) == 60
        assert np.ptp(q[:, :3], axis=0).max() > 0.01 and np.ptp(q[:, 6:], axis=0).min() > 0.01
        assert ref[key(env_id, tracking, "fuel")][-1] > 1e-4
        # the base is 10 % heavier than the controller's model: the estimate must have moved toward it
        assert ref[key(env_id, tracking, "m_hat")][-1] > 200.5
