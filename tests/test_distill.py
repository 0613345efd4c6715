"""Tests of the planner distillation (training/distill.py): the DAgger labelling rule, cloning, the CLI."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import cfsr_gym  # noqa: F401
from cfsr_gym.episode import FunctionPolicy, Recorder, run_episode
from planners.nsga2 import NSGA2Planner
from training import distill as ds
from training.agents import load_model

ENV = "CFSR/RandomReachObstacle-v0"
SEED = 5101
STEPS = 12


class _Actions(Recorder):
    def __init__(self) -> None:
        self.actions: list[np.ndarray] = []
        self.obs: list[np.ndarray] = []

    def on_reset(self, env, obs, info) -> None:
        self.obs.append(np.asarray(obs, np.float32))

    def on_step(self, env, step) -> None:
        self.actions.append(np.asarray(step.action, np.float32))
        self.obs.append(np.asarray(step.obs, np.float32))


@pytest.fixture(scope="module")
def planner_run():
    """The planner's own first steps on one obstacle task: the actions it sent and the observations."""
    env = gym.make(ENV)
    rec = _Actions()
    run_episode(env, NSGA2Planner(env, seed=SEED), SEED, max_steps=STEPS, recorders=[rec])
    env.close()
    return np.array(rec.actions), np.array(rec.obs)


def _replay(actions: np.ndarray) -> FunctionPolicy:
    it = iter(actions)
    return FunctionPolicy(lambda obs: next(it))


def test_labels_on_the_planners_own_trajectory_are_its_actions(planner_run):
    """The labelling rule: a pilot that flies the planner's recorded actions (learner, β = 0) gets, from a
    fresh planner running alongside, labels equal to those actions, bit for bit."""
    actions, obs = planner_run
    env = gym.make(ENV)
    pilot = ds.DAggerPilot(NSGA2Planner(env, seed=SEED), _replay(actions), beta=0.0)
    run_episode(env, pilot, SEED, max_steps=STEPS)
    env.close()
    assert not any(pilot.from_expert)
    np.testing.assert_array_equal(np.array(pilot.obs), obs[:-1])
    np.testing.assert_array_equal(np.array(pilot.labels), actions)


def test_the_expert_follows_the_command_flown(planner_run):
    """When the learner sends something else, the planner's previous command is what the env received, so
    its next label lies in the rate box around *that* command, not around its own."""
    actions, _ = planner_run
    env = gym.make(ENV)
    expert = NSGA2Planner(env, seed=SEED)
    flown = np.full_like(actions, 0.5)
    pilot = ds.DAggerPilot(expert, _replay(flown), beta=0.0)
    run_episode(env, pilot, SEED, max_steps=3)
    env.close()
    np.testing.assert_allclose(expert._state.qdot_cmd, 0.5 * expert.vmax)
    labels = np.array(pilot.labels)
    np.testing.assert_array_equal(labels[0], actions[0])  # same first state, same label
    # Far from the goal the search box is the rate box ±eps1 round the previous command: round the command
    # flown (0.5 of the limits), far from the planner's own second action (a slow start).
    assert np.all(np.abs((labels[1] - 0.5) * expert.vmax) <= expert.scenario.eps1 * (1 + 1e-5))
    assert np.all(np.abs(actions[1]) < 0.1)
    with pytest.raises(ValueError, match="12 finite numbers"):
        expert.follow(np.full(12, np.nan))


def test_beta_schedule_and_mixing():
    assert ds.beta_schedule(0, 0.3) == 1.0
    assert ds.beta_schedule(2, 0.5) == 0.25
    assert ds.beta_schedule(1, 0.0) == 0.0
    with pytest.raises(ValueError, match="beta"):
        ds.DAggerPilot(None, None, beta=1.5)


def test_cloning_fits_and_loads_as_an_sb3_bundle(tmp_path):
    """Cloning a known smooth map: the saved model.zip + vecnormalize.pkl load through the evaluation's
    loader and predict the labels on held-out observations."""
    env = gym.make(ENV)
    rng = np.random.default_rng(0)
    d, na = env.observation_space.shape[0], env.action_space.shape[0]
    scale = rng.uniform(0.01, 5.0, d)  # observation dims of very different scales, as in the env
    offset = rng.normal(0.0, 3.0, d)
    obs = (rng.normal(size=(3000, d)) * scale + offset).astype(np.float32)
    w = rng.normal(size=(d, na)) / np.sqrt(d)
    labels = np.tanh(((obs - offset) / scale) @ w).astype(np.float32)
    mean, var = ds.obs_statistics(obs[:2500])
    model = ds.make_student(env, seed=0)
    loss = ds.fit_bc(model, ds.normalize(obs[:2500], mean, var), labels[:2500], epochs=25, seed=0)
    assert loss < 0.03  # labels: variance ~0.4
    path = ds.save_student(model, env, mean, var, tmp_path / "m", {"labels": 2500})
    agent = load_model(path)
    pred = np.array([agent.predict(o, deterministic=True)[0] for o in obs[2500:]])
    rmse = np.sqrt(np.mean((pred - labels[2500:]) ** 2))
    assert rmse < 0.2, rmse  # untrained: ~0.6
    env.close()


