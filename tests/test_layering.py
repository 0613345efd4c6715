"""The core is independent of its users: ``cfsr_gym`` imports neither ``planners`` nor ``training``."""

from __future__ import annotations

import subprocess
import sys


def test_core_imports_neither_planners_nor_training():
    code = (
        "import sys, gymnasium as gym, cfsr_gym, cfsr_gym.bench, cfsr_gym.envs.render, cfsr_gym.envs.replay\n"
        "env = gym.make('CFSR/ReachObstacle-v0'); env.reset(seed=0); env.step(env.action_space.sample())\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'planners', 'training'}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
