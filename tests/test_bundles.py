"""Every bundled baseline's record is true: ``record.yml`` and ``command.txt`` hold no machine paths, the
step counts are the model's own, the picked curve row is in its curve, and the recorded command runs (with a
small ``-n``)."""

from __future__ import annotations

import csv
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
    if rec["algo"] == "distilled":
        _check_distilled(name, folder, rec)
        return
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


def _check_distilled(name: str, folder, rec: dict) -> None:
    """A distilled bundle: named after its task, its student's label count the record's and the picked
    curve row's, the picked row the best of its curve, and it loads as an SB3 policy."""
    from training.agents import load_model

    assert name == "distilled-" + rec["env"].split("/")[1] and rec["command"].startswith("cfsr-distill ")
    student = yaml.safe_load((folder / "args.yml").read_text())
    row = rec["picked_at"]["row"]
    assert (
        int(student["labels"]) == rec["labels"] == int(row["labels"])
        and int(row["round"]) == student["round"]
    )
    with open(folder / "distill_curve.csv") as fh:
        own = [r for r in csv.DictReader(fh) if r["agent"] == "distilled"]
    assert float(row["safe_success"]) == max(float(r["safe_success"]) for r in own)
    import gymnasium as gym

    from training.residual import handover_config

    agent = load_model(folder / "model.zip", env=gym.make(rec["env"]))
    handover = handover_config(_zoo_yaml(folder / "config.yml").get("env_wrapper"))
    if handover is None:
        assert "handover_radius" not in rec and type(agent).__name__ == "SB3Agent"
    else:  # the record says what the shipped config.yml does
        assert (rec["handover_radius"], rec["handover_prior"]) == tuple(handover[:2])
        assert (agent.radius, agent.prior_name) == tuple(handover[:2])
        shield = rec.get("shield")  # a shield added at bundling: the record and the loaded agent agree
        assert (shield or {}).get("prior") == handover.shield == agent.shield_name
        if shield:
            assert tuple(shield["band_m"]) == handover.shield_band == agent.shield_band
        fallback = rec.get("fallback")  # likewise the stall fallback
        assert (fallback or {}).get("prior") == handover.fallback == agent.fallback_name
        if fallback:
            assert (fallback["window_steps"], fallback["progress_m"]) == (
                handover.fallback_window, handover.fallback_progress
            ) == (agent.fallback_window, agent.fallback_progress)  # fmt: skip


def _short_distill(command: str, out: str) -> list[str]:
    """The recorded cfsr-distill command on a tiny budget: its own -o, -n, --iterations, --n-val and
    --workers replaced."""
    tokens, kept, k = shlex.split(command)[1:], [], 0
    while k < len(tokens):
        if tokens[k] in ("-o", "--output-dir", "-n", "--n-labels", "--iterations", "--n-val", "--workers"):
            k += 2
        else:
            kept.append(tokens[k])
            k += 1
    short = ["-n", "30", "--iterations", "0", "--n-val", "1", "--workers", "1", "--max-steps", "15"]
    return [sys.executable, "-m", "training.distill", *kept, *short, "--no-planner-reference", "-o", out]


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
    if rec["algo"] == "distilled":
        cmd = _short_distill(rec["command"], str(tmp_path / "run"))
        res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
        assert res.returncode == 0, f"{shlex.join(cmd)}\n{res.stderr[-3000:]}"
        assert (tmp_path / "run" / "best" / "model.zip").is_file()
        return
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


