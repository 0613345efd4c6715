"""Training through rl-baselines3-zoo: the zoo command as the README writes it, ``cfsr-train`` over it, the
learning-curve callback and plots, and clear errors for bad input."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import assert_png_drawn, read_csv

from training import train as train_mod
from training.callbacks import CURVE_FIELDS
from training.cli import valid_env_ids

ROOT = Path(__file__).resolve().parents[1]
SMALL_CURVE = "callback:[{'training.callbacks.ReachCurveCallback': {'eval_freq': 150, 'n_episodes': 1}}]"


def run(cmd: list[str], cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=cwd)


def cfsr_train(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    return run(
        [sys.executable, "-m", "training.train", "--num-threads", "1", "--verbose", "0", *args], cwd, timeout
    )


def test_zoo_trains_ppo_with_the_shipped_file_as_written(tmp_path):
    """The acceptance command: zoo itself, our env package and our YAML, 2048 steps."""
    res = run(
        [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", "CFSR/RandomReach-v0",
         "--gym-packages", "cfsr_gym", "-conf", str(ROOT / "training/hyperparams/ppo.yml"), "-n", "2048",
         "--num-threads", "1", "--seed", "1", "-f", str(tmp_path / "logs"), "-params", SMALL_CURVE],
        cwd=tmp_path,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    folder = tmp_path / "logs" / "ppo" / "CFSR-RandomReach-v0_1"
    assert (folder / "CFSR-RandomReach-v0.zip").is_file()
    assert (folder / "CFSR-RandomReach-v0" / "vecnormalize.pkl").is_file()
    from stable_baselines3 import PPO

    model = PPO.load(folder / "CFSR-RandomReach-v0.zip", device="cpu")
    assert model.num_timesteps == 2048 and model.n_envs == 4 and model.gamma == 0.99
    curve = read_csv(folder / "reach_curve.csv")
    assert tuple(curve[0]) == CURVE_FIELDS and int(curve[0]["timesteps"]) == 4  # the starting policy
    assert (folder / "best_reach_model.zip").is_file() and (folder / "best_reach_vecnormalize.pkl").is_file()
    # cfsr-evaluate reads zoo's layout: algo from <EnvName>/args.yml, statistics from the matching .pkl
    from training.agents import model_files

    for name, vec in (
        ("CFSR-RandomReach-v0.zip", "CFSR-RandomReach-v0/vecnormalize.pkl"),
        ("best_reach_model.zip", "best_reach_vecnormalize.pkl"),
    ):
        path, algo, vec_path = model_files(folder / name)
        assert algo == "ppo" and vec_path == folder / vec
    # ... and the bundle script ships the curve's pick with its config
    from training.bundle import bundle

    out = bundle(folder, "ppo-test", [folder / "reach_curve.csv"], root=tmp_path / "baselines")
    assert {p.name for p in out.iterdir()} >= {
        "model.zip",
        "vecnormalize.pkl",
        "config.yml",
        "args.yml",
        "command.txt",
        "reach_curve.csv",
        "learning_curve.png",
    }
    assert model_files(out / "model.zip")[1:] == ("ppo", out / "vecnormalize.pkl")


@pytest.fixture(scope="module")
def sac_run(tmp_path_factory) -> Path:
    """``cfsr-train`` SAC: 300 steps, 50-step episodes, curve every 150 steps, DCT tracking."""
    root = tmp_path_factory.mktemp("train")
    res = cfsr_train(
        "--algo", "sac", "--env", "CFSR/RandomReach-v0", "-n", "300", "--seed", "3",
        "--max-episode-steps", "50", "--save-freq", "150", "--eval-freq", "-1",
        "--env-kwargs", "tracking:'DCT'", "-f", str(root / "logs"),
        "-params", "learning_starts:100", "batch_size:32", "policy_kwargs:'dict(net_arch=[32, 32])'",
        SMALL_CURVE,
        cwd=root,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    runs = list((root / "logs" / "sac").glob("CFSR-RandomReach-v0_*"))
    assert [r.name for r in runs] == ["CFSR-RandomReach-v0_1"]
    return runs[0]


def test_cfsr_train_is_zoo_with_our_defaults(sac_run):
    from sb3_contrib import TQC  # noqa: F401  (zoo's table includes the contrib algorithms)
    from stable_baselines3 import SAC

    model = SAC.load(sac_run / "CFSR-RandomReach-v0.zip", device="cpu")
    assert model.num_timesteps == 304 and model.learning_starts == 100 and model.use_sde  # 38 x train_freq 8
    assert sorted(p.name for p in sac_run.glob("rl_model_*_steps.zip")) == [
        "rl_model_150_steps.zip",
        "rl_model_300_steps.zip",
    ]
    args = yaml.load((sac_run / "CFSR-RandomReach-v0" / "args.yml").read_text(), Loader=yaml.UnsafeLoader)
    assert args["gym_packages"] == ["cfsr_gym"] and args["device"] == "cpu" and args["seed"] == 3
    assert args["env_kwargs"] == {"tracking": "DCT", "max_episode_steps": 50}
    assert Path(args["conf_file"]).name == "sac.yml"
    curve = read_csv(sac_run / "reach_curve.csv")
    assert [int(r["timesteps"]) for r in curve] == [1, 151, 301]
    for r in curve:  # one validation episode per row: its success is its final distance below 5 cm
        assert r["n"] == "1" and float(r["final_d_mean_m"]) > 0.0
        assert float(r["success_5cm"]) == float(float(r["final_d_mean_m"]) < 0.05)


def test_short_episodes_through_zoo_env_wrapper(sac_run):
    """--max-episode-steps 50 → every monitored training episode is at most 50 steps."""
    lengths = []
    for mon in sac_run.glob("*.monitor.csv"):
        lines = mon.read_text().splitlines()[2:]
        lengths += [int(line.split(",")[1]) for line in lines]
    assert lengths and max(lengths) <= 50


def test_resume_continues_the_run(sac_run):
    from stable_baselines3 import SAC

    res = cfsr_train(
        "--algo", "sac", "--env", "CFSR/RandomReach-v0", "--resume", str(sac_run), "-n", "100",
        "--max-episode-steps", "50", "--eval-freq", "-1", "-f", str(sac_run.parent.parent),
        "-params", "learning_starts:0", "batch_size:32", "callback:None", cwd=sac_run.parent,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    resumed = sac_run.parent / "CFSR-RandomReach-v0_2" / "CFSR-RandomReach-v0.zip"
    assert "Loading pretrained agent" in res.stdout
    assert (
        SAC.load(resumed, device="cpu").num_timesteps == 104
    )  # zoo's -i: new folder, counter from 0 (13 x train_freq 8)


def test_sac_her_goal_conditioned(tmp_path):
    from stable_baselines3 import SAC, HerReplayBuffer

    res = cfsr_train(
        "--algo", "sac", "--env", "CFSR/RandomReach-v0",
        "-conf", str(ROOT / "training/hyperparams/sac_her.yml"),
        "-n", "120", "--eval-freq", "-1", "--max-episode-steps", "30", "-f", str(tmp_path),
        "-params", "learning_starts:60", "batch_size:16", "callback:None", cwd=tmp_path,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    import gymnasium as gym

    import cfsr_gym  # noqa: F401

    env = gym.make("CFSR/RandomReach-v0", goal_conditioned=True)
    model = SAC.load(
        tmp_path / "sac" / "CFSR-RandomReach-v0_1" / "CFSR-RandomReach-v0.zip", env=env, device="cpu"
    )
    assert model.replay_buffer_class is HerReplayBuffer
    assert set(model.observation_space.spaces) == {"observation", "achieved_goal", "desired_goal"}


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--algo", "dqn"], "unknown algorithm 'dqn'; valid: a2c,"),
        (["--algo", "trpo"], "no shipped hyperparameters for 'trpo' (shipped: ppo, ppo_lag, sac, sac_her)"),
        (["--env", "CFSR/Nope-v0"], "unknown env id 'CFSR/Nope-v0'; valid: CFSR/RandomReach-v0"),
        (
            ["--algo", "sac", "-params", "learnin_rate:0.1"],
            "unknown hyperparameter(s) ['learnin_rate'] for sac",
        ),
        (["-conf", "/nonexistent.yml"], "-conf: no such file '/nonexistent.yml'"),
        (["--seed", "-2"], "--seed must be >= 0"),
        (["-params", "tracking"], "expected key:value"),
        (["--resume", "/nonexistent/run"], "--resume: no model at"),
    ],
)
def test_bad_input_is_a_clear_error(args, message, tmp_path):
    res = cfsr_train(*args, "-f", str(tmp_path), cwd=tmp_path, timeout=60)
    assert res.returncode == 2
    assert message in res.stderr
    assert "Traceback" not in res.stderr
    assert not list(tmp_path.rglob("*.zip"))


def test_conf_without_the_env_block_names_the_blocks(tmp_path):
    conf = tmp_path / "mine.yml"
    conf.write_text("CFSR/Reach-v0:\n  policy: MlpPolicy\n")
    with pytest.raises(
        train_mod.CLIError, match=r"no block for 'CFSR/RandomReach-v0'; it has: CFSR/Reach-v0"
    ):
        train_mod.zoo_argv(["-conf", str(conf)])


def test_hyperparameter_files_are_valid():
    """Every block of every shipped YAML is zoo's format (no `default:`) and names only valid keys."""
    files = train_mod.packaged_hyperparams()
    assert set(files) == {"ppo", "ppo_lag", "sac", "sac_her"}
    for name, path in files.items():
        algo = name if name in train_mod.zoo_algos() else name.split("_")[0]  # sac_her is sac
        table = yaml.safe_load(path.read_text())  # as zoo reads it
        assert "default" not in table
        assert set(table) == set(valid_env_ids()), name  # a block for every registered id
        for env_id in table:
            assert env_id in valid_env_ids(), env_id
            train_mod.check_hyperparams(algo, train_mod.load_hyperparams(algo, env_id, str(path)), name)
            assert "policy" in table[env_id]