def test_linear_student_is_the_ridge_solution_and_loads_as_an_sb3_bundle(tmp_path):
    """The closed-form linear student equals ridge regression solved independently (least squares on the
    system stacked with sqrt(ridge N) I rows, bias unpenalised), recovers an affine map exactly without a
    penalty, and its saved model.zip + vecnormalize.pkl predict the same through the evaluation's loader."""
    env = gym.make(ENV)
    rng = np.random.default_rng(1)
    d, na = env.observation_space.shape[0], env.action_space.shape[0]
    obs = (rng.normal(size=(2000, d)) * rng.uniform(0.01, 5.0, d)).astype(np.float32)
    mean, var = ds.obs_statistics(obs)
    x = ds.normalize(obs, mean, var).astype(np.float64)
    w_true, b_true = rng.normal(size=(d, na)) * 0.05, rng.normal(size=na) * 0.1
    y = x @ w_true + b_true + rng.normal(size=(2000, na)) * 0.01
    model = ds.make_student(env, seed=0, student="linear")
    assert model.policy.action_net.in_features == d  # no hidden layer
    ridge = 0.05
    mse = ds.fit_linear(model, x, y, ridge)
    # independent: centred least squares on [X; sqrt(ridge N) I] w = [Y; 0]
    xc, yc = x - x.mean(0), y - y.mean(0)
    aug_x = np.vstack([xc, np.sqrt(ridge * len(x)) * np.eye(d)])
    aug_y = np.vstack([yc, np.zeros((d, na))])
    w_ref = np.linalg.lstsq(aug_x, aug_y, rcond=None)[0]
    w = model.policy.action_net.weight.detach().numpy().T
    np.testing.assert_allclose(w, w_ref, rtol=0, atol=2e-6)
    assert mse == pytest.approx(np.mean((xc @ w_ref - yc) ** 2), rel=1e-6)
    ds.fit_linear(model, x, y, 1e-9)  # (almost) no penalty: the affine map itself, within the noise
    np.testing.assert_allclose(model.policy.action_net.weight.detach().numpy().T, w_true, atol=2e-3)
    np.testing.assert_allclose(model.policy.action_net.bias.detach().numpy(), b_true, atol=2e-3)
    path = ds.save_student(model, env, mean, var, tmp_path / "lin", {"labels": 2000})
    agent = load_model(path)
    pred = np.array([agent.predict(o, deterministic=True)[0] for o in obs[:50]])
    w_fit = model.policy.action_net.weight.detach().numpy().T.astype(float)
    b_fit = model.policy.action_net.bias.detach().numpy().astype(float)
    np.testing.assert_allclose(pred, np.clip(x[:50] @ w_fit + b_fit, -1, 1), atol=1e-5)
    with pytest.raises(ValueError, match="make it with student='linear'"):
        ds.fit_linear(ds.make_student(env, seed=0), x, y)
    env.close()


def test_heldout_check_holds_out_whole_tasks_and_scores_copying():
    """The held-out check fits on all tasks but every fifth and scores those: a label that is exactly the
    previous action is copied perfectly (copy_mse 0), and a linear student of a linear rule generalises."""
    env = gym.make(ENV)
    lay = env.unwrapped.layout
    rng = np.random.default_rng(2)
    data = ds.Dataset.empty(lay.size, lay.nq)
    for k in range(10):  # ten tasks of 50 samples
        obs = rng.normal(size=(50, lay.size)).astype(np.float32)
        data.add({"obs": obs, "label": obs[:, lay.slices["last_action"]].copy(), "seed": 100_000 + k,
                  "round": 0, "from_expert": np.ones(50, bool)})  # fmt: skip
    cfg = ds.DistillConfig(ENV, 1, 0, Path("."), student="linear", ridge=1e-4)
    out = ds.heldout_check(cfg, env, data, data.label, seed=0)
    assert out["copy_mse"] == 0.0 and out["heldout_mse"] < 1e-3
    assert (
        ds.heldout_check(
            ds.DistillConfig(ENV, 1, 0, Path("."), residual_scale=2.0, student="linear"),
            env,
            data,
            data.label,
            seed=0,
        )["copy_mse"]
        != 0.0
    )  # fmt: skip  (NaN: residual)
    env.close()


