"""Tests of ``cfsr-train`` (training/train.py): the real command in a subprocess, like rl-baselines3-zoo."""

from __future__ import annotations

import subprocess
import sys
from importlib import resources
from pathlib import Path

import pytest
import yaml
from conftest import read_csv

from training import train as train_mod

TINY = [
    "-params",
    "learning_starts:100",
    "batch_size:32",
    "buffer_size:5000",
    "policy_kwargs:'dict(net_arch=[32, 32])'",
]


def cfsr_train(*args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "training.train", "--num-threads", "1", "--verbose", "0", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def sac_run(tmp_path_factory) -> Path:
    """A 300-step SAC run (eval every 150 steps on 1 episode of 50 steps), with the replay buffer saved."""
    root = tmp_path_factory.mktemp("train")
    res = cfsr_train(
        "--algo", "sac", "--env", "CFSR/RandomReach-v0", "-n", "300", "--seed", "3",
        "--eval-freq", "150", "--eval-episodes", "1", "--max-episode-steps", "50", "--save-freq", "150",
        "--save-replay-buffer", "--env-kwargs", "tracking:'DCT'", "-f", str(root), *TINY,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    runs = list((root / "sac").glob("CFSR-RandomReach-v0_*"))
    assert [r.name for r in runs] == ["CFSR-RandomReach-v0_1"]
    return runs[0]


def test_train_writes_model_config_args(sac_run):
    from stable_baselines3 import SAC

    for name in ("model.zip", "best_model.zip", "config.yml", "args.yml", "command.txt", "replay_buffer.pkl"):
        assert (sac_run / name).is_file(), name
    assert sorted(p.name for p in (sac_run / "checkpoints").iterdir()) == [
        "rl_model_150_steps.zip",
        "rl_model_300_steps.zip",
    ]
    assert not (sac_run / "vecnormalize.pkl").exists()  # SAC runs without VecNormalize by default
    assert any((sac_run / "tb").rglob("events.out.tfevents.*"))
    config = yaml.safe_load((sac_run / "config.yml").read_text())
    assert config["algo"] == "sac" and config["env"] == "CFSR/RandomReach-v0"
    assert config["env_kwargs"] == {"tracking": "DCT"}
    hp = config["hyperparams"]
    # YAML default block + the -params overrides + the command-line budget, as used
    assert hp["n_timesteps"] == 300 and hp["learning_starts"] == 100 and hp["batch_size"] == 32
    assert hp["gamma"] == 0.98 and hp["learning_rate"] == 1e-3
    args = yaml.safe_load((sac_run / "args.yml").read_text())
    assert args["seed"] == 3 and args["n_timesteps"] == 300 and args["algo"] == "sac"
    command = (sac_run / "command.txt").read_text().splitlines()
    assert len(command) == 1 and command[0].startswith("cfsr-train --num-threads 1")
    model = SAC.load(sac_run / "model.zip", device="cpu")
    assert model.num_timesteps == 300
    assert model.gamma == 0.98 and model.batch_size == 32
    assert model.policy_kwargs["net_arch"] == [32, 32]
    assert model.get_env() is None  # nothing pickled with the model
    curve = read_csv(sac_run / "evaluations.csv")
    assert [int(r["timesteps"]) for r in curve] == [150, 300]
    for r in curve:
        assert float(r["n_episodes"]) == 1
        assert 0.0 < float(r["mean_final_d"]) < 2.0  # the eval episode's final distance in metres
        assert float(r["success_rate"]) in (0.0, 1.0)


def test_resume_continues_the_run(sac_run):
    from stable_baselines3 import SAC

    res = cfsr_train("--resume", str(sac_run), "-n", "150", "--eval-freq", "150", "--eval-episodes", "1",
                     "--max-episode-steps", "50", "--verbose", "1")  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    assert "loaded replay buffer (300 transitions)" in res.stdout
    model = SAC.load(sac_run / "model.zip", device="cpu")
    assert model.num_timesteps == 450  # the counter continues: 300 + 150
    curve = read_csv(sac_run / "evaluations.csv")
    assert [int(r["timesteps"]) for r in curve] == [150, 300, 450]
    assert len((sac_run / "command.txt").read_text().splitlines()) == 2
    assert (sac_run / "args_resume.yml").is_file()
    # config.yml (the resolved hyperparameters of the run) is kept
    assert yaml.safe_load((sac_run / "config.yml").read_text())["hyperparams"]["n_timesteps"] == 300


def test_ppo_with_normalize_and_two_envs(tmp_path):
    from stable_baselines3 import PPO

    res = cfsr_train(
        "--algo", "ppo", "--env", "CFSR/Reach-v0", "-n", "128", "--n-envs", "2", "--eval-freq", "-1",
        "--max-episode-steps", "40", "-f", str(tmp_path),
        "-params", "n_steps:32", "batch_size:32", "n_epochs:1", "learning_rate:'lin_3e-4'",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    run = tmp_path / "ppo" / "CFSR-Reach-v0_1"
    assert (run / "vecnormalize.pkl").is_file()
    hp = yaml.safe_load((run / "config.yml").read_text())["hyperparams"]
    assert hp["n_envs"] == 2 and hp["normalize"] is True
    model = PPO.load(run / "model.zip", device="cpu")
    assert model.num_timesteps == 128 and model.n_envs == 2
    assert model.learning_rate(1.0) == pytest.approx(3e-4) and model.learning_rate(0.5) == pytest.approx(
        1.5e-4
    )


def test_sac_her_goal_conditioned(tmp_path):
    from stable_baselines3 import SAC, HerReplayBuffer

    res = cfsr_train(
        "--algo", "sac", "--env", "CFSR/RandomReach-v0", "-n", "120", "--eval-freq", "-1",
        "--max-episode-steps", "30", "-f", str(tmp_path), *TINY, "her:True",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    run = tmp_path / "sac" / "CFSR-RandomReach-v0_1"
    config = yaml.safe_load((run / "config.yml").read_text())
    assert config["env_kwargs"]["goal_conditioned"] is True
    assert config["hyperparams"]["policy"] == "MultiInputPolicy"
    env = train_mod.make_vec_env("CFSR/RandomReach-v0", 1, 0, {"goal_conditioned": True})
    model = SAC.load(run / "model.zip", env=env, device="cpu")  # HerReplayBuffer needs the env
    assert model.replay_buffer_class is HerReplayBuffer
    assert set(model.observation_space.spaces) == {"observation", "achieved_goal", "desired_goal"}


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--algo", "a2c"], "invalid choice: 'a2c'"),
        (["--env", "CFSR/Nope-v0"], "unknown env id 'CFSR/Nope-v0'; valid: CFSR/RandomReach-v0"),
        (["-params", "learnin_rate:0.1"], "unknown hyperparameter(s) ['learnin_rate'] for sac; valid:"),
        (["-params", "policy_kwargs:'dict(net_arch=[8], activation_fn=\"relux\")'"], "unknown 'relux'"),
        (["--seed", "-2"], "--seed must be >= 0"),
        (["--env-kwargs", "tracking"], "expected key:value"),
        (["--resume", "/nonexistent/run"], "--resume: no model at"),
    ],
)
def test_bad_input_is_a_clear_error(args, message, tmp_path):
    res = cfsr_train(*args, "-f", str(tmp_path), timeout=60)
    assert res.returncode == 2
    assert message in res.stderr
    assert "Traceback" not in res.stderr
    assert not list(tmp_path.rglob("*.zip"))


def test_hyperparameter_files_are_valid():
    """Every block of every shipped YAML names only valid keys and parses (catches typos)."""
    for algo in train_mod.ALGOS:
        text = resources.files("training").joinpath("hyperparams", f"{algo}.yml").read_text()
        table = yaml.safe_load(text)
        assert "default" in table
        for env_id in table:
            if env_id != "default":
                assert env_id in train_mod.valid_env_ids(), env_id
            params = train_mod.load_hyperparams(algo, env_id)
            train_mod.check_hyperparams(algo, params)
            kwargs = train_mod.build_algo_kwargs(algo, params, 12)
            assert isinstance(kwargs.get("policy_kwargs", {}), dict)
    # the env block overrides the default block
    assert train_mod.load_hyperparams("sac", "CFSR/RandomReach-v0")["n_timesteps"] == 1.5e5
    assert train_mod.load_hyperparams("sac", "CFSR/Reach-v0")["n_timesteps"] == 5e4


def test_literal_parsing_without_eval():
    import torch.nn as nn

    pk = train_mod.parse_literal_kwargs("dict(net_arch=dict(pi=[64], vf=[32, 32]), log_std_init=-1.0)", "x")
    assert pk == {"net_arch": {"pi": [64], "vf": [32, 32]}, "log_std_init": -1.0}
    assert train_mod.parse_literal_kwargs("{'a': (1, 2)}", "x") == {"a": (1, 2)}
    with pytest.raises(train_mod.CLIError, match="cannot parse"):
        train_mod.parse_literal_kwargs("dict(a=__import__('os'))", "x")
    assert train_mod.parse_key_values(["a:1", "b:DCT", "c:[1, 2]", "d:'x:y'"], "x") == {
        "a": 1,
        "b": "DCT",
        "c": [1, 2],
        "d": "x:y",
    }
    kwargs = train_mod.build_algo_kwargs(
        "td3", {"policy_kwargs": "dict(activation_fn='tanh')", "noise_type": "normal", "noise_std": 0.2}, 12
    )
    assert kwargs["policy_kwargs"]["activation_fn"] is nn.Tanh
    assert kwargs["action_noise"]._sigma.tolist() == [0.2] * 12


def test_learning_curve_plot(sac_run, tmp_path):
    from training.plots import plot_learning_curve, read_curve

    curve = read_curve(sac_run / "evaluations.csv")
    assert curve["timesteps"][:2].tolist() == [150.0, 300.0]
    png = plot_learning_curve(sac_run / "evaluations.csv", tmp_path / "curve.png", title="t")
    assert png.stat().st_size > 10_000
