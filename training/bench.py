"""``cfsr-bench``: the core benchmarks (:mod:`cfsr_gym.bench`), the planner's section (:mod:`planners.bench`)
and PPO's end-to-end training throughput with the native vector env and with ``SubprocVecEnv`` (this
module; ``cfsr-bench --only ppo``)."""

from __future__ import annotations

import re
import subprocess
import sys
import tempfile

ENV_ID = "CFSR/RandomReach-v0"
PPO_STEPS = 8192  # 4 rollouts of ppo.yml's 512 steps x 4 envs
N_ENVS = 4


def ppo_fps(vec_env: str, n_envs: int = N_ENVS, n_timesteps: int = PPO_STEPS) -> float:
    """SB3's last ``time/fps`` (env steps per wall second of ``learn``: rollouts and updates) of
    ``cfsr-train --algo ppo`` on :data:`ENV_ID` with the shipped ppo.yml, ``n_envs`` envs and ``--vec-env``;
    the curve callback off (it evaluates, which is not training)."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "training.train", "--algo", "ppo", "--env", ENV_ID, "--vec-env", vec_env,
               "--n-envs", str(n_envs), "-n", str(n_timesteps), "--seed", "0", "--eval-freq", "-1",
               "--num-threads", "1", "-f", tmp, "-params", "callback:[]"]  # fmt: skip
        res = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp)
    fps = re.findall(r"\|\s*fps\s*\|\s*([0-9.]+)", res.stdout)
    if res.returncode != 0 or not fps:
        raise RuntimeError(f"cfsr-train --vec-env {vec_env} failed:\n{res.stderr[-2000:]}")
    return float(fps[-1])


def ppo_section(rounds: int = 2) -> list[str]:
    """The Markdown lines of PPO's training steps/s, native against subproc (alternated, best of each)."""
    fps: dict[str, list[float]] = {"native": [], "subproc": []}
    for _ in range(rounds):
        for vec in fps:
            fps[vec].append(ppo_fps(vec))
    nat, sub = max(fps["native"]), max(fps["subproc"])
    per = ", ".join(f"{a:,.0f}/{b:,.0f}" for a, b in zip(fps["native"], fps["subproc"], strict=True))
    return [
        "## PPO training throughput",
        "",
        f"`cfsr-train --algo ppo --env {ENV_ID} --n-envs {N_ENVS} -n {PPO_STEPS} --vec-env V -params "
        "callback:[]` (the shipped ppo.yml, its curve callback off), SB3's `time/fps` (rollouts, updates), "
        f"alternated {rounds} times, best of each (rounds native/subproc: {per}):",
        "",
        "| `--vec-env` | PPO steps/s |",
        "|---|---|",
        f"| `native` (threads, one process) | {nat:,.0f} |",
        f"| `subproc` (SB3 `SubprocVecEnv`) | {sub:,.0f} |",
        "",
        f"native ÷ subproc: **{nat / sub:.2f}×**.",
        "",
    ]


def main(argv: list[str] | None = None) -> int:
    """``cfsr-bench``: every section."""
    from cfsr_gym.bench import main as core_main
    from planners.bench import planner_benchmark_lines

    return core_main(argv, planner_section=planner_benchmark_lines, ppo_section=ppo_section)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