def test_residual_targets_give_back_the_labels_and_the_student_loads_with_its_prior(planner_run, tmp_path):
    """With scale 2 every correction fits: the greedy prior plus the residual target (the rule the
    evaluation applies) is the planner's label again; a residual student is saved with its wrapper config
    and loads as a ResidualAgent whose untrained output is the greedy prior itself."""
    from training.agents import GreedyReachAgent
    from training.residual import ResidualAgent, residual_action

    actions, _ = planner_run
    env = gym.make(ENV)
    pilot = ds.DAggerPilot(
        NSGA2Planner(env, seed=SEED), _replay(actions), beta=0.0, prior=GreedyReachAgent(env)
    )
    run_episode(env, pilot, SEED, max_steps=STEPS)
    data = ds.Dataset.empty(env.observation_space.shape[0], env.action_space.shape[0])
    data.add({"obs": np.array(pilot.obs), "label": np.array(pilot.labels), "prior": np.array(pilot.priors),
              "seed": SEED, "round": 1, "from_expert": np.array(pilot.from_expert)})  # fmt: skip
    assert np.abs(data.label - data.prior).max() > 0.05  # the planner does not fly the greedy reach
    target = ds.bc_targets(data, 2.0)
    np.testing.assert_allclose(residual_action(data.prior, target, 2.0), data.label, atol=1e-6)
    np.testing.assert_array_equal(ds.bc_targets(data, None), data.label)
    small = ds.bc_targets(data, 0.01)  # too small a scale saturates, and says so by hitting ±1
    assert np.abs(small).max() == 1.0
    mean, var = ds.obs_statistics(data.obs)
    model = ds.make_student(env, seed=0)
    path = ds.save_student(model, env, mean, var, tmp_path / "r", {"labels": len(data)}, residual_scale=2.0)
    agent = load_model(path, env=env)
    assert isinstance(agent, ResidualAgent) and agent.scale == 2.0
    obs, _ = env.reset(seed=SEED)
    prior, _ = GreedyReachAgent(env).predict(obs, episode_start=np.array([True]))
    a, _ = agent.predict(obs, episode_start=np.array([True]))
    np.testing.assert_allclose(a, prior, atol=0.05)  # SB3's action head starts near 0
    env.close()


def test_obs_statistics_floor_constant_dims():
    obs = np.zeros((10, 3))
    obs[:, 0] = np.arange(10)
    mean, var = ds.obs_statistics(obs)
    assert var[1] == var[2] == ds.MIN_OBS_STD**2 and var[0] == pytest.approx(8.25)


def test_dataset_round_trip_and_bad_file(tmp_path):
    data = ds.Dataset.empty(4, 2)
    data.add({"obs": np.ones((3, 4), np.float32), "label": np.zeros((3, 2), np.float32),
              "prior": np.ones((3, 2), np.float32), "seed": 7,
              "round": 1, "from_expert": np.array([True, False, True])})  # fmt: skip
    data.save(tmp_path / "d.npz")
    back = ds.Dataset.load(tmp_path / "d.npz")
    assert len(back) == 3 and back.seeds() == [7] and list(back.step) == [0, 1, 2]
    np.testing.assert_array_equal(back.prior, 1.0)
    assert back.prior_name == "greedy"
    nav = ds.Dataset.empty(4, 2, prior_name="navigation")
    nav.save(tmp_path / "n.npz")
    assert ds.Dataset.load(tmp_path / "n.npz").prior_name == "navigation"
    (tmp_path / "bad.npz").write_text("not a dataset")
    with pytest.raises(ds.CLIError, match="not a cfsr-distill dataset"):
        ds.Dataset.load(tmp_path / "bad.npz")


def _cli(*args: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "training.distill", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300)