def test_argv_translation():
    argv = train_mod.zoo_argv(
        ["--algo", "ppo", "--n-envs", "2", "--max-episode-steps", "40", "-n", "10", "-optimize"]
    )
    assert argv[:6] == ["--algo", "ppo", "--env", "CFSR/RandomReach-v0", "--gym-packages", "cfsr_gym"]
    assert argv[-3:] == ["-n", "10", "-optimize"]  # zoo's own flags pass through
    assert argv[argv.index("-params") + 1] == "n_envs:2"
    assert argv[argv.index("--env-kwargs") + 1] == "max_episode_steps:40"


def test_learning_curve_plot(sac_run, tmp_path):
    from training.plots import aggregate_curves, plot_reach_curves

    csv_path = sac_run / "reach_curve.csv"
    agg = aggregate_curves([csv_path, csv_path])
    assert agg["timesteps"].tolist() == [1.0, 151.0, 301.0] and int(agg["n_seeds"]) == 2
    np.testing.assert_allclose(agg["success_5cm_min"], agg["success_5cm_max"])
    png = plot_reach_curves({"sac": [csv_path]}, tmp_path / "curve.png", title="t")
    assert_png_drawn(png)


def test_curves_of_different_steps_are_interpolated(tmp_path):
    """Seeds evaluated at different steps are averaged on the union of their steps (linear interpolation)."""
    from training.plots import aggregate_curves

    def write(name, steps, s5):
        path = tmp_path / name
        rows = [",".join(CURVE_FIELDS)]
        for t, v in zip(steps, s5):
            row = dict.fromkeys(CURVE_FIELDS, 0)
            row.update(
                timesteps=t, wall_s=t / 10, n=10, success_5cm=v, final_d_mean_m=0.1, final_d_median_m=0.1
            )
            rows.append(",".join(str(row[k]) for k in CURVE_FIELDS))
        path.write_text("\n".join(rows) + "\n")
        return path

    agg = aggregate_curves(
        [write("a.csv", [0, 100, 200], [0, 0.5, 1.0]), write("b.csv", [0, 50, 150, 250], [0, 0, 1, 1])]
    )
    assert agg["timesteps"].tolist() == [0, 50, 100, 150, 200]
    np.testing.assert_allclose(agg["success_5cm"], [0, 0.125, 0.5, 0.875, 1.0])
    np.testing.assert_allclose(agg["success_5cm_min"], [0, 0, 0.5, 0.75, 1.0])


