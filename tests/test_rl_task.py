"""The task signals a policy learns from: self-clearance, end-effector clearance, the approach vector, and
the reward inequality that makes a collision never an escape (cfsr_gym.envs.task docstring)."""

from __future__ import annotations

import math
from pathlib import Path

import fcl
import gymnasium as gym
import numpy as np
import pytest
import yaml

import cfsr_gym  # noqa: F401
from cfsr_gym.collision import CollisionScene
from cfsr_gym.dynamics import RobotModel
from cfsr_gym.envs import task
from cfsr_gym.params import RobotParams

ROOT = Path(__file__).resolve().parents[1]
Q0 = np.array([1.4, 0, 0.5, 0, 0, 0, 0, 0, 0, 0, 0, 0], dtype=float)


def _bvh(mesh, T):
    m = mesh.copy().apply_transform(T)
    geom = fcl.BVHModel()
    geom.beginModel(len(m.vertices), len(m.faces))
    geom.addSubModel(m.vertices, m.faces)
    geom.endModel()
    return fcl.CollisionObject(geom, fcl.Transform())


def test_self_distances_match_a_mesh_computation():
    """Second algorithm: triangle-mesh BVH distances between the tessellated bodies (circumscribed
    cylinders, so the mesh distance is a lower bound within the two bodies' sag)."""
    robot = RobotModel()
    scene = CollisionScene.from_robot(robot, margin=np.inf)
    n = scene.cylinder_sections
    sag = RobotParams().link_radius * (1 / math.cos(math.pi / n) - 1)
    rng = np.random.default_rng(7)
    names = scene.body_names
    excluded = scene.excluded_pairs
    checked = 0
    while checked < 15:
        q = Q0.copy()
        q[6:] = rng.uniform(-2.0, 2.0, 6)
        placements = robot.body_placements(q)
        scene.update(placements)
        got = scene.self_distances()
        pairs = [p for p in scene.check().pairs if p[1] in names]
        if pairs:  # a nested body: surface meshes cannot see it, the primitives report 0
            for a, b in pairs:
                assert got[names.index(a)] == 0.0 and got[names.index(b)] == 0.0
            continue
        want = np.full(len(names), np.inf)
        for i, a in enumerate(names):
            for j, b in enumerate(names):
                if i >= j or frozenset((a, b)) in excluded:
                    continue
                d = fcl.distance(
                    _bvh(scene.body_meshes[i], placements[a]),
                    _bvh(scene.body_meshes[j], placements[b]),
                    fcl.DistanceRequest(),
                    fcl.DistanceResult(),
                )
                d = max(d, 0.0)
                want[i], want[j] = min(want[i], d), min(want[j], d)
        assert np.all(got >= want - 1e-9)
        assert np.all(got <= want + 2 * sag + 1e-9)
        checked += 1
    assert checked == 15 and 0 < sag < 1e-3


def test_self_clearance_is_zero_exactly_when_the_arm_hits_the_base():
    robot = RobotModel()
    scene = CollisionScene.from_robot(robot)
    link2 = scene.body_names.index("link2")
    last = np.inf
    for pitch, hit in ((0.0, False), (0.3, False), (0.5, False), (0.6, True), (1.5, True)):
        q = Q0.copy()
        q[7] = pitch  # shoulder pitch folds link2 towards the base
        scene.update(robot.body_placements(q))
        report = scene.check()
        d = scene.self_distances()
        assert (("base", "link2") in report.pairs) == hit
        assert (d[link2] == 0.0) == hit
        if not hit:
            assert 0.0 < d[link2] < last  # closes in as the shoulder folds towards the base
            last = d[link2]
    assert last < 0.01


def test_observation_carries_the_new_signals():
    env = gym.make("CFSR/RandomReach-v0")
    obs, info = env.reset(seed=3)
    u = env.unwrapped
    f = u.layout.decode(obs)
    assert obs.shape == (82,) and env.observation_space.contains(obs)
    np.testing.assert_allclose(f["self_clearance"], np.minimum(u.scene.self_distances()[1:], 2.0), atol=1e-6)
    e_p = np.array(u.scenario.approach_direction)
    np.testing.assert_allclose(f["approach_vec"], task.approach_vector(u.goal - u.ee, e_p), atol=1e-6)
    v = f["approach_vec"]
    n = np.linalg.norm(v)
    np.testing.assert_allclose(f["approach_dir"], v / (n + task.APPROACH_DIR_SOFTENING), atol=1e-6)
    assert 0.0 < f["ee_clearance"][0] < 0.5
    np.testing.assert_allclose(info["self_clearance"][1:], np.minimum(info["self_clearance"][1:], 2.0))