def test_cli_end_to_end_and_resume(tmp_path):
    """Two rounds on one tiny task budget: files, curve, a loadable best model; rerunning resumes (no new
    labels)."""
    out = tmp_path / "run"
    args = ["--env", ENV, "-n", "40", "--iterations", "1", "--n-val", "1", "--max-steps", "20",
            "--epochs", "2", "--workers", "1", "--no-planner-reference", "-o", str(out)]  # fmt: skip
    res = _cli(*args, "--residual-scale", "2")
    assert res.returncode == 0, res.stderr[-3000:]
    data = ds.Dataset.load(out / "dataset.npz")
    assert np.abs(data.prior).max() > 0  # the greedy action is stored beside every label
    assert len(data) >= 40 and set(data.round) == {0, 1}
    assert all(s >= ds.DISTILL_SEED_BASE for s in data.seeds())
    assert data.from_expert[data.round == 0].all() and not data.from_expert[data.round == 1].all()
    curve = ds._read_curve(out / "curve.csv")
    assert [r["round"] for r in curve] == ["0", "1"]
    assert (out / "best" / "model.zip").is_file() and (out / "curve.png").is_file()
    load_model(out / "best" / "model.zip", env=gym.make(ENV))
    res = _cli(*args, "--residual-scale", "2")
    assert res.returncode == 0, res.stderr[-3000:]
    assert len(ds.Dataset.load(out / "dataset.npz")) == len(data)
    res = _cli(*args, "--residual-scale", "2", "--prior", "navigation")  # its labels carry greedy's actions
    assert (
        res.returncode == 2
        and "records the greedy prior's actions; resume it with --prior greedy" in res.stderr
    )
    assert "prior: greedy" in (out / "best" / "config.yml").read_text()
    # shipped as a bundle: a record without machine paths, the best round's labels, a loadable policy
    import yaml

    from training.bundle import bundle_distilled

    name = "distilled-" + ENV.split("/")[1]
    folder = bundle_distilled(out, name, root=tmp_path / "bundles")
    rec = yaml.safe_load((folder / "record.yml").read_text())
    assert (
        rec["algo"] == "distilled"
        and rec["env"] == ENV
        and str(tmp_path) not in (folder / "record.yml").read_text()
    )
    assert rec["labels"] == int(rec["picked_at"]["row"]["labels"]) and rec["command"].startswith(
        "cfsr-distill "
    )
    load_model(folder / "model.zip", env=gym.make(ENV))
    with pytest.raises(ValueError, match="is named distilled-<Task>: distilled-RandomReachObstacle-v0"):
        bundle_distilled(out, "distilled-Other-v0", root=tmp_path / "bundles")


def test_handover_student_is_fitted_where_it_acts_and_loads_with_its_prior(tmp_path):
    """With a handover radius R the fit keeps the samples with d > R/2 (inside, the prior flies alone); the
    student saved with it loads as a HandoverAgent that sends its own action far from the grasp point."""
    from training.residual import HandoverAgent

    env = gym.make(ENV)
    obs, _ = env.reset(seed=SEED)
    sl = env.unwrapped.layout.slices["distance"]
    rows = np.repeat(obs[None], 4, axis=0)
    rows[:, sl] = np.array([[0.5], [0.11], [0.09], [0.0]])
    data = ds.Dataset.empty(len(obs), 12)
    data.add({"obs": rows, "label": np.zeros((4, 12), np.float32), "seed": 7, "round": 0,
              "from_expert": np.ones(4, bool)})  # fmt: skip
    np.testing.assert_array_equal(ds.acting_mask(data, env, 0.2), [True, True, False, False])
    assert ds.acting_mask(data, env, None).all()
    sub = data.subset(ds.acting_mask(data, env, 0.2))
    assert len(sub) == 2 and np.array_equal(sub.obs, rows[:2]) and list(sub.step) == [0, 1]
    with pytest.raises(ValueError, match="mask must hold 4 booleans"):
        data.subset(np.ones(3, bool))
    model = ds.make_student(env, seed=0, student="linear")
    mean, var = ds.obs_statistics(data.obs)
    path = ds.save_student(model, env, mean, var, tmp_path / "h", {"labels": 4}, handover=0.2)
    assert "training.residual.PriorHandover" in (tmp_path / "h" / "config.yml").read_text()
    agent = load_model(path, env=env)
    assert isinstance(agent, HandoverAgent) and agent.radius == 0.2 and agent.prior_name == "greedy"
    a, _ = agent.predict(obs, episode_start=np.array([True]))  # d ~ 0.3 > R: the student's own action
    np.testing.assert_array_equal(a, agent.policy.predict(obs)[0])
    with pytest.raises(ValueError, match="hand over to the greedy prior"):
        load_model(path)
    with pytest.raises(ValueError, match="either a residual on its prior or hands over"):
        ds.save_student(
            model, env, mean, var, tmp_path / "x", {"labels": 4}, residual_scale=2.0, handover=0.2
        )
    env.close()