def test_key_values_read_yaml_booleans_and_python_literals():
    from training.cli import CLIError, parse_key_values

    got = parse_key_values(
        ["a:true", "b:false", "c:False", "d:null", "e:0.001", "f:[1, 2]", "g:lin_3e-4", "h:'x'"], "--x"
    )
    assert got == {
        "a": True,
        "b": False,
        "c": False,
        "d": None,
        "e": 0.001,
        "f": [1, 2],
        "g": "lin_3e-4",
        "h": "x",
    }
    with pytest.raises(CLIError, match="key:value"):
        parse_key_values(["novalue"], "--x")


def test_curve_callback_without_zoo_siblings_writes_beside_the_working_dir(tmp_path, monkeypatch, capsys):
    """zoo's --eval-freq -1 --save-freq -1 gives the callback no run folder: it falls back to
    reach_curves/<env>_<k> in the working directory (it raised at the first curve point before)."""
    from training.callbacks import ReachCurveCallback

    monkeypatch.chdir(tmp_path)
    (tmp_path / "reach_curves" / "CFSR-RandomReach-v0_1").mkdir(parents=True)  # an earlier run's
    cb = ReachCurveCallback(eval_freq=10, n_episodes=1)
    cb._env_name = "CFSR-RandomReach-v0"
    cb.locals = {"callback": None}
    path = cb._resolve_path()
    assert path == tmp_path / "reach_curves" / "CFSR-RandomReach-v0_2" and path.is_dir()
    assert "no run folder from zoo" in capsys.readouterr().err


