"""Closed-loop tests: tracking, adaptation, DT vs DCT fuel (paper Table 2), saturation, fuel, copying."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

from cfsr_gym.conventions import NQ
from cfsr_gym.disturbance import (
    ConstantDisturbance,
    ModelMismatch,
    RandomDisturbance,
    SinusoidalDisturbance,
    make_plant,
)
from cfsr_gym.dynamics import RobotModel
from cfsr_gym.params import RobotParams
from cfsr_gym.simulation import ClosedLoop, simulate

Q0 = np.array([1.4, 0, 0.5, 0, 0, 0, 0, 0, 0, 0, 0, 0], dtype=float)
LIMITS = RobotParams().effort_limits


def smooth_commands(seconds: float = 20.0) -> np.ndarray:
    """A smooth command moving base position, attitude and all joints together."""
    t = np.arange(int(seconds / 0.1)) * 0.1
    cmd = np.zeros((len(t), NQ))
    cmd[:, 0] = 0.02 * np.sin(2 * np.pi * t / 10)
    cmd[:, 1] = 0.015 * (1 - np.cos(2 * np.pi * t / 10))
    cmd[:, 3] = 0.02 * np.sin(2 * np.pi * t / 10)
    cmd[:, 5] = 0.01 * np.sin(2 * np.pi * t / 20)
    for j in range(6):
        cmd[:, 6 + j] = 0.1 * np.sin(2 * np.pi * t / 10 + j) * np.sin(np.pi * t / 20)
    return cmd


@pytest.fixture(scope="module")
def paper_commands() -> np.ndarray:
    """Paper scenario: reach from theta = 0 to the grasp point [0.5, 0, 0.5] in 25 s, base commanded still.

    The target joint angles come from damped least squares with the base held at [1.4, 0, 0.5]; the joint
    velocity is a raised-cosine bump (peak 0.072 rad/s, within the 0.15 rad/s limit).
    """
    m = RobotModel()
    q = Q0.copy()
    goal = np.array([0.5, 0.0, 0.5])
    for _ in range(60):
        jac = m.ee_jacobian(q)[:3, 6:]
        q[6:] += jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(3), goal - m.ee_position(q))
    assert np.linalg.norm(goal - m.ee_position(q)) < 1e-9
    duration = 25.0
    t = np.arange(int(duration / 0.1) + 20) * 0.1 + 0.1
    bump = np.where(t <= duration, (1 - np.cos(2 * np.pi * t / duration)) / duration, 0.0)
    cmd = np.zeros((len(t), NQ))
    cmd[:, 6:] = bump[:, None] * q[6:]
    return cmd


@pytest.mark.parametrize("tracking", ["DT", "DCT"])
def test_zero_command_holds_still(tracking):
    cl = ClosedLoop(tracking=tracking)
    out = simulate(cl, np.zeros((30, NQ)))
    assert np.abs(out["q"] - Q0).max() <= 1e-9
    assert np.abs(out["v"]).max() <= 1e-9
    assert out["fuel_used"][-1] == 0.0


def test_smooth_reference_is_tracked_exactly_without_disturbance():
    cl = ClosedLoop()
    out = simulate(cl, smooth_commands(20.0))
    assert np.abs(out["tracking_error"][-1]).max() <= 1e-4
    assert np.abs(out["tracking_error"]).max() <= 1e-4
    assert np.abs(out["q"][-1] - Q0).max() > 0.05  # it really moved
    assert not out["saturated"].any()


@pytest.mark.parametrize("base_error", [0.1, -0.1])
def test_mismatch_and_disturbance_error_bounded_and_mass_learnt(base_error):
    bound = np.r_[0.5, 0.5, 0.5, 0.1, 0.1, 0.1, np.full(6, 0.002)]
    cl = ClosedLoop(
        mismatch=ModelMismatch(base_mass=base_error, link_masses=0.1),
        disturbance=RandomDisturbance(bound) + SinusoidalDisturbance(np.r_[0.2, np.zeros(11)], 0.3),
        seed=1,
    )
    out = simulate(cl, smooth_commands(20.0))
    err = np.abs(out["tracking_error"]).max(0)
    assert err[:6].max() <= 5e-4  # base: m / rad
    assert err[6:].max() <= 0.05  # joints (the light wrist joints feel the torque noise most)
    m_true = out["base_mass"][-1]
    initial = abs(200.0 - m_true)
    final = abs(out["base_mass_estimate"][-1] - m_true)
    assert initial > 19.0
    assert final <= 0.5 * initial


def test_paper_scenario_dct_saves_fuel(paper_commands):
    res = {}
    for mode in ("DT", "DCT"):
        cl = ClosedLoop(tracking=mode)
        res[mode] = simulate(cl, paper_commands)
        assert np.abs(res[mode]["tracking_error"]).max() <= 1e-4, mode
    dt_fuel, dct_fuel = res["DT"]["fuel_used"][-1], res["DCT"]["fuel_used"][-1]
    assert 2e-4 < dt_fuel < 2e-3  # 6.3e-4 kg measured
    assert dct_fuel <= 0.1 * dt_fuel
    # DT holds the base; DCT lets it float (the arm's reaction moves it by millimetres / centiradians)
    assert np.abs(res["DT"]["q"][-1, :6] - Q0[:6]).max() < 1e-5
    assert np.abs(res["DCT"]["q"][-1, :6] - Q0[:6]).max() > 1e-3
    # both reach the grasp point's neighbourhood with the arm; DT exactly (its base did not move)
    m = RobotModel()
    assert np.linalg.norm(m.ee_position(res["DT"]["q"][-1]) - [0.5, 0.0, 0.5]) < 1e-4


def test_saturation_never_exceeded_and_fuel_monotone():
    cl = ClosedLoop()
    q0 = Q0.copy()
    q0[3:6] = [0.2, -0.3, 0.25]
    cl.reset(q0)
    rng = np.random.default_rng(0)
    vmax = RobotParams().velocity_limits
    cmds = rng.choice([-1.0, 1.0], size=(40, NQ)) * vmax  # bang-bang at the velocity limits
    out = simulate(cl, cmds, log=True)
    assert out["saturated"].any()
    assert np.all(out["effort_max"] <= LIMITS + 1e-9)
    inner = out["inner"]
    assert np.all(np.abs(inner["effort"]) <= LIMITS + 1e-9)
    used = inner["fuel_used"]
    assert np.all(np.diff(used) >= 0) and np.all(out["fuel_used_step"] >= 0)
    assert np.isclose(out["fuel_used"][-1] + cl.fuel_remaining, RobotParams().fuel_mass)
    assert np.isclose(out["base_mass"][-1], 200.0 - out["fuel_used"][-1])  # plant follows the fuel


def test_empty_tank_cuts_thrust_but_arm_still_moves():
    cl = ClosedLoop()
    cl.reset(fuel=0.0)
    cmd = np.zeros((20, NQ))
    cmd[:, 0] = 0.02
    cmd[:, 7] = 0.1
    out = simulate(cl, cmd, log=True)
    assert np.all(out["inner"]["effort"][:, :6] == 0.0)
    assert out["fuel_used"][-1] == 0.0
    assert abs(out["q"][-1, 7] - Q0[7] - (0.1 * 2.0 - 0.05 * 0.1)) < 1e-3  # joint tracks its reference
    # base only moves by the arm's reaction (momentum stays zero), not by the commanded 0.02 m/s
    lin, _ = cl.plant.momentum(cl.q, cl.v)
    assert np.abs(lin).max() < 1e-9


def test_deepcopy_and_pickle_continue_identically():
    cl = ClosedLoop(
        tracking="DCT",
        mismatch=ModelMismatch(base_mass=0.05, link_masses=(0.1, 0, 0, 0, -0.1), payload_mass=0.5),
        disturbance=RandomDisturbance(0.1) + ConstantDisturbance(np.r_[0.1, np.zeros(11)]),
        seed=7,
    )
    cmds = smooth_commands(2.0)
    simulate(cl, cmds[:5])
    clones = [copy.deepcopy(cl), pickle.loads(pickle.dumps(cl))]
    for c in clones:
        assert c.plant.total_mass == pytest.approx(cl.plant.total_mass, abs=1e-12)
        assert c.plant is not cl.plant and c.controller.model is c.nominal
    ref = simulate(cl, cmds[5:])
    for c in clones:
        out = simulate(c, cmds[5:])
        np.testing.assert_array_equal(out["q"], ref["q"])
        assert out["base_mass_estimate"][-1] == ref["base_mass_estimate"][-1]


def test_same_seed_same_run_other_seed_differs():
    def run(seed):
        cl = ClosedLoop(disturbance=RandomDisturbance(0.5), seed=seed)
        return simulate(cl, smooth_commands(1.0))["q"]

    np.testing.assert_array_equal(run(3), run(3))
    assert np.abs(run(3) - run(4)).max() > 1e-9


def test_make_plant_mismatch():
    nominal = RobotModel()
    plant = make_plant(nominal, ModelMismatch(base_mass=0.1, link_masses=0.2, payload_mass=0.7))
    assert plant.base_mass == pytest.approx(220.0)
    assert plant.total_mass == pytest.approx(220.0 + 19.0 * 1.2 + 0.7)
    assert nominal.total_mass == pytest.approx(219.0)  # nominal untouched
    plant.set_fuel(40.0)
    assert plant.base_mass == pytest.approx(180.0)  # fuel burn keeps the dry-mass error
    with pytest.raises(ValueError, match="payload_mass"):
        ModelMismatch(payload_mass=-1.0)


def test_bad_input_raises():
    cl = ClosedLoop()
    with pytest.raises(ValueError, match="NaN"):
        cl.step(np.r_[np.nan, np.zeros(11)])
    with pytest.raises(ValueError, match="shape"):
        cl.step(np.zeros(6))
    with pytest.raises(ValueError, match="tracking"):
        ClosedLoop(tracking="free")
    with pytest.raises(ValueError, match="commands"):
        simulate(cl, np.zeros((3, 11)))
    with pytest.raises(ValueError, match="gamma"):
        ClosedLoop(controller_kwargs=dict(gamma=0.2))
    with pytest.raises(ValueError, match="q0"):
        cl.reset(np.zeros(5))
