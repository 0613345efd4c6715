"""Arms of any length (issue 12, part 3): a 7-joint arm with STL-mesh links (tests/narm.py) through the whole
stack (model, closed loop, env and its checkers, greedy agent, NSGA-II planner, cfsr-evaluate, collision
pairs, bad input), and 1- and 3-joint arms through the env and one planner step."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pinocchio as pin
import pytest
from conftest import read_csv
from narm import ARM7, write_arm_urdf

import cfsr_gym  # noqa: F401  (registers the env ids)
from cfsr_gym.collision import CollisionScene
from cfsr_gym.disturbance import ConstantDisturbance, ModelMismatch, RandomDisturbance, make_plant
from cfsr_gym.dynamics import RobotModel
from cfsr_gym.envs.observation import FIELDS, ObservationLayout
from cfsr_gym.kinematics import BatchKinematics
from cfsr_gym.params import RobotParams
from cfsr_gym.simulation import ClosedLoop
from planners.nsga2 import NSGA2Planner
from training import evaluate as ev
from training.agents import GreedyReachAgent

N = 7
NQ = 6 + N


@pytest.fixture(scope="module")
def urdf(tmp_path_factory):
    return write_arm_urdf(tmp_path_factory.mktemp("arm7"))


@pytest.fixture(scope="module")
def robot(urdf):
    return RobotModel(urdf_path=urdf)


def q_start() -> np.ndarray:
    return np.r_[1.4, 0.0, 0.5, 0.0, 0.0, 0.0, np.zeros(N)]


def obs_size(n_joints: int, n_bodies: int, n_arm: int, slots: int = 3) -> int:
    """The documented observation size (env docstring, ObservationLayout)."""
    return 3 * (6 + n_joints) + n_bodies + n_arm + 4 * slots + 23


# ------------------------------------------------------------------------------------------ model
def test_model_follows_the_urdf(robot):
    assert (robot.n_joints, robot.nq) == (N, NQ)
    assert robot.body_names == ("base", *(f"link{k}" for k in range(1, N + 1)))
    assert [s.kind for s in robot.body_shapes.values()] == ["box"] + ["mesh"] * N
    assert robot.ee_body == "link7"
    np.testing.assert_allclose(robot.ee_position(q_start()), [0.658, 0.0, 0.75], atol=1e-12)
    assert robot.total_mass == pytest.approx(200.0 + sum(link[3] for link in ARM7))
    np.testing.assert_array_equal(robot.velocity_limits, np.r_[np.full(6, 0.05), np.full(N, 0.15)])
    # user scalar limits apply to every joint
    p = RobotParams(joint_vel_limit=0.2, max_joint_torque=5.0)
    np.testing.assert_array_equal(p.velocity_limits_for(N)[6:], np.full(N, 0.2))
    np.testing.assert_array_equal(
        p.effort_limits_for(N), np.r_[np.full(3, 10.0), np.full(3, 2.0), np.full(N, 5.0)]
    )
    assert RobotParams().velocity_limits.shape == (12,)  # the paper robot's


def test_batch_kinematics_match_pinocchio(robot):
    kin = BatchKinematics(robot)
    rng = np.random.default_rng(0)
    q = q_start() + rng.uniform(-0.5, 0.5, (5, NQ))
    fk = kin.forward(q)
    jac = kin.ee_jacobian(q, fk)
    assert jac.shape == (5, 6, NQ)
    for i in range(5):
        np.testing.assert_allclose(fk.ee_pos[i], robot.ee_position(q[i]), atol=1e-12)
        np.testing.assert_allclose(jac[i], robot.ee_jacobian(q[i]), atol=1e-12)
        np.testing.assert_allclose(kin.manipulability(q[i : i + 1])[0], robot.manipulability(q[i]), rtol=1e-9)
        for name, t in robot.body_placements(q[i]).items():
            np.testing.assert_allclose(fk.body_placements[name][i], t, atol=1e-12)


def test_closed_loop_tracks_on_the_compiled_path(robot):
    cmd = np.r_[0.01, 0.0, 0.0, 0.0, 0.0, 0.01, np.full(N, 0.05)]
    for dist in (None, RandomDisturbance(0.05)):
        cl = ClosedLoop("DCT", nominal=robot.copy(), disturbance=dist, seed=0)
        assert cl.nq == NQ and cl.uses_fast_path  # 7 joints: the compiled loop's dynamic-size instance
        for _ in range(3):
            res = cl.step(cmd)
        assert res.q.shape == res.tau.shape == res.effort_max.shape == (NQ,)
        assert res.coupling_velocity.shape == (6,) and np.all(np.isfinite(res.q))
        if dist is None:  # tracks the joint ramp as the paper robot does (3 mm / 3 mrad transient)
            assert np.abs(res.tracking_error).max() < 5e-3
            np.testing.assert_allclose(res.q[6:], 0.0125, atol=4e-3)


@pytest.mark.parametrize("tracking", ["DT", "DCT"])
def test_compiled_and_python_paths_agree_on_seven_joints(robot, tracking):
    """Random commands large enough to saturate, a disturbance and a heavier plant: the compiled step of a
    7-joint arm equals the Python reference (the paper robot's tolerance, tests/test_fastpath.py)."""

    def pair(fast):
        nominal = robot.copy()
        plant = make_plant(nominal, ModelMismatch(base_mass=0.1, link_masses=0.05))
        return ClosedLoop(tracking, nominal=nominal, plant=plant, disturbance=RandomDisturbance(0.05), seed=4,
                          fast=fast)  # fmt: skip

    py, fast = pair(False), pair(True)
    assert fast.uses_fast_path and py._fast is None
    limits = RobotParams().velocity_limits_for(N)
    cmds = np.random.default_rng(1).uniform(-1, 1, (25, NQ)) * limits
    saturated = 0
    for c in cmds:
        a, b = py.step(c), fast.step(c)
        for f in ("q", "v", "q_d", "qdot_d", "fuel_used", "coupling_velocity"):
            np.testing.assert_allclose(getattr(b, f), getattr(a, f), rtol=0, atol=1e-9, err_msg=f)
        for f in ("tau", "effort", "effort_max", "coupling_wrench"):
            np.testing.assert_allclose(getattr(b, f), getattr(a, f), rtol=0, atol=1e-7, err_msg=f)
        assert a.saturated == b.saturated
        saturated += a.saturated
        assert b.base_mass_estimate == pytest.approx(a.base_mass_estimate, abs=1e-6)
    assert saturated > 0 and np.abs(py.q[6:]).max() > 0.05  # the arm moved and the limits were hit


def test_paper_layout_is_unchanged():
    layout = ObservationLayout()
    assert layout.size == 82 == obs_size(6, 6, 5)
    paper = [f for f in FIELDS if f[0] != "obstacles"]
    assert [f for f in layout.fields() if f[0] != "obstacles"] == paper


# ------------------------------------------------------------------------------------------ env
def test_env_passes_the_checkers(urdf):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make("CFSR/Reach-v0", urdf_path=str(urdf))
    u = env.unwrapped
    assert env.action_space.shape == (NQ,)
    assert env.observation_space.shape == (obs_size(N, 8, 7),) == (89,) == (u.layout.size,)
    check_env(u)
    sb3_check_env(u)
    obs, info = env.reset(seed=0)
    f = u.layout.decode(obs)
    assert f["q"].shape == f["qdot"].shape == f["last_action"].shape == (NQ,)
    assert f["clearance"].shape == (8,) and f["self_clearance"].shape == (7,)
    assert info["d"] == pytest.approx(np.hypot(0.158, 0.25), abs=1e-9)  # the paper robot's start
    assert u.scene.ee_body == "link7"
    # the fields hold the values they name (float32): the state, the EE from Pinocchio's FK of the 7-joint
    # model, the goal vector and its norm, eq. (3)'s manipulability, the scene's capped clearances
    a = np.full(NQ, 0.3, dtype=np.float32)
    obs, _, _, _, info = env.step(a)
    f = u.layout.decode(obs)
    q, plant = u.sim.q, u.plant
    ee = plant.ee_position(q)
    np.testing.assert_allclose(f["q"], q, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(f["ee_pos"], ee, atol=1e-6)
    np.testing.assert_allclose(f["goal_vec"], u.goal - ee, atol=1e-6)
    assert (
        f["distance"][0] == pytest.approx(np.linalg.norm(u.goal - ee), abs=1e-6) == pytest.approx(info["d"])
    )
    assert f["manipulability"][0] == pytest.approx(plant.manipulability(q), rel=1e-6)
    dist = u.scene.distances()
    assert f["clearance"].min() == pytest.approx(min(info["min_clearance"], 1.0), abs=1e-6)
    assert len(dist.body_names) == 8
    np.testing.assert_array_equal(f["last_action"], a)


@pytest.mark.parametrize("env_id", ["CFSR/RandomReachObstacle-v0", "CFSR/ReachClient-v0"])
def test_random_and_client_tasks(urdf, env_id):
    env = gym.make(env_id, urdf_path=str(urdf), tracking="DCT")
    env.action_space.seed(0)
    for seed in range(2):
        obs, _ = env.reset(seed=seed)
        assert env.observation_space.contains(obs)
        for _ in range(3):
            obs, _, term, _, info = env.step(env.action_space.sample())
            assert env.observation_space.contains(obs) and info["effort"].shape == (NQ,)
            if term:
                break
    if env_id.startswith("CFSR/Random"):
        assert np.any(env.unwrapped.sim.q[6:] != 0.0)  # the joint noise covers all 7 joints


def test_bad_input_names_the_expected_size(urdf):
    env = gym.make("CFSR/Reach-v0", urdf_path=str(urdf))
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(13,\)"):
        env.step(np.zeros(12))
    env.step(np.zeros((1, NQ)))  # a batch of one is accepted
    with pytest.raises(ValueError, match=r"joint_angles has 6 entries but the robot has 7 arm joints"):
        gym.make("CFSR/Reach-v0", urdf_path=str(urdf), scenario={"joint_angles": (0.1,) * 6})
    env = gym.make("CFSR/Reach-v0", urdf_path=str(urdf), scenario={"joint_angles": (0.05,) * N})
    np.testing.assert_allclose(env.unwrapped.sim.q[6:], 0.05)
    with pytest.raises(ValueError, match=r"ConstantDisturbance.value has 12 entries.*nq = 13"):
        gym.make("CFSR/Reach-v0", urdf_path=str(urdf), disturbance=ConstantDisturbance(np.zeros(12)))
    with pytest.raises(ValueError, match=r"link_masses has 5 values but the robot has 7 arm links"):
        gym.make("CFSR/Reach-v0", urdf_path=str(urdf), mismatch=ModelMismatch(link_masses=(0.1,) * 5))
    # scalars fit any arm
    dist, mismatch = {"type": "random", "bound": 0.1}, {"link_masses": 0.1}
    gym.make("CFSR/Reach-v0", urdf_path=str(urdf), disturbance=dist, mismatch=mismatch).reset(seed=0)


BAD_URDFS = {
    "continuous": (('"joint3" type="revolute"', '"joint3" type="continuous"'), r"revolute.*'joint3'"),
    "prismatic": (('"joint3" type="revolute"', '"joint3" type="prismatic"'), r"revolute.*'joint3'"),
    "root": (('name="base"', 'name="bus"', 'link="base"', 'link="bus"'), "named 'base'"),
    "no_ee": (
        ('<link name="ee"/>', '<link name="tip"/>', 'child link="ee"', 'child link="tip"'),
        "named 'ee'",
    ),
    "branch": (('"link3"/><child link="link4"', '"link2"/><child link="link4"'), r"serial.*'joint4'"),
}


@pytest.mark.parametrize("case", sorted(BAD_URDFS))
def test_bad_urdfs_are_clear_errors(urdf, tmp_path, case):
    swaps, message = BAD_URDFS[case]
    text = urdf.read_text()
    for old, new in zip(swaps[::2], swaps[1::2], strict=True):
        text = text.replace(old, new)
    bad = tmp_path / "bad.urdf"
    bad.write_text(text)
    for stl in urdf.parent.glob("*.stl"):
        (tmp_path / stl.name).write_bytes(stl.read_bytes())
    with pytest.raises(ValueError, match=message):
        RobotModel(urdf_path=bad)


def test_collision_pairs_name_the_right_bodies(robot, urdf):
    scene = CollisionScene.from_robot(robot)
    assert scene.ee_body == "link7"
    cases = {7: (0.6, [("base", "link2"), ("base", "link3")]), 10: (2.0, [("link4", "link6")])}
    for index, (angle, pairs) in cases.items():
        q = q_start()
        # 7: shoulder pitch folds link2 into the base; 10: wrist pitch folds link6 onto link4
        q[index] = angle
        scene.update(robot.body_placements(q))
        rep = scene.check()
        assert rep.is_collision and sorted(rep.pairs) == pairs
    # the env reports them too (here: a start in collision)
    with pytest.raises(ValueError, match=r"\('link4', 'link6'\)"):
        gym.make("CFSR/Reach-v0", urdf_path=str(urdf), scenario={"joint_angles": (0, 0, 0, 0, 2.0, 0, 0)})


# ------------------------------------------------------------------------------------------ agents
def test_greedy_agent_reaches_5mm(urdf):
    env = gym.make("CFSR/Reach-v0", urdf_path=str(urdf))
    log = ev.log_episode(env, GreedyReachAgent(env), seed=0, agent_name="greedy")
    print(f"greedy, 7 joints: d = {log.d[-1] * 1e3:.2f} mm after {log.n_steps} steps")
    assert log.is_success and log.terminated and not log.is_collision
    assert log.d[-1] < 0.005 and log.n_steps < 300


def test_planner_reaches_5mm(urdf):
    env = gym.make("CFSR/Reach-v0", urdf_path=str(urdf))
    obs, info = env.reset(seed=0)
    planner = NSGA2Planner(env, seed=0, pop_size=20, n_gen=5)
    state = None
    for t in range(600):
        a, state = planner.predict(obs, state=state, episode_start=(t == 0))
        assert a.shape == (NQ,)
        obs, _, terminated, truncated, info = env.step(a)
        if terminated or truncated:
            break
    print(f"planner, 7 joints: d = {info['d'] * 1e3:.2f} mm after {t + 1} steps")
    assert info["is_success"] and not info["is_collision"] and info["d"] < 0.005


def test_evaluate_cli_runs_on_the_urdf(urdf, tmp_path, capsys):
    out = tmp_path / "eval"
    args = ["--agents", "greedy", "planner", "--envs", "CFSR/Reach-v0", "--urdf", str(urdf)]
    args += ["--workers", "1", "--no-progress", "--max-steps", "30"]
    args += ["--planner-kwargs", "pop_size:12", "n_gen:2"]
    assert ev.main([*args, "-o", str(out)]) == 0
    rows = read_csv(out / "episodes.csv")
    assert {r["agent"] for r in rows} == {"greedy", "planner"}
    for r in rows:
        assert int(r["n_steps"]) == 30
        assert float(r["joint_disp_rad"]) > 0 and float(r["peak_joint_torque_nm"]) > 0
    log = json.loads(next((out / "episodes").glob("greedy*.json")).read_text())
    assert len(log["q"][0]) == len(log["effort"][0]) == NQ and log["env_kwargs"]["urdf_path"] == str(urdf)
    assert (out / "plots" / "episode__greedy__CFSR-Reach-v0__seed0.png").is_file()
    with pytest.raises(SystemExit):
        ev.main([*args, "--env-kwargs", f"urdf_path:{urdf}", "-o", str(out)])
    assert "not both" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------ other n
@pytest.mark.parametrize("n", [1, 3])
def test_short_arms(tmp_path, n):
    path = write_arm_urdf(tmp_path, links=ARM7[:n])
    env = gym.make("CFSR/Reach-v0", urdf_path=str(path))
    u = env.unwrapped
    assert env.action_space.shape == (6 + n,) and env.observation_space.shape == (obs_size(n, n + 1, n),)
    obs, _ = env.reset(seed=0)
    planner = NSGA2Planner(env, seed=0, pop_size=8, n_gen=2)
    a, _ = planner.predict(obs, episode_start=True)
    obs, _, _, _, info = env.step(a)
    assert a.shape == (6 + n,) and env.observation_space.contains(obs) and u.scene.ee_body == f"link{n}"
    GreedyReachAgent(env).predict(obs, episode_start=True)
    assert pin.neutral(u.plant.model).shape == (6 + n,)


def test_a_policy_of_the_paper_robot_is_refused_clearly(urdf):
    from training.agents import make_agent

    env = gym.make("CFSR/Reach-v0", urdf_path=str(urdf))
    with pytest.raises(ValueError, match=r"shape \(82,\), this env's are \(89,\)"):
        make_agent("bundled:ppo", env)