def test_cli_handover_run_is_recorded_and_resumed_alike(tmp_path):
    import yaml

    from training.bundle import bundle_distilled

    out = tmp_path / "run"
    args = ["--env", ENV, "-n", "15", "--iterations", "0", "--n-val", "1", "--max-steps", "15",
            "--student", "linear", "--workers", "1", "--no-planner-reference", "-o", str(out)]  # fmt: skip
    res = _cli(*args, "--handover", "0.2")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "radius: 0.2" in (out / "best" / "config.yml").read_text()
    res = _cli(*args)
    assert res.returncode == 2 and "holds a run with --handover 0.2; resume it so" in res.stderr
    res = _cli(*args, "--handover", "0.2")  # the same run resumes (nothing left to do)
    assert res.returncode == 0, res.stderr[-3000:]
    folder = bundle_distilled(out, "distilled-" + ENV.split("/")[1], root=tmp_path / "bundles")
    rec = yaml.safe_load((folder / "record.yml").read_text())
    assert rec["handover_radius"] == 0.2 and rec["handover_prior"] == "greedy"
    assert type(load_model(folder / "model.zip", env=gym.make(ENV))).__name__ == "HandoverAgent"
    # re-bundled as a plain student into the same folder, no handover config may stay behind
    (out / "best" / "config.yml").unlink()
    folder = bundle_distilled(out, "distilled-" + ENV.split("/")[1], root=tmp_path / "bundles")
    assert not (folder / "config.yml").exists()
    assert type(load_model(folder / "model.zip")).__name__ == "SB3Agent"
    # with the shield: the pilot's student and the bundle carry it, a resume must ask for the same
    out = tmp_path / "shielded"
    args[-1] = str(out)
    shield = ["--handover", "0.2", "--shield", "navigation", "--shield-band", "0.1", "0.2"]
    res = _cli(*args, *shield)
    assert res.returncode == 0, res.stderr[-3000:]
    res = _cli(*args, "--handover", "0.2")
    assert res.returncode == 2 and "holds a run with --shield navigation --shield-band 0.1 0.2" in res.stderr
    folder = bundle_distilled(out, "distilled-" + ENV.split("/")[1], root=tmp_path / "bundles2")
    rec = yaml.safe_load((folder / "record.yml").read_text())
    assert rec["shield"] == {"prior": "navigation", "band_m": [0.1, 0.2]}
    agent = load_model(folder / "model.zip", env=gym.make(ENV))
    assert (agent.shield_name, agent.shield_band) == ("navigation", (0.1, 0.2))


def test_cli_bad_arguments_say_what_is_wrong(tmp_path):
    res = _cli("--env", "CFSR/Nope-v0", "-o", str(tmp_path))
    assert res.returncode == 2 and "unknown env id" in res.stderr
    res = _cli("--env", ENV, "--shield", "navigation", "-o", str(tmp_path))
    assert res.returncode == 2 and "give --handover R too" in res.stderr
    res = _cli("--env", ENV, "--handover", "0.2", "--shield-band", "0.1", "0.2", "-o", str(tmp_path))
    assert res.returncode == 2 and "--shield-band needs --shield" in res.stderr
    res = _cli("--env", ENV, "--handover", "0.2", "--shield", "navigation", "--shield-band", "0.2", "0.1",
               "-o", str(tmp_path))  # fmt: skip
    assert res.returncode == 2 and "0 <= lo < hi" in res.stderr
    res = _cli("--env", ENV, "--beta", "2", "-o", str(tmp_path))
    assert res.returncode == 2 and "--beta must lie in [0, 1]" in res.stderr
    res = _cli("--env", ENV, "--residual-scale", "0", "-o", str(tmp_path))
    assert res.returncode == 2 and "--residual-scale must be a finite number > 0" in res.stderr
    res = _cli("--env", ENV, "--handover", "-1", "-o", str(tmp_path))
    assert res.returncode == 2 and "--handover must be a finite distance > 0" in res.stderr
    res = _cli("--env", ENV, "--handover", "0.2", "--residual-scale", "2", "-o", str(tmp_path))
    assert res.returncode == 2 and "two ways to use the prior: give one" in res.stderr
    res = _cli("--env", ENV, "--student", "linear", "--ridge", "0", "-o", str(tmp_path))
    assert res.returncode == 2 and "--ridge must be a finite number > 0" in res.stderr
    res = _cli("--env", ENV, "--ridge", "0.1", "-o", str(tmp_path))
    assert res.returncode == 2 and "--ridge goes with --student linear" in res.stderr
