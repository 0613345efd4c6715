"""Tests of ``cfsr-evaluate`` (training/evaluate.py), the agents and the bundled baseline."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import assert_png_drawn, read_csv
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

import cfsr_gym  # noqa: F401
from training import evaluate as ev
from training.agents import GreedyReachAgent, bundled_names, load_bundled
from training.episode_log import SUMMARY_COLUMNS

BUNDLED = "bundled:ppo"
AGENTS = [BUNDLED, "planner"]
TASK = ["--envs", "CFSR/RandomReach-v0", "CFSR/ReachObstacle-v0", "--seeds", "1000", "--max-steps", "30"]


def cfsr_evaluate(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "training.evaluate", "--no-progress", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def eval_run(tmp_path_factory) -> Path:
    """Bundled PPO policy and the NSGA-II planner, 2 tasks x 30 steps, in a pool of 2 workers."""
    out = tmp_path_factory.mktemp("eval")
    res = cfsr_evaluate("--agents", *AGENTS, *TASK, "--workers", "2", "-o", str(out))
    assert res.returncode == 0, res.stderr[-3000:]
    return out


def load_logs(out: Path) -> dict[tuple, ev.EpisodeLog]:
    logs = [ev.EpisodeLog.from_dict(json.loads(p.read_text())) for p in (out / "episodes").glob("*.json")]
    return {(log.agent, log.env_id, log.seed): log for log in logs}


def test_outputs_exist_and_match_the_logs(eval_run):
    logs = load_logs(eval_run)
    assert set(logs) == {
        (a, e, 1000) for a in AGENTS for e in ("CFSR/RandomReach-v0", "CFSR/ReachObstacle-v0")
    }
    rows = read_csv(eval_run / "episodes.csv")
    assert len(rows) == 4
    for row in rows:
        log = logs[(row["agent"], row["env_id"], int(row["seed"]))]
        assert log.n_steps == 30 and log.truncated and len(log.d) == 31 and len(log.action) == 30
        ee = np.asarray(log.ee)
        # recomputed from the JSON time series
        assert float(row["ee_path_m"]) == pytest.approx(
            np.linalg.norm(np.diff(ee, axis=0), axis=1).sum(), rel=1e-12
        )
        assert float(row["final_d_m"]) == pytest.approx(
            np.linalg.norm(np.asarray(log.goal) - ee[-1]), abs=1e-9
        )
        assert float(row["fuel_kg"]) == log.fuel_used[-1] > 0
        q = np.asarray(log.q)
        assert float(row["joint_disp_rad"]) == pytest.approx(
            np.abs(np.diff(q[:, 6:], axis=0)).sum(), rel=1e-12
        )
        assert float(row["peak_force_n"]) == pytest.approx(np.max(np.asarray(log.effort_max)[:, :3]))
        assert float(row["compute_ms_mean"]) == pytest.approx(1e3 * np.mean(log.compute_s))
        assert float(row["rtf"]) == pytest.approx(3.0 / log.wall_s)
        assert int(row["success_5cm"]) == int(float(row["final_d_m"]) < 0.05)
    # the agents saw identical tasks: same goal and start state per (env, seed)
    for env_id in ("CFSR/RandomReach-v0", "CFSR/ReachObstacle-v0"):
        a, b = (logs[(agent, env_id, 1000)] for agent in AGENTS)
        assert a.goal == b.goal and a.q[0] == b.q[0] and a.d[0] == b.d[0]
        assert a.action != b.action
    # the random task of seed 1000 is not the paper scenario
    assert (
        logs[(BUNDLED, "CFSR/RandomReach-v0", 1000)].goal
        != logs[(BUNDLED, "CFSR/ReachObstacle-v0", 1000)].goal
    )

    # summary.md holds the same numbers as the logs
    table = (eval_run / "summary.md").read_text().splitlines()
    header = [c.strip() for c in table[2].strip("|").split("|")]
    assert header == [h for h, _ in SUMMARY_COLUMNS]
    body = [[c.strip() for c in line.strip("|").split("|")] for line in table[4:] if line.startswith("|")]
    assert len(body) == 4
    for cells in body:
        cell = dict(zip(header, cells))
        log = logs[(cell["agent"], cell["env"], 1000)]
        assert cell["n"] == "1" and cell["tracking"] == "DT"
        assert cell["final d (mm)"] == f"{1e3 * log.d[-1]:.1f}"
        assert cell["fuel (kg)"] == f"{log.fuel_used[-1]:.4f}"
        assert cell["min clear (m)"] == f"{min(log.min_clearance):.3f}"
        assert cell["ms/step p95"] == f"{np.percentile(1e3 * np.asarray(log.compute_s), 95):.2f}"
    for name in ("success_5mm.png", "fuel.png"):
        assert_png_drawn(eval_run / "plots" / name)
    pngs = sorted(p.name for p in (eval_run / "plots").glob("*.png"))
    assert sum(p.startswith("d_vs_time__") for p in pngs) == 2
    assert sum(p.startswith("ee_path__") for p in pngs) == 2
    assert sum(p.startswith("episode__") for p in pngs) == 2  # one per agent on the first task


def test_same_seeds_same_results_serial_vs_pool(eval_run):
    """Re-running in this process (no pool) reproduces the pool's episodes exactly."""
    logs = load_logs(eval_run)
    for agent in AGENTS:
        job = ev.Job(agent, "CFSR/RandomReach-v0", "DT", 1000, max_steps=30)
        again = ev.EpisodeLog.from_dict(ev.run_job(job))
        ref = logs[(agent, "CFSR/RandomReach-v0", 1000)]
        assert again.action == ref.action and again.d == ref.d and again.fuel_used == ref.fuel_used


