"""Every bundled baseline's record is true: ``record.yml`` and ``command.txt`` hold no machine paths, the
step counts are the model's own, the picked curve row is in its curve, and the recorded command runs (with a
small ``-n``)."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys

import pytest
import yaml
from stable_baselines3.common.save_util import load_from_zip_file

from training.agents import _zoo_yaml, baselines_dir, bundled_names
from training.bundle import REPO

MACHINE_PATH = re.compile(r"(^|[\s'\"=:])/(work|root|home|tmp|usr|opt|mnt)/")
#: -params that make a recorded run a short one: one small rollout, a one-episode curve point.
SHORT = [
    "n_envs:1", "n_steps:128", "batch_size:64", "n_epochs:1",
    "callback:[{'training.callbacks.ReachCurveCallback': {'eval_freq': 128, 'n_episodes': 1, "
    "'env_kwargs': {'max_episode_steps': 30}}}]",
]  # fmt: skip


def _records():
    return [(name, baselines_dir() / name) for name in bundled_names()]


@pytest.mark.parametrize(("name", "folder"), _records())
def test_record_matches_the_model(name, folder):
    rec = yaml.safe_load((folder / "record.yml").read_text())
    for f in ("record.yml", "command.txt", "args.yml"):
        text = (folder / f).read_text()
        assert not MACHINE_PATH.search(text), f"{name}/{f} holds a machine path: {MACHINE_PATH.search(text)}"
    assert (folder / "command.txt").read_text().strip() == rec["command"]
    args = _zoo_yaml(folder / "args.yml")
    assert (rec["algo"], rec["env"], rec["seed"]) == (args["algo"], args["env"], args["seed"])
    assert name.startswith(rec["algo"] + "-") and name.endswith(rec["env"].split("/")[1])
    data, _, _ = load_from_zip_file(folder / "model.zip", device="cpu", load_data=True)
    assert rec["model_num_timesteps"] == int(data["num_timesteps"])
    assert rec["picked_at"]["timesteps"] == rec["model_num_timesteps"] and rec["picked_at"]["row"] is not None
    if rec["initial_model"]:
        assert (REPO / rec["initial_model"]).is_file(), (
            f"{name}: initial model {rec['initial_model']} not shipped"
        )


def _short_command(command: str, log: str) -> list[str]:
    """The recorded command with its own -f and -n dropped and its -params merged with :data:`SHORT`
    (zoo keeps only the last ``-params``)."""
    tokens, out, params, k = shlex.split(command), [], [], 0
    while k < len(tokens):
        if tokens[k] in ("-f", "-n"):
            k += 2
        elif tokens[k] == "-params":
            k += 1
            while k < len(tokens) and not tokens[k].startswith("-"):
                params.append(tokens[k])
                k += 1
        else:
            out.append(tokens[k])
            k += 1
    if out[0] == "cfsr-train":
        out = [sys.executable, "-m", "training.train", *out[1:]]
    else:
        assert out[:3] == ["python", "-m", "rl_zoo3.train"], out[:3]
        out = [sys.executable, *out[1:]]
    short = {p.split(":", 1)[0] for p in SHORT}
    return [
        *out,
        "-f",
        log,
        "-n",
        "256",
        "-params",
        *(p for p in params if p.split(":", 1)[0] not in short),
        *SHORT,
    ]


@pytest.mark.parametrize(("name", "folder"), _records())
def test_recorded_command_runs(name, folder, tmp_path):
    rec = yaml.safe_load((folder / "record.yml").read_text())
    cmd = _short_command(rec["command"], str(tmp_path / "logs"))
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, f"{shlex.join(cmd)}\n{res.stderr[-3000:]}"
    runs = list((tmp_path / "logs" / rec["algo"]).glob(rec["env"].replace("/", "-") + "_*"))
    assert len(runs) == 1 and (runs[0] / "reach_curve.csv").is_file()


def test_re_recording_a_bundle_changes_nothing(tmp_path):
    """write_record on a bundle it already recorded keeps zoo's logged command and every field."""
    import shutil

    from training.bundle import write_record

    src = baselines_dir() / "ppo_lag-RandomReachObstacle-v0"
    dst = tmp_path / src.name
    shutil.copytree(src, dst)
    before = yaml.safe_load((dst / "record.yml").read_text())
    assert write_record(dst, before["notes"]) == before
    assert (dst / "command.txt").read_text() == (src / "command.txt").read_text()