@pytest.mark.parametrize("flags", [["--eval-freq", "-1"], ["--eval-freq", "-1", "--save-freq", "-1"]])
def test_curve_lands_in_zoo_run_folder_with_evaluation_and_checkpoints_off(tmp_path, flags):
    """zoo's --eval-freq -1 (its --save-freq is -1 by default) leaves the curve callback no sibling that
    knows the run folder; it finds zoo's own <log>/<algo>/<env>_<id> from the command line, not cwd."""
    res = cfsr_train(
        "--algo", "ppo", "--env", "CFSR/RandomReach-v0", "-n", "128", "--seed", "2", *flags,
        "--max-episode-steps", "30", "-f", str(tmp_path / "logs"),
        "-params", "n_envs:1", "n_steps:64", "batch_size:32", "n_epochs:1",
        "policy_kwargs:'dict(net_arch=[16])'",
        "callback:[{'training.callbacks.ReachCurveCallback': {'eval_freq': 64, 'n_episodes': 1, "
        "'env_kwargs': {'max_episode_steps': 30}}}]",
        cwd=tmp_path,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    folder = tmp_path / "logs" / "ppo" / "CFSR-RandomReach-v0_1"
    curve = read_csv(folder / "reach_curve.csv")
    assert [int(r["timesteps"]) for r in curve] == [1, 65]
    assert not (tmp_path / "reach_curves").exists() and "no run folder from zoo" not in res.stderr
    # the trained point is kept (the starting one is not a candidate) and can be bundled by its steps
    from training.bundle import bundle

    kept = sorted(p.name for p in (folder / "reach_points").iterdir())
    assert kept == ["model_65.zip", "vecnormalize_65.pkl"]
    stale = tmp_path / "b" / "ppo-at"  # an earlier bundle of the same name, from another run
    (stale / "curves").mkdir(parents=True)
    (stale / "curves" / "seed9.csv").write_text("timesteps\n1\n")
    (stale / "record.yml").write_text(yaml.safe_dump({"command_as_logged": "cfsr-train --seed 9"}))
    out = bundle(folder, "ppo-at", [], root=tmp_path / "b", at=65)
    rec = yaml.safe_load((out / "record.yml").read_text())
    assert rec["picked_at"]["timesteps"] == 65 and not (out / "curves").exists()
    assert "--seed 9" not in rec["command_as_logged"] and "--algo ppo" in rec["command_as_logged"]
    with pytest.raises(ValueError, match=r"no curve point at 1 steps .*kept: \[65\]"):
        bundle(folder, "ppo-at1", [], root=tmp_path / "b", at=1)


def test_monitor_returns_merge_envs_in_time_order(tmp_path):
    """Training returns from zoo's per-env monitor files: episodes of all envs in time order, steps summed."""
    from training.plots import monitor_returns, plot_safety_curves

    head = '#{"t_start": 0, "env_id": "CFSR/RandomReach-v0"}\nr,l,t\n'
    (tmp_path / "0.monitor.csv").write_text(head + "-10,100,1.0\n-6,50,3.0\n")
    (tmp_path / "1.monitor.csv").write_text(head + "-8,200,2.0\n-2,10,4.0\n")
    steps, wall, ret = monitor_returns(tmp_path, bins=2)
    assert steps.tolist() == [300, 360] and wall.tolist() == [2.0, 4.0] and ret.tolist() == [-9.0, -4.0]
    assert monitor_returns(tmp_path / "nothing") is None
    curve = tmp_path / "reach_curve.csv"
    curve.write_text(
        "timesteps,wall_s,n,safe_success,keepout_breach,cost_mean\n4,0.1,10,0.2,0.5,30\n25004,60,10,0.6,0.2,4\n"
    )
    png = plot_safety_curves({"ppo_lag": [curve]}, tmp_path / "safety.png", cost_limit=1.0)
    assert_png_drawn(png)


def test_native_vec_env_trains_exactly_as_dummy(tmp_path, monkeypatch):
    """``cfsr-train --vec-env native`` (in this process, NativeVecEnv's steps counted: zoo really used it)
    and ``--vec-env dummy`` (a subprocess) on the same seed: the same transitions, so the same PPO weights
    after 2 updates; zoo's class hook is restored afterwards."""
    import torch
    from rl_zoo3.exp_manager import ExperimentManager
    from stable_baselines3 import PPO

    from training.native_vec import NativeVecEnv

    flags = [
        "--algo", "ppo", "--env", "CFSR/RandomReach-v0", "-n", "128", "--seed", "4",
        "--max-episode-steps", "40", "--eval-freq", "-1",
        "-params", "n_envs:2", "n_steps:32", "batch_size:32", "n_epochs:1", "callback:[]",
        "policy_kwargs:dict(net_arch=[16])",
    ]  # fmt: skip
    calls = []
    step_wait = NativeVecEnv.step_wait
    monkeypatch.setattr(NativeVecEnv, "step_wait", lambda self: calls.append(1) or step_wait(self))
    monkeypatch.chdir(tmp_path)
    own = ["--num-threads", "1", "--verbose", "0"]  # (cfsr_train adds these for the subprocess)
    assert train_mod.main([*flags, *own, "--vec-env", "native", "-f", str(tmp_path / "native")]) == 0
    assert len(calls) == 64 and ExperimentManager.default_vec_env_cls is None
    res = cfsr_train(*flags, "--vec-env", "dummy", "-f", str(tmp_path / "dummy"), cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-3000:]
    weights = {}
    for vec in ("native", "dummy"):
        model = PPO.load(tmp_path / vec / "ppo" / "CFSR-RandomReach-v0_1" / "CFSR-RandomReach-v0.zip")
        weights[vec] = torch.cat([p.detach().flatten() for p in model.policy.parameters()])
    assert torch.equal(weights["native"], weights["dummy"])
