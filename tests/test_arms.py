"""Standard arms as they come (cfsr_gym/arms.py): the UR5 and the Panda of example-robot-data mounted on the
spacecraft base from their own URDFs, with the errors a user meets on the way."""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pinocchio as pin
import pytest

import cfsr_gym  # noqa: F401
from cfsr_gym.arms import mount_arm
from cfsr_gym.dynamics import RobotModel
from cfsr_gym.params import RobotParams


def _share() -> Path:
    import site

    for root in [*site.getsitepackages(), site.getusersitepackages()]:
        share = Path(root) / "cmeel.prefix" / "share"
        if (share / "example-robot-data" / "robots").is_dir():
            return share
    pytest.skip("example-robot-data is not installed (pip install example-robot-data; in the test extra)")


@pytest.fixture(scope="module")
def erd():
    share = _share()
    robots = share / "example-robot-data" / "robots"
    return {
        "share": str(share),
        "ur5": str(robots / "ur_description" / "urdf" / "ur5_robot.urdf"),
        "panda": str(robots / "panda_description" / "urdf" / "panda.urdf"),
    }


PANDA_Q0 = [0.0, 0.5, 0.0, -2.0, 0.0, 2.5, 0.8]
#: A Panda mount for reaching (README): its axis along the base's z, 10 cm out from the -X face's centre,
#: link 0's narrow side flush with the face; on the default mount (axis along -X) the grasp point is 0.65 m
#: straight up its axis, where no posture puts the hand on it more than 1 cm clear of the target or itself.
PANDA_MOUNT = ((-0.35, 0.0, 0.0), (0.0, 0.0, math.pi / 2))
#: A start on that mount with the hand 15 cm out along the approach line (tool axis 10 degrees off e_p).
PANDA_REACH_Q0 = [-0.822, -0.851, 2.767, -2.755, -2.709, 1.486, -2.703]
#: A UR5 start with its flange towards the target (tool axis within 4° of e_p), elbow clear of it (README).
UR5_Q0 = [-2.161, -0.213, -2.887, -1.672, -1.541, 0.0]