def test_episode_metrics_known_numbers():
    """A hand-made 3-step log: every metric by hand."""
    log = ev.EpisodeLog(agent="x", env_id="E", tracking="DT", seed=0, dt=0.1, goal=[0.0, 0.0, 0.0])
    log.t = [0.0, 0.1, 0.2, 0.3]
    log.d = [0.5, 0.02, 0.004, 0.002]
    log.ee = [[3.0, 4.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]
    q = np.zeros((4, 12))
    q[1, 0], q[2, 0] = 0.3, 0.3  # base: +0.3 m, then back at the last step
    q[2, 3] = 0.4
    q[1, 6], q[2, 6], q[3, 7] = 0.1, -0.1, 0.05
    log.q = q.tolist()
    log.fuel_used = [0.0, 0.001, 0.002, 0.0025]
    log.min_clearance = [0.3, 0.2, 0.25, 0.1]
    em = np.zeros((3, 12))
    em[1, 2], em[0, 4], em[2, 9] = -1.0 + 8.0, 2.5, 0.7
    log.effort_max = em.tolist()
    log.compute_s = [0.001, 0.002, 0.003]
    log.n_steps, log.wall_s = 3, 0.15
    # an episode asking 5 mm ended on arrival: the 2.5 mm column has no rate to report
    assert math.isnan(ev.episode_metrics(log)["success_2.5mm"])
    assert math.isnan(ev.summarize([log])[0]["succ 2.5mm"])
    log.success_threshold = 0.001  # a paper task (nu = 1 mm)
    m = ev.episode_metrics(log)
    assert m["success_2.5mm"] == 1 and m["success_5mm"] == 1 and m["success_1cm"] == 1
    assert m["time_to_5mm_s"] == pytest.approx(0.2)
    assert m["ee_path_m"] == pytest.approx(5.0 + 1.0)
    assert m["joint_disp_rad"] == pytest.approx(0.1 + 0.2 + 0.1 + 0.05)
    assert m["base_disp_m"] == pytest.approx(0.3 + 0.3)
    assert m["base_rot_rad"] == pytest.approx(0.4 + 0.4)
    assert m["fuel_kg"] == 0.0025 and m["min_clearance_m"] == 0.1
    assert (m["peak_force_n"], m["peak_base_torque_nm"], m["peak_joint_torque_nm"]) == (7.0, 2.5, 0.7)
    assert m["compute_ms_mean"] == pytest.approx(2.0)
    assert m["rtf"] == pytest.approx(0.3 / 0.15)
    log.is_collision = True
    assert ev.episode_metrics(log)["success_5cm"] == 0
    log.is_collision, log.d = False, [0.5, 0.4, 0.3, 0.2]
    m = ev.episode_metrics(log)
    assert math.isnan(m["time_to_5mm_s"]) and m["success_5cm"] == 0
    s = ev.summarize([log, log])[0]
    assert s["n"] == 2 and s["final d (mm)"] == pytest.approx(200.0) and s["RTF"] == pytest.approx(2.0)


def test_safety_tracking_and_estimate_metrics_by_hand():
    """Safe success needs the episode's own threshold and the keep-out zone; RMS errors and m_hat by hand."""
    log = ev.EpisodeLog(agent="x", env_id="E", tracking="DT", seed=0, dt=0.1, success_threshold=0.005)
    log.t, log.d = [0.0, 0.1, 0.2], [0.3, 0.01, 0.004]
    log.ee = [[0.0, 0.0, 0.0]] * 3
    log.q = np.zeros((3, 12)).tolist()
    log.fuel_used, log.min_clearance = [0.0, 0.0, 0.0], [0.2, 0.2, 0.2]
    log.min_obstacle_clearance = [0.3, 0.15, 0.12]
    te = np.zeros((2, 12))
    te[0, 0:3] = [0.003, 0.004, 0.0]  # 5 mm
    te[1, 0] = 0.005  # 5 mm
    te[0, 6:] = np.radians(2.0)  # 2 degrees on every joint, then 0
    log.tracking_error = te.tolist()
    log.base_mass_estimate, log.base_mass = [200.0, 190.0, 195.0], [220.0, 219.9, 219.8]
    log.cost = [0.0, 1.0]
    log.n_steps, log.wall_s = 2, 0.1
    m = ev.episode_metrics(log)
    assert m["safe_success"] == 1 and m["keepout_breach"] == 0 and m["cost"] == 1.0
    assert m["rms_base_pos_mm"] == pytest.approx(5.0)
    assert m["rms_joint_deg"] == pytest.approx(np.sqrt(2.0))
    assert (m["m_hat_min_kg"], m["m_hat_final_kg"], m["base_mass_final_kg"]) == (190.0, 195.0, 219.8)
    log.min_obstacle_clearance[1] = 0.099  # one step inside d_critical = 0.1 m
    m = ev.episode_metrics(log)
    assert m["safe_success"] == 0 and m["keepout_breach"] == 1 and m["success_5mm"] == 1
    log.min_obstacle_clearance[1], log.success_threshold = 0.15, 0.001  # a paper task asks 1 mm
    assert ev.episode_metrics(log)["safe_success"] == 0
    s = ev.summarize([log])[0]
    assert s["robustness"] == "nominal" and s["min m̂ (kg)"] == 190.0 and s["breaches"] == 0


def test_robustness_jobs_and_bad_combination(tmp_path, capsys):
    args = ev.build_parser().parse_args(
        ["--agents", "greedy", "--envs", "CFSR/Reach-v0", "--robustness", "nominal", "payload"]
    )
    jobs = ev.build_jobs(args)
    assert [j.robustness for j in jobs] == ["nominal", "payload"]
    with pytest.raises(SystemExit):
        ev.main(["--robustness", "windy", "-o", str(tmp_path / "o")])
    assert "invalid choice: 'windy'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        ev.main(["--robustness", "payload", "--env-kwargs", "robustness:mismatch", "-o", str(tmp_path / "o")])
    assert "not both" in capsys.readouterr().err


def test_greedy_reaches_the_paper_goal():
    """The DLS reference agent reaches 5 mm (env success) on the paper scenario without collision."""
    env = gym.make("CFSR/Reach-v0")
    log = ev.log_episode(env, GreedyReachAgent(env), seed=0, agent_name="greedy")
    assert log.is_success and log.terminated and not log.is_collision
    assert log.d[-1] < 0.005 and log.ee_speed[-1] < 0.01
    assert 10.0 < log.t[-1] < 30.0  # ~0.3 m at <= 3 cm/s


def test_bundled_policy_loads_and_acts():
    assert {"ppo-RandomReach-v0", "ppo-RandomReachObstacle-v0"} <= set(bundled_names())
    agent = load_bundled("ppo-RandomReach-v0")
    env = gym.make("CFSR/RandomReach-v0")
    obs, _ = env.reset(seed=5)
    a1, _ = agent.predict(obs, deterministic=True)
    a2, _ = agent.predict(obs, deterministic=True)
    assert a1.shape == (12,) and np.array_equal(a1, a2) and np.all(np.abs(a1) <= 1)
    with pytest.raises(
        ValueError, match="available: distilled-RandomReachObstacle-v0, distilled-ReachBlocked-v0, "
    ):
        load_bundled("nope")


@pytest.mark.parametrize(
    "name, env_id",
    [
        ("ppo-RandomReach-v0", "CFSR/RandomReach-v0"),
        ("distilled-RandomReachObstacle-v0", "CFSR/RandomReachObstacle-v0"),
    ],
)
def test_sb3_agent_short_path_equals_sb3_predict(name, env_id):
    """The short deterministic path (an MLP and a linear policy) gives SB3's own predict's actions to the
    bit, unbatched along a flown trajectory and batched; stochastic actions still go through SB3."""
    env = gym.make(env_id)
    agent = load_bundled(name, env=env)
    agent = getattr(agent, "policy", agent)  # a guarded student: the SB3 policy inside
    assert agent._actor is not None
    obs, _ = env.reset(seed=3)
    for _ in range(30):
        a, _ = agent.predict(obs)
        b, _ = agent.model.predict(agent._normalize(obs), deterministic=True)
        assert a.dtype == b.dtype == np.float32 and a.shape == b.shape == (12,)
        assert np.array_equal(a, b)
        obs, *_ = env.step(a)
    batch = np.stack([env.observation_space.sample() for _ in range(4)]) * 3.0  # some beyond the bounds
    a, _ = agent.predict(batch)
    b, _ = agent.model.predict(agent._normalize(batch), deterministic=True)
    assert a.shape == (4, 12) and np.array_equal(a, b) and np.all(np.abs(a) <= 1)
    agent.model.set_random_seed(0)
    s1, _ = agent.predict(obs, deterministic=False)
    assert not np.array_equal(s1, agent.predict(obs)[0])  # sampled, not the mean
    env.close()


class _TanhFeatures(BaseFeaturesExtractor):
    """A feature extractor of its own (not Flatten), so the short path takes its general branch."""

    def __init__(self, space):
        super().__init__(space, features_dim=space.shape[0])

    def forward(self, x):
        return torch.tanh(x)


def test_sb3_agent_short_path_only_where_it_is_sb3s_own_computation():
    """Models whose action is computed another way fall back to SB3's predict (a recurrent policy, SAC); a
    PPO with its own (unshared) feature extractors takes the general short path, still equal to SB3."""
    from sb3_contrib import RecurrentPPO
    from stable_baselines3 import PPO, SAC

    from training.agents import SB3Agent

    env = gym.make("Pendulum-v1")
    obs, _ = env.reset(seed=0)
    kw = {"device": "cpu", "seed": 0}
    for model in (RecurrentPPO("MlpLstmPolicy", env, n_steps=8, **kw), SAC("MlpPolicy", env, **kw)):
        agent = SB3Agent(model)
        assert agent._actor is None
        a, _ = agent.predict(obs)
        assert a.shape == (1,)
    pk = {"share_features_extractor": False, "net_arch": [16], "features_extractor_class": _TanhFeatures}
    ppo = PPO("MlpPolicy", env, policy_kwargs=pk, **kw)
    agent = SB3Agent(ppo)
    assert agent._actor is not None and not isinstance(agent._actor, torch.nn.Module)  # the general branch
    for k in range(5):
        o = env.observation_space.sample() * (k + 1)
        assert np.array_equal(agent.predict(o)[0], ppo.predict(o, deterministic=True)[0])


def test_bundled_family_is_chosen_per_task():
    from training.agents import resolve_bundled

    assert resolve_bundled("ppo", "CFSR/RandomReachObstacle-v0") == "ppo-RandomReachObstacle-v0"
    assert resolve_bundled("ppo", "CFSR/ReachObstacle-v0") == "ppo-RandomReachObstacle-v0"
    assert resolve_bundled("ppo", "CFSR/Reach-v0") == "ppo-RandomReach-v0"
    assert resolve_bundled("ppo-RandomReach-v0", "CFSR/ReachObstacle-v0") == "ppo-RandomReach-v0"
    assert resolve_bundled("ppo_lag", "CFSR/RandomReachObstacle-v0") == "ppo_lag-RandomReachObstacle-v0"
    with pytest.raises(ValueError, match="no bundled 'ppo_lag' model for CFSR/RandomReach-v0"):
        resolve_bundled("ppo_lag", "CFSR/RandomReach-v0")


@pytest.mark.parametrize(
    ("spec", "prior_cls"),
    [("bundled:ppo_lag", "NavigationReachAgent"), ("bundled:ppo", "NavigationReachAgent")],
)
def test_residual_bundles_act_with_their_own_prior(spec, prior_cls):
    """The obstacle bundles were trained as residuals on the navigation prior: ``bundled:`` loads each with
    its prior (named in its config.yml), and its action is that prior's plus the scaled residual."""
    import training.greedy as greedy_mod
    from training.agents import make_agent
    from training.residual import ResidualAgent, residual_action

    env = gym.make("CFSR/RandomReachObstacle-v0")
    agent = make_agent(spec, env)
    assert isinstance(agent, ResidualAgent) and agent.scale == 0.5
    assert type(agent.prior).__name__ == prior_cls
    obs, _ = env.reset(seed=20_000)
    start = np.array([True])
    a, _ = agent.predict(obs, episode_start=start)
    r, _ = agent.policy.predict(obs, episode_start=start)
    g, _ = getattr(greedy_mod, prior_cls)(env).predict(obs, episode_start=start)
    np.testing.assert_allclose(a, residual_action(g, r, 0.5))
    assert not np.allclose(a, g)  # the learnt residual is not zero


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bundled_random_reach_policy_reaches_5cm(seed):
    """The shipped RL baseline reaches 5 cm without collision on three fixed random tasks (a regression
    check of the bundled policy, which ends within 5 mm on all 30 validation tasks and on the unseen ones
    of RESULTS.md; a retrained bundle that fails here is worse than this one)."""
    env = gym.make("CFSR/RandomReach-v0")
    log = ev.log_episode(env, load_bundled("ppo-RandomReach-v0"), seed=seed, agent_name="ppo")
    assert not log.is_collision and not log.diverged
    assert log.d[-1] < 0.05 < log.d[0]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["--agents", "plannr"],
            "unknown agent 'plannr'; valid: planner, greedy, navigation, bundled:distilled, bundled:ppo, "
            "bundled:ppo_lag, bundled:distilled-RandomReachObstacle-v0, bundled:distilled-ReachBlocked-v0",
        ),
        (
            ["--agents", "bundled:ppo-X"],
            "unknown bundled model 'ppo-X'; available: bundled:distilled, bundled:ppo, bundled:ppo_lag, "
            "bundled:distilled-RandomReachObstacle-v0, bundled:distilled-ReachBlocked-v0",
        ),
        (["--agents", "missing.zip"], "no such model file"),
        (["--envs", "CFSR/Reach-v9"], "unknown env id 'CFSR/Reach-v9'; valid: CFSR/RandomReach-v0, "),
        (["--seeds", "-1"], "seeds must be >= 0"),
        (["--seeds", "abc"], "argument --seeds: invalid int value: 'abc'"),
        (["--tracking", "XT"], "invalid choice: 'XT'"),
        (["--seeds", "1", "--n-episodes", "2"], "give --seeds or --n-episodes, not both"),
    ],
)
def test_bad_input_is_a_clear_error(args, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        ev.main([*args, "-o", str(tmp_path / "out")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and err.startswith("usage: cfsr-evaluate")
    assert not (tmp_path / "out").exists()


def test_bad_input_subprocess(tmp_path):
    res = cfsr_evaluate("--agents", "nope", "-o", str(tmp_path / "o"), timeout=60)
    assert res.returncode == 2 and "unknown agent 'nope'" in res.stderr and "Traceback" not in res.stderr


def test_saved_model_with_vecnormalize_is_normalised_like_training(tmp_path):
    """``path/to/model.zip`` agents apply the run's VecNormalize statistics exactly as VecNormalize does."""
    from stable_baselines3 import SAC
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    from training.agents import load_model

    venv = VecNormalize(make_vec_env("CFSR/RandomReach-v0", 1, seed=0), norm_reward=False)
    venv.reset()
    for _ in range(20):
        venv.step(np.random.default_rng(0).uniform(-1, 1, (1, 12)).astype(np.float32))
    model = SAC("MlpPolicy", venv, learning_starts=10, policy_kwargs={"net_arch": [8]}, device="cpu")
    model.save(tmp_path / "model.zip")
    venv.save(str(tmp_path / "vecnormalize.pkl"))
    (tmp_path / "config.yml").write_text("algo: sac\n")
    agent = load_model(tmp_path / "model.zip")
    obs = venv.get_original_obs()[0]
    assert np.allclose(agent._normalize(obs), venv.normalize_obs(obs), atol=1e-6)
    assert not np.allclose(agent._normalize(obs), obs)
    a, _ = agent.predict(obs)
    b, _ = model.predict(venv.normalize_obs(obs), deterministic=True)
    assert np.allclose(a, b, atol=1e-6)


def test_obstacle_clearance_is_its_own_column():
    """min obst clear = the smallest body-to-obstacle surface distance over the episode (the target, which
    the arm must approach, excluded); — on tasks without obstacles."""
    env = gym.make("CFSR/RandomReachObstacle-v0")
    log = ev.log_episode(env, GreedyReachAgent(env), seed=1014, max_steps=40)
    u = env.unwrapped
    assert log.min_obstacle_clearance[-1] == pytest.approx(float(u.clearance_obstacles.min()))
    row = ev.episode_metrics(log)
    assert row["min_obstacle_clearance_m"] == pytest.approx(min(log.min_obstacle_clearance))
    assert row["min_obstacle_clearance_m"] >= row["min_clearance_m"]  # min_clearance counts the target too
    free_env = gym.make("CFSR/Reach-v0")
    free = ev.log_episode(free_env, GreedyReachAgent(free_env), seed=0, max_steps=3)
    summary = ev.summarize([log, free])
    assert {r["env"]: r["min obst clear (m)"] for r in summary}["CFSR/RandomReachObstacle-v0"] > 0
    assert "| — |" in ev.summary_markdown([r for r in summary if r["env"] == "CFSR/Reach-v0"])


def test_a_diverged_episode_is_logged_not_a_crash(monkeypatch):
    """The step where the closed loop diverges has no step result in info: the log gets NaN there and the
    episode counts as diverged (seen: SAC's learning-curve evaluation crashed on a KeyError)."""
    env = gym.make("CFSR/Reach-v0")
    env.reset(seed=0)
    sim = env.unwrapped.sim
    calls = {"n": 0}
    real_step = sim.step

    def step(cmd, *a, **k):
        calls["n"] += 1
        if calls["n"] == 3:
            raise FloatingPointError("closed loop diverged (test)")
        return real_step(cmd, *a, **k)

    monkeypatch.setattr(sim, "step", step)
    log = ev.log_episode(env, GreedyReachAgent(env), seed=0, max_steps=10)
    assert log.diverged and log.n_steps == 3
    assert np.isnan(log.effort[-1]).all() and np.isfinite(log.effort[0]).all()
    row = ev.episode_metrics(log)
    assert row["diverged"] == 1 and row["success_5cm"] == 0 and math.isfinite(row["peak_force_n"])


def test_obstacle_summary_keeps_box_rotation_and_bounding_spheres(tmp_path):
    """The log holds what the EE-path plot draws: a box's rotation and every obstacle's bounding sphere."""
    import trimesh

    from cfsr_gym.collision import BoxObstacle, MeshObstacle, SphereObstacle
    from training.plots import plot_ee_paths

    yaw = np.radians(30)
    rot = [[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]]
    box = BoxObstacle(center=(0.8, 0.0, 0.6), extents=(0.1, 0.2, 0.1), rotation=rot, name="b")
    cone = MeshObstacle(mesh=trimesh.creation.cone(0.05, 0.2), name="c")
    from training.episode_log import _obstacle_summary

    out = _obstacle_summary([SphereObstacle((0.7, 0.1, 0.6), 0.03, "s"), box, cone])
    assert out[0]["radius"] == 0.03 and out[0]["bounding_radius"] == 0.03
    np.testing.assert_allclose(out[1]["rotation"], rot)
    assert out[1]["bounding_radius"] == pytest.approx(0.5 * np.sqrt(0.01 + 0.04 + 0.01))
    assert "center" not in out[2] and out[2]["bounding_radius"] > 0.1
    log = ev.EpisodeLog(agent="a", env_id="E", tracking="DT", seed=0, goal=[0.5, 0.0, 0.5], obstacles=out)
    log.ee = [[1.0, 0.0, 0.6], [0.5, 0.0, 0.5]]
    plot_ee_paths([log], tmp_path / "p.png", "t")
    assert (tmp_path / "p.png").stat().st_size > 1000