def test_approach_direction_scale_free():
    # 1 cm off reads as 2/3 of a unit vector, 1 m off as a unit vector, the aim point itself as 0
    for v, norm in (([0.01, 0.0, 0.0], 2 / 3), ([0.0, -1.0, 0.0], 1 / 1.005), ([0.0, 0.0, 0.0], 0.0)):
        out = task.approach_direction(np.array(v))
        assert np.linalg.norm(out) == pytest.approx(norm)
    batch = np.random.default_rng(0).normal(size=(5, 3))
    np.testing.assert_allclose(task.approach_direction(batch), [task.approach_direction(b) for b in batch])


def test_approach_vector_geometry():
    e_p = np.array([-1.0, 0.0, 0.0])
    # Lined up with the approach axis: the aim point is the grasp point itself.
    np.testing.assert_allclose(task.approach_vector(np.array([-0.2, 0.0, 0.0]), e_p), [-0.2, 0, 0])
    # 0.1 m off the axis: the aim point stands min(0.08, 3 * 0.1) = 0.08 m in front of the face (+x).
    np.testing.assert_allclose(task.approach_vector(np.array([-0.2, 0.0, -0.1]), e_p), [-0.12, 0, -0.1])
    # Vectorised over a batch, equal to the one-by-one values.
    batch = np.random.default_rng(0).normal(size=(5, 3)) * 0.2
    one = np.array([task.approach_vector(b, e_p) for b in batch])
    np.testing.assert_allclose(task.approach_vector(batch, e_p), one)
    assert np.all(task.approach_distance(batch * 100, e_p, 0.5) == 0.5)


def test_max_safe_discount_is_the_inequality():
    w, robot = task.RewardWeights(), RobotParams()
    g = task.max_safe_discount(w, robot)
    r_lo = task.alive_reward_floor(w, robot, 0.1)
    assert g == pytest.approx(0.990577, abs=1e-5)
    # At γ_max the two sides are equal; above it the collision would pay.
    assert w.collision == pytest.approx(w.progress * w.d_cap + r_lo / (1 - g))
    weak = task.RewardWeights(collision=50.0)
    assert task.max_safe_discount(weak, robot) < 0.98
    assert task.max_safe_discount(task.RewardWeights(collision=1.0), robot) == 0.0


def _shipped_gammas() -> dict[str, float]:
    out = {}
    for path in sorted((ROOT / "training" / "hyperparams").glob("*.yml")):
        table = yaml.safe_load(path.read_text())  # as zoo reads it
        for env_id, block in table.items():
            out[f"{path.name}:{env_id}"] = float(block.get("gamma", 0.99))
    return out


def test_every_shipped_discount_keeps_collisions_unprofitable():
    g_max = task.max_safe_discount(task.RewardWeights(), RobotParams())
    gammas = _shipped_gammas()
    assert gammas, "no hyperparameter files found"
    bad = {k: g for k, g in gammas.items() if g > g_max}
    assert not bad, f"gamma above {g_max:.4f} makes a collision worth more than staying alive: {bad}"