def test_ur5_and_panda_mount_from_their_own_urdfs(erd):
    ur5 = gym.make("CFSR/Reach-v0", arm_urdf=erd["ur5"], ee_frame="ee_link", package_dirs=[erd["share"]])
    panda = gym.make(
        "CFSR/Reach-v0",
        arm_urdf=erd["panda"],
        ee_frame="panda_hand_tcp",
        package_dirs=[erd["share"]],
        arm_q0=PANDA_Q0,
        joint_limits="urdf",
    )
    assert ur5.action_space.shape == (12,) and panda.action_space.shape == (13,)
    u, p = ur5.unwrapped, panda.unwrapped
    assert u.arm.joints[0] == "shoulder_pan_joint" and u.arm.locked == ()
    assert p.arm.locked == ("panda_finger_joint1", "panda_finger_joint2")
    # efforts: the smaller of the URDF's (UR5 wrists 28, Panda wrists 12 N m) and the env's 20 N m
    assert u.robot_params.max_joint_torque == 20.0 and p.robot_params.max_joint_torque == 12.0
    # velocities: the env's 0.15 rad/s unless joint_limits="urdf" (the Panda's smallest, 2.175 rad/s)
    assert u.robot_params.joint_vel_limit == 0.15 and p.robot_params.joint_vel_limit == 2.175
    np.testing.assert_allclose(p.sim.q[6:], PANDA_Q0)
    # the arm's root sits at the centre of the base's -X face, its z axis along -X
    plant = u.plant
    plant.forward(u.sim.q)
    root = plant.model.frames[plant.model.getFrameId("base_link")]
    placement = plant.data.oMf[plant.model.getFrameId("base_link")]
    assert root.parentJoint == 1
    base = plant.data.oMi[1]
    rel = base.inverse() * placement
    np.testing.assert_allclose(rel.translation, [-0.25, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(rel.rotation[:, 2], [-1.0, 0.0, 0.0], atol=1e-12)


def test_locked_fingers_are_pinocchios_reduced_model(erd):
    """The mounted Panda's arm block of the mass matrix equals that of Pinocchio's reduced model of the
    Panda's own URDF with the fingers locked at the neutral configuration, at random arm angles."""
    own = pin.buildModelFromUrdf(erd["panda"])
    lock = [own.getJointId(n) for n in ("panda_finger_joint1", "panda_finger_joint2")]
    reduced = pin.buildReducedModel(own, lock, pin.neutral(own))
    arm = mount_arm(erd["panda"], "panda_hand_tcp", [erd["share"]])
    ours = RobotModel(RobotParams(), arm.path)
    rng = np.random.default_rng(0)
    rd = reduced.createData()
    for _ in range(5):
        theta = rng.uniform(-1.5, 1.5, 7)
        q = np.r_[rng.normal(size=3), rng.uniform(-0.3, 0.3, 3), theta]
        m_ours = ours.mass_matrix(q)[6:, 6:]
        m_ref = pin.crba(reduced, rd, theta)
        m_ref = np.triu(m_ref) + np.triu(m_ref, 1).T
        np.testing.assert_allclose(m_ours, m_ref, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("arm", ["ur5", "panda"])
def test_compiled_and_python_paths_agree_on_mounted_arms(erd, arm, monkeypatch):
    """The mounted UR5 (6 joints, the fixed-size instance) and Panda (7, the dynamic one) step compiled by
    default, and equal the Python reference path (CFSR_FAST=0) to 1e-9 over random commands."""
    from cfsr_gym.simulation import fast_path_available

    if not fast_path_available():
        pytest.skip("cfsr_gym._fastloop is not built")
    kw = {"arm_urdf": erd[arm], "package_dirs": [erd["share"]], "tracking": "DCT"}
    kw.update({"ee_frame": "ee_link"} if arm == "ur5" else {"ee_frame": "panda_hand_tcp", "arm_q0": PANDA_Q0})
    fast = gym.make("CFSR/Reach-v0", **kw).unwrapped
    monkeypatch.setenv("CFSR_FAST", "0")
    py = gym.make("CFSR/Reach-v0", **kw).unwrapped
    assert fast.sim.uses_fast_path and py.sim._fast is None
    fast.reset(seed=1)
    py.reset(seed=1)
    rng = np.random.default_rng(2)
    for _ in range(15):
        a = rng.uniform(-1, 1, fast.action_space.shape).astype(np.float32)
        fast.step(a)
        py.step(a)
        np.testing.assert_allclose(fast.sim.q, py.sim.q, rtol=0, atol=1e-9)
        np.testing.assert_allclose(fast.sim.v, py.sim.v, rtol=0, atol=1e-9)
    assert np.abs(fast.sim.q[6:] - PANDA_Q0 if arm == "panda" else fast.sim.q[6:]).max() > 0.01


def test_tool_axis_is_the_last_links_direction(erd):
    """The tool axis (the planner's funnel and tool rows, the goal-posture check) is the direction from the
    EE frame's joint to the EE point: the shipped arm's link z exactly, the UR5's flange axis (its
    wrist_3 geometry frame's y, not z), the Panda's hand axis (link 7's z)."""
    import pinocchio as pin

    from cfsr_gym.dynamics import tool_axis

    shipped = gym.make("CFSR/Reach-v0").unwrapped.plant
    ur5 = gym.make("CFSR/Reach-v0", arm_urdf=erd["ur5"], ee_frame="ee_link", package_dirs=[erd["share"]])
    panda = gym.make("CFSR/Reach-v0", arm_urdf=erd["panda"], ee_frame="panda_hand_tcp",
                     package_dirs=[erd["share"]], arm_q0=PANDA_Q0)  # fmt: skip
    assert shipped.ee_axis == (2, 1.0)
    assert ur5.unwrapped.plant.ee_axis == (1, 1.0) and panda.unwrapped.plant.ee_axis == (2, 1.0)
    for m in (shipped, ur5.unwrapped.plant, panda.unwrapped.plant):
        q = pin.randomConfiguration(m.model, -np.ones(m.nq), np.ones(m.nq))
        m.forward(q)
        j = m.model.frames[m.ee_frame].parentJoint
        u = m.ee_position(q) - m.data.oMi[j].translation
        axis = tool_axis(m.body_placements(q)[m.ee_body], m.ee_axis)
        np.testing.assert_allclose(axis, u / np.linalg.norm(u), atol=1e-9)


def test_the_tool_is_every_body_on_the_ee_joint(erd):
    """The tool bodies (grasp contact, no target row near the grasp point): the shipped arm's link 5 alone,
    the UR5's wrist 3 and its 1 cm ``ee_link`` box, the Panda's link 7, hand and fingers."""
    shipped = gym.make("CFSR/Reach-v0").unwrapped
    ur5 = gym.make("CFSR/Reach-v0", arm_urdf=erd["ur5"], ee_frame="ee_link", package_dirs=[erd["share"]])
    panda = gym.make("CFSR/Reach-v0", arm_urdf=erd["panda"], ee_frame="panda_hand_tcp",
                     package_dirs=[erd["share"]], arm_q0=PANDA_Q0)  # fmt: skip
    assert shipped.plant.tool_bodies == ("link5",)
    assert ur5.unwrapped.plant.tool_bodies == ("wrist_3_link", "ee_link")
    assert panda.unwrapped.plant.tool_bodies == (
        "panda_link7",
        "panda_hand",
        "panda_leftfinger",
        "panda_rightfinger",
    )


def test_planner_reaches_with_a_mounted_ur5(erd):
    """With the UR5's ee_link box part of the tool, the planner reaches within 5 mm without a contact (it
    stopped 5.5 mm out while the target rows held the box 1 cm off); seed 0 of the acceptance's 0-9."""
    from cfsr_gym.episode import run_episode
    from planners.nsga2 import NSGA2Planner

    kw = {"arm_urdf": erd["ur5"], "ee_frame": "ee_link", "package_dirs": [erd["share"]], "arm_q0": UR5_Q0}
    env = gym.make("CFSR/RandomReach-v0", **kw)
    ep = run_episode(env, NSGA2Planner(env, seed=0), 0, max_steps=400)
    assert ep.terminated and ep.info["is_success"] and not ep.info["is_collision"]
    assert ep.info["d"] < 5e-3


def test_greedy_reaches_with_a_mounted_ur5(erd):
    """From a start with the flange towards the target, the greedy agent reaches a random task within 5 mm
    without touching anything (seed 0 of the acceptance's 0-9: all ten in the closing measurement)."""
    from cfsr_gym.episode import run_episode
    from training.greedy import GreedyReachAgent

    kw = {"arm_urdf": erd["ur5"], "ee_frame": "ee_link", "package_dirs": [erd["share"]], "arm_q0": UR5_Q0}
    env = gym.make("CFSR/RandomReach-v0", **kw)
    ep = run_episode(env, GreedyReachAgent(env), 0, max_steps=400)
    assert ep.terminated and ep.info["is_success"] and not ep.info["is_collision"]  # a contact ends it
    assert ep.info["d"] < 5e-3


def test_greedy_reaches_with_a_mounted_panda(erd):
    """On the reaching mount, from a start with the hand along the approach line, the greedy agent reaches a
    random task within 5 mm without touching anything (seed 0 of the acceptance's 0-9: all ten, and the ten
    development seeds 100-109, in the closing measurement)."""
    from cfsr_gym.episode import run_episode
    from training.greedy import GreedyReachAgent

    kw = {"ee_frame": "panda_hand_tcp", "package_dirs": [erd["share"]], "arm_q0": PANDA_REACH_Q0}
    env = gym.make("CFSR/RandomReach-v0", arm_urdf=erd["panda"], mount=PANDA_MOUNT, **kw)
    ep = run_episode(env, GreedyReachAgent(env), 0, max_steps=400)
    assert ep.terminated and ep.info["is_success"] and not ep.info["is_collision"]
    assert ep.info["d"] < 5e-3


@pytest.mark.parametrize("arm", ["ur5", "panda"])
def test_a_random_task_with_a_mounted_arm_resets_and_passes_the_checker(erd, arm):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    kw = {"ee_frame": "ee_link"} if arm == "ur5" else {"ee_frame": "panda_hand_tcp", "arm_q0": PANDA_Q0}
    env = gym.make("CFSR/RandomReach-v0", arm_urdf=erd[arm], package_dirs=[erd["share"]], **kw)
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped)
    n_act = 12 if arm == "ur5" else 13
    obs, info = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape and np.isfinite(obs).all()
    obs, *_ = env.step(np.zeros(n_act, dtype=np.float32))
    assert np.isfinite(obs).all()


def test_mounting_errors_say_what_is_wrong(erd, tmp_path):
    kw = {"arm_urdf": erd["panda"], "package_dirs": [erd["share"]]}
    with pytest.raises(
        ValueError, match=r"ee_frame 'tcp' is not a link of .*panda.urdf; its links: panda_link0"
    ):
        gym.make("CFSR/Reach-v0", ee_frame="tcp", **kw)
    with pytest.raises(ValueError, match="no revolute chain from 'panda_link0' to 'panda_link0'"):
        gym.make("CFSR/Reach-v0", ee_frame="panda_link0", **kw)
    with pytest.raises(ValueError, match="prismatic.*revolute joints only"):
        gym.make("CFSR/Reach-v0", ee_frame="panda_leftfinger", **kw)
    with pytest.raises(FileNotFoundError, match=r"mesh 'package://example-robot-data/.*looked in"):
        mount_arm(erd["panda"], "panda_hand_tcp", package_dirs=[str(tmp_path)], out_dir=tmp_path)
    with pytest.raises(ValueError, match="urdf_path .* or arm_urdf .*, not both"):
        gym.make("CFSR/Reach-v0", urdf_path=erd["ur5"], ee_frame="ee_link", **kw)
    with pytest.raises(ValueError, match="arm_urdf needs ee_frame"):
        gym.make("CFSR/Reach-v0", **kw)
    with pytest.raises(ValueError, match="arm_q0 must hold 7 finite angles"):
        gym.make("CFSR/Reach-v0", ee_frame="panda_hand_tcp", arm_q0=[0.0] * 6, **kw)
    # the Panda's neutral pose reaches into the client: the error says how to start it elsewhere
    with pytest.raises(ValueError, match=r"start configuration is in collision .*arm_q0=\[\.\.\.\]"):
        gym.make("CFSR/Reach-v0", ee_frame="panda_hand_tcp", **kw)


def test_cfsr_evaluate_runs_a_mounted_arm(erd, tmp_path, capsys):
    from conftest import read_csv

    from training import evaluate as ev

    out = tmp_path / "out"
    args = ["--agents", "greedy", "--envs", "CFSR/RandomReach-v0", "--seeds", "0", "--max-steps", "3"]
    args += ["--arm-urdf", erd["panda"], "--ee-frame", "panda_hand_tcp", "--package-dirs", erd["share"]]
    (xyz, rpy) = PANDA_MOUNT
    args += ["--arm-q0", *map(str, PANDA_REACH_Q0), "--mount", *map(str, (*xyz, *rpy))]
    args += ["--workers", "1", "--no-plots", "--no-progress", "-o", str(out)]
    assert ev.main(args) == 0
    (row,) = read_csv(out / "episodes.csv")
    assert row["agent"] == "greedy" and int(row["n_steps"]) == 3
    # the mount arrived: on the reaching mount the start is 20 cm from the target; on the default mount
    # this start is not even collision-free
    assert float(row["min_clearance_m"]) > 0.1
    for bad, msg in (
        (["--ee-frame", "x"], "--ee-frame, --package-dirs, --arm-q0 and --mount go with --arm-urdf"),
        (
            ["--arm-urdf", erd["panda"], "--ee-frame", "panda_hand", "--mount", "1", "2"],
            "--mount: expected 6 arguments",
        ),
        (["--arm-urdf", erd["panda"]], "--arm-urdf needs --ee-frame"),
        (["--arm-urdf", erd["ur5"], "--ee-frame", "ee_link", "--urdf", erd["ur5"]], "give one robot"),
    ):
        with pytest.raises(SystemExit):
            ev.main(["--agents", "greedy", "--seeds", "0", *bad, "-o", str(tmp_path / "bad")])
        assert msg in capsys.readouterr().err
