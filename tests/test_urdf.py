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


def test_shipped_urdf_loads_in_mujoco_and_agrees_with_pinocchio() -> None:
    """The shipped URDF loads unmodified in MuJoCo; body placements and the arm's joint-space inertia
    (fixed base) agree with Pinocchio's at random configurations -- a second, independent dynamics code."""
    mujoco = pytest.importorskip("mujoco")
    import pinocchio as pin

    path = str(default_urdf_path())
    mj = mujoco.MjModel.from_xml_path(path)
    md = mujoco.MjData(mj)
    pm = pin.buildModelFromUrdf(path)  # fixed base: the URDF root is welded to the world in both
    pd = pm.createData()
    names = ("link1", "link2", "link3", "link4", "wrist", "link5", "ee")
    joint_ids = [mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_JOINT, f"joint{j}") for j in range(1, 7)]
    qadr = [mj.jnt_qposadr[j] for j in joint_ids]
    rng = np.random.default_rng(7)
    for _ in range(5):
        theta = rng.uniform(-2.5, 2.5, 6)
        md.qpos[:] = 0.0
        md.qpos[qadr] = theta
        mujoco.mj_forward(mj, md)
        pin.forwardKinematics(pm, pd, theta)
        pin.updateFramePlacements(pm, pd)
        for name in names:
            bid = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_BODY, name)
            oMf = pd.oMf[pm.getFrameId(name)]
            np.testing.assert_allclose(md.xpos[bid], oMf.translation, atol=1e-12, err_msg=name)
            np.testing.assert_allclose(md.xmat[bid].reshape(3, 3), oMf.rotation, atol=1e-12, err_msg=name)
        full = np.zeros((mj.nv, mj.nv))
        try:  # MuJoCo >= 4: (model, data, dst); 3.x: (model, dst, qM)
            mujoco.mj_fullM(mj, md, full)
        except TypeError:
            mujoco.mj_fullM(mj, full, md.qM)
        m_mj = full[np.ix_(qadr, qadr)]
        m_pin = pin.crba(pm, pd, theta)
        m_pin = np.triu(m_pin) + np.triu(m_pin, 1).T
        # MuJoCo's 1e-9 kg wrist bound is the only difference
        np.testing.assert_allclose(m_mj, m_pin, atol=1e-8)
    masses = sorted(float(x) for x in mj.body_mass if x > 1e-6)
    assert masses == sorted([*RobotParams().link_masses, RobotParams().base_mass_full])