def test_add_guards_to_a_distilled_bundle(tmp_path, monkeypatch, capsys):
    """add_guards gives a plain distilled student the greedy finish and the shield (config.yml and
    record.yml say so; it loads with both), gives a handover student the shield or the fallback alone,
    refuses a shield without a handover and a second handover, and the CLI says what a lone --shield-band
    or --fallback-window lacks."""
    import shutil

    import gymnasium as gym

    from training.agents import load_model
    from training.bundle import add_guards, main

    plain = tmp_path / "distilled-RandomReachObstacle-v0"
    shutil.copytree(baselines_dir() / plain.name, plain)
    (plain / "config.yml").unlink(missing_ok=True)  # the student as distilled, before any guard
    rec = yaml.safe_load((plain / "record.yml").read_text())
    for key in ("handover_radius", "handover_prior", "shield", "fallback", "added_at_bundling"):
        rec.pop(key, None)
    (plain / "record.yml").write_text(yaml.safe_dump(rec, sort_keys=False))
    with pytest.raises(ValueError, match="not a handover bundle"):
        add_guards(plain, "navigation", (0.11, 0.14))
    with pytest.raises(ValueError, match="nothing to add"):
        add_guards(plain)
    add_guards(plain, "navigation", (0.12, 0.15), handover=0.2, command="python -m training.bundle x y")
    rec = yaml.safe_load((plain / "record.yml").read_text())
    assert (rec["handover_radius"], rec["handover_prior"]) == (0.2, "greedy")
    assert rec["shield"] == {"prior": "navigation", "band_m": [0.12, 0.15]}
    assert [a["command"] for a in rec["added_at_bundling"]] == ["python -m training.bundle x y"]
    agent = load_model(plain / "model.zip", env=gym.make("CFSR/RandomReachObstacle-v0"))
    assert (agent.radius, agent.prior_name, agent.shield_name, agent.shield_band) == (
        0.2, "greedy", "navigation", (0.12, 0.15),
    )  # fmt: skip
    with pytest.raises(ValueError, match="already composes"):
        add_guards(plain, handover=0.3)
    ho = tmp_path / "distilled-ReachBlocked-v0"
    shutil.copytree(baselines_dir() / ho.name, ho)
    add_guards(ho, "navigation", (0.1, 0.2))
    agent = load_model(ho / "model.zip", env=gym.make("CFSR/ReachBlocked-v0"))
    assert (agent.radius, agent.shield_band) == (0.2, (0.1, 0.2))
    with pytest.raises(ValueError, match="unknown prior 'planner'"):
        add_guards(ho, "planner", (0.11, 0.14))
    import training.bundle

    monkeypatch.setattr(training.bundle, "baselines_dir", lambda: tmp_path)  # in place, as on a shipped one
    assert main([str(ho), ho.name, "--fallback", "navigation", "--fallback-window", "50"]) == 0
    rec = yaml.safe_load((ho / "record.yml").read_text())
    assert rec["fallback"] == {"prior": "navigation", "window_steps": 50, "progress_m": 0.01}
    *shipped, before, last = rec["added_at_bundling"]  # the earlier additions stay on record
    own = yaml.safe_load((baselines_dir() / ho.name / "record.yml").read_text())["added_at_bundling"]
    assert shipped == (own if isinstance(own, list) else [own]) and before["shield"]["band_m"] == [0.1, 0.2]
    assert last["fallback"] == rec["fallback"] and "shield" not in last
    assert last["command"].endswith("--fallback navigation --fallback-window 50")
    agent = load_model(ho / "model.zip", env=gym.make("CFSR/ReachBlocked-v0"))
    assert (agent.shield_band, agent.fallback_name, agent.fallback_window) == ((0.1, 0.2), "navigation", 50)
    assert agent.fallback is agent.shield  # one navigation law serves both
    with pytest.raises(ValueError, match="whole number of steps >= 1"):
        add_guards(ho, fallback="navigation", fallback_window=0)
    with pytest.raises(ValueError, match="need a fallback, the prior that takes over"):
        add_guards(ho, fallback_window=50)
    capsys.readouterr()
    with pytest.raises(SystemExit):
        main([str(ho), ho.name, "--fallback-window", "50"])
    assert "need a fallback, the prior that takes over" in capsys.readouterr().err
    with pytest.raises(ValueError, match="0 <= lo < hi"):
        add_guards(ho, "navigation", (0.2, 0.1))
    with pytest.raises(SystemExit):
        main([str(ho), ho.name, "--shield-band", "0.1", "0.2"])
    assert "--shield-band needs --shield" in capsys.readouterr().err