def test_inequality_holds_for_the_reward_ppo_trains_on():
    """Every shipped file that normalises rewards lets VecNormalize scale them but not clip them: through
    its VecNormalize, a run of worst alive steps then the worst collision step keeps the raw ratio, so the
    inequality (a property of ratios) holds for the normalised reward too."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    w, robot = task.RewardWeights(), RobotParams()
    r_lo = task.alive_reward_floor(w, robot, 0.1)
    hit = w.progress * w.d_cap - w.collision
    checked = 0
    for path in sorted((ROOT / "training" / "hyperparams").glob("*.yml")):
        for env_id, block in yaml.safe_load(path.read_text()).items():
            norm = block.get("normalize", False)
            kwargs = eval(norm) if isinstance(norm, str) else (dict(norm) if isinstance(norm, dict) else {})
            if not kwargs.get("norm_reward", bool(norm) and not isinstance(norm, str)):
                continue
            gamma = float(block.get("gamma", 0.99))
            vn = VecNormalize(DummyVecEnv([lambda: gym.make("CFSR/RandomReach-v0")]), gamma=gamma, **kwargs)
            # A typical stream (small alive rewards: a small return std, where clipping bites), then the
            # collision step, normalised as VecNormalize.step_wait does (update, then divide).
            for k in range(300):
                raw = np.array([hit if k == 299 else -0.5])
                vn.returns = vn.returns * gamma + raw
                vn.ret_rms.update(vn.returns)
            n_hit = float(vn.normalize_reward(np.array([hit]))[0])
            n_alive = float(vn.normalize_reward(np.array([-r_lo]))[0])  # the worst alive step, same scale
            vn.close()
            assert n_hit == pytest.approx(hit / -r_lo * n_alive, rel=1e-6), f"{path.name}:{env_id} clips"
            assert n_hit < n_alive / (1 - gamma), f"{path.name}:{env_id}: the normalised collision pays"
            checked += 1
    assert checked >= 6


def test_inequality_holds_on_the_real_env():
    """Premises measured on the env: every alive step earns >= -R_lo, and the collision step earns
    <= w_progress d_cap - w_collision, which is below the alive floor -R_lo / (1 - γ) for the shipped γ."""
    w, robot = task.RewardWeights(), RobotParams()
    r_lo = task.alive_reward_floor(w, robot, 0.1)
    gamma = max(_shipped_gammas().values())
    env = gym.make("CFSR/RandomReach-v0")
    rng = np.random.default_rng(0)
    alive = []
    for seed in range(2):
        env.reset(seed=seed)
        for _ in range(60):
            obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 12))
            terms = {k: v for k, v in info.items() if k.startswith("reward_")}
            assert set(terms) == {f"reward_{k}" for k in task.RewardWeights().terms}
            assert len(terms) == 11
            assert r == pytest.approx(sum(terms.values()))
            if term:
                break
            alive.append(r - info["reward_progress"])
            assert 0.0 <= -info["reward_proximity"] <= w.proximity and -info["reward_joints"] <= w.joints
    assert min(alive) >= -r_lo
    # Fold the shoulder into the base at full speed: the episode ends in a self-collision.
    env.reset(seed=0)
    a = np.zeros(12)
    a[7] = 1.0
    for _ in range(200):
        obs, r, term, trunc, info = env.step(a)
        if term:
            break
    assert info["is_collision"] and ("base", "link2") in info["colliding_pairs"]
    assert r <= w.progress * w.d_cap - w.collision
    assert r < -r_lo / (1 - gamma)


def test_proximity_term_warns_before_contact():
    sc = np.array([np.inf, 0.06, 0.05, 0.025, 0.08, 0.2])
    assert task.self_proximity(sc, 0.05) == pytest.approx(0.5)  # link3 at half margin
    assert task.self_proximity(np.full(6, 0.1), 0.05) == 0.0
    assert task.keepout_proximity(np.full(6, np.inf), 0.1) == 0.0
    assert task.keepout_proximity(np.array([0.5, 0.5, 0.02, 0.5, 0.5, 0.5]), 0.1) == pytest.approx(0.8)
    # The smallest clearance's term is the element-by-element maximum, bit for bit; other scales (an array
    # of margins, a negative one) are taken element by element; NaN stays NaN, no clearance gives 0.
    rng = np.random.default_rng(0)
    for c in [rng.uniform(0, 0.2, 7) for _ in range(50)] + [np.array([np.inf, 0.01]), np.zeros(0)]:
        for scale in (0.05, 0.1, 3):
            want = float(np.maximum(0.0, 1.0 - c / scale).max(initial=0.0))
            assert task.self_proximity(c, scale) == want
    c = np.array([0.01, 0.2])
    assert task.self_proximity(c, -0.05) == 5.0
    assert task.self_proximity(c, np.array([0.02, 0.4])) == 0.5
    assert np.isnan(task.keepout_proximity(np.array([0.3, np.nan]), 0.1))
    # Separate terms: a robot close to itself *and* inside a keep-out zone pays both (one max hid one).
    w = task.RewardWeights()
    terms = task.reward_terms(w, 0.3, 0.3, 0.0, False, 0, False, proximity=0.9, keepout=0.2)
    assert terms["proximity"] == pytest.approx(-0.45) and terms["keepout"] == pytest.approx(-0.1)
    # On the env: folding the shoulder raises the proximity penalty before the contact ends the episode.
    env = gym.make("CFSR/Reach-v0")
    env.reset(seed=0)
    a = np.zeros(12)
    a[7] = 1.0
    seen = []
    for _ in range(200):
        _, _, term, _, info = env.step(a)
        seen.append(-info["reward_proximity"])
        if term:
            break
    assert info["is_collision"] and seen[0] == 0.0 and max(seen[:-1]) > 0.3


def test_precision_term_when_enabled():
    w = task.RewardWeights(precision=1.0)
    e_p = np.array([-1.0, 0.0, 0.0])
    goal = task.goal_terms(w, np.array([[-0.02, 0.0, 0.0], [-0.5, 0.0, 0.0]]), e_p, 0.005)
    np.testing.assert_allclose(goal["precision"], [-(1 - math.exp(-1.0)), -(1 - math.exp(-25.0))])
    assert task.max_safe_discount(w, RobotParams()) < task.max_safe_discount(
        task.RewardWeights(precision=0.0), RobotParams()
    )
    env = gym.make("CFSR/Reach-v0", reward_weights={"precision": 1.0})
    env.reset(seed=0)
    _, r, _, _, info = env.step(np.zeros(12))
    assert info["reward_precision"] == pytest.approx(-(1 - math.exp(-info["d_approach"] / 0.02)))


def test_precision_on_the_goal_distance():
    """precision_target="goal" pulls to r_ef itself (d), "approach" to the aim point (d_a)."""
    env = gym.make("CFSR/Reach-v0", reward_weights={"precision": 1.0, "precision_target": "goal"})
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(12))
    assert info["reward_precision"] == pytest.approx(-(1 - math.exp(-info["d"] / 0.02)))
    e_p = np.array([-1.0, 0.0, 0.0])
    r_d = np.array([[-0.03, 0.0, -0.01]])  # 1 cm off axis: the aim point stands 3 cm out, d_a ~ 1 cm
    goal = task.goal_terms(task.RewardWeights(precision=1.0, precision_target="goal"), r_d, e_p, 0.005)
    aim = task.goal_terms(task.RewardWeights(precision=1.0), r_d, e_p, 0.005)
    assert goal["precision"][0] == pytest.approx(-(1 - math.exp(-np.linalg.norm(r_d) / 0.02)))
    assert aim["precision"][0] > goal["precision"][0]
    with pytest.raises(ValueError, match="precision_target must be 'approach' or 'goal'"):
        task.RewardWeights(precision_target="face")


def test_action_rate_term():
    """-w mean((a - a_prev)^2) over the 12 normalised commands, a_prev = 0 after reset; it lowers γ_max by
    its bound 4 w in R_lo."""
    env = gym.make("CFSR/Reach-v0", reward_weights={"action_rate": 0.5})
    env.reset(seed=0)
    a1 = np.full(12, 0.5, dtype=np.float32)
    a2 = np.linspace(-1, 1, 12).astype(np.float32)
    _, r1, _, _, i1 = env.step(a1)
    _, r2, _, _, i2 = env.step(a2)
    assert i1["reward_action_rate"] == pytest.approx(-0.5 * 0.25)
    assert i2["reward_action_rate"] == pytest.approx(-0.5 * float(np.mean((a2 - a1) ** 2)))
    assert r2 == pytest.approx(sum(v for k, v in i2.items() if k.startswith("reward_")))
    robot = RobotParams()
    w0, w1 = task.RewardWeights(), task.RewardWeights(action_rate=0.5)
    lo0, lo1 = (task.alive_reward_floor(w, robot, 0.1) for w in (w0, w1))
    assert lo1 - lo0 == pytest.approx(2.0)
    env0 = gym.make("CFSR/Reach-v0")
    env0.reset(seed=0)
    assert env0.step(a1)[4]["reward_action_rate"] == 0.0
