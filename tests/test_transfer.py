"""``training.transfer``: a bundled policy's VecNormalize statistics carried to a task with obstacles."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

import cfsr_gym  # noqa: F401
from training.agents import baselines_dir
from training.transfer import transfer


def test_obstacle_slots_get_the_new_tasks_statistics(tmp_path):
    bundle = baselines_dir() / "ppo-RandomReach-v0"
    dims = transfer(bundle, "CFSR/RandomReachObstacle-v0", tmp_path, resets=40)
    layout = gym.make("CFSR/RandomReachObstacle-v0").unwrapped.layout
    first = layout.slices["obstacles"]
    assert set(range(first.start, first.start + 4)) <= set(dims)  # the one obstacle's centre and radius
    old = pickle.load(open(bundle / "vecnormalize.pkl", "rb"))
    path = tmp_path / "CFSR-RandomReachObstacle-v0" / "vecnormalize.pkl"
    venv = DummyVecEnv([lambda: gym.make("CFSR/RandomReachObstacle-v0")])
    new = VecNormalize.load(str(path), venv)  # what zoo's -i does
    keep = np.setdiff1d(np.arange(len(old.obs_rms.var)), dims)
    np.testing.assert_array_equal(new.obs_rms.var[keep], old.obs_rms.var[keep])
    assert np.all(new.obs_rms.var[dims] > 1e-8)
    obs = new.reset()
    assert np.abs(obs[0, first.start : first.start + 4]).max() < 5.0  # not blown up to the clip value 10
    assert (tmp_path / "model.zip").is_file()
    with pytest.raises(FileNotFoundError, match="model.zip and vecnormalize.pkl"):
        transfer(tmp_path / "nope", "CFSR/RandomReachObstacle-v0", tmp_path / "x")
