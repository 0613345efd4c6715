"""The Ray backends: ``cfsr-evaluate --backend ray`` writes the process pool's episodes, a dead worker's task
is re-run and a failed one reported, ``cfsr-sweep`` runs its trials as Ray tasks and collects them, and the
error paths (no cluster at the address, no Ray installed) say what to do. Ray runs on 127.0.0.1 only."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest
import yaml
from conftest import assert_png_drawn, read_csv

from training import evaluate as ev
from training import sweep

#: 2 agents x 2 seeds, 30 steps each: the planner is deterministic for its seed, greedy is deterministic.
EVAL = ["--agents", "greedy", "planner", "--envs", "CFSR/RandomReach-v0", "--seeds", "0", "1"]
EVAL += ["--max-steps", "30", "--no-plots", "--no-progress"]
#: Columns that are wall-clock measurements, different on every run.
TIMING_COLUMNS = {"compute_ms_mean", "compute_ms_p95", "wall_s", "rtf", "ms/step mean", "ms/step p95", "RTF"}
#: A PPO trial of 256 steps in seconds: 2 envs x 64 steps, a small net, a 30-step curve episode per 128 steps.
TINY_PPO = [
    "--params", "n_envs:2", "n_steps:64", "batch_size:64", "n_epochs:2",
    "policy_kwargs:'dict(net_arch=[32, 32])'",
    "callback:[{'training.callbacks.ReachCurveCallback': "
    "{'eval_freq': 128, 'n_episodes': 1, 'env_kwargs': {'max_episode_steps': 30}}}]",
    "--eval-freq", "-1", "--save-freq", "100000", "--max-episode-steps", "50", "--num-threads", "1",
    "--verbose", "0",
]  # fmt: skip


def without_timing(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in rows]


# The two tests without a Ray instance come first: the module's instance stays up until the module ends.
def test_without_ray_the_ray_backend_says_how_to_install_it(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now fails as on an install without it
    for main, args in (
        (ev.main, ["--agents", "greedy", "--seeds", "0"]),
        (sweep.main, ["--algos", "ppo", "-n", "64"]),
    ):
        with pytest.raises(SystemExit) as exc:
            main([*args, "--backend", "ray", "-o", str(tmp_path / "out")])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert 'error: --backend ray needs Ray, which is not installed here: pip install -e ".[ray]"' in err
    assert not (tmp_path / "out").exists()
    # ... and the local backend does not need it
    out = tmp_path / "local"
    assert ev.main(["--agents", "greedy", *EVAL[3:5], "--seeds", "0", "--max-steps", "3", "--workers", "1",
                    "--no-plots", "--no-progress", "-o", str(out)]) == 0  # fmt: skip
    assert len(read_csv(out / "episodes.csv")) == 1


def test_unreachable_address_is_a_clear_error(tmp_path):
    pytest.importorskip("ray")
    cmd = [sys.executable, "-m", "training.evaluate", "--backend", "ray", "--address", "127.0.0.1:1"]
    cmd += ["--agents", "greedy", "--seeds", "0", "-o", str(tmp_path / "out")]
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "cfsr-evaluate: error: --address 127.0.0.1:1: no Ray cluster reachable there" in res.stderr
    assert "ray start --head" in res.stderr
    assert time.perf_counter() - t0 < 60  # not Ray's minutes of retries
    assert not (tmp_path / "out").exists()


@pytest.fixture(scope="module")
def ray_local():
    """A local Ray instance of 2 CPUs on 127.0.0.1 only, without the dashboard, as ``cfsr-evaluate
    --backend ray`` starts one (``ray.init(num_cpus=2, include_dashboard=False, ...)``); the CLIs called in
    this process use it, then it shuts down."""
    pytest.importorskip("ray")
    with ev.ray_session(num_cpus=2) as ray:
        yield ray


def test_the_local_instance_listens_on_127_0_0_1_only(ray_local):
    assert ray_local.cluster_resources()["CPU"] == 2
    assert [n["NodeManagerAddress"] for n in ray_local.nodes()] == ["127.0.0.1"]
    assert ray_local.get_runtime_context().gcs_address.startswith("127.0.0.1:")


def test_ray_evaluation_equals_the_process_pool(ray_local, tmp_path, capsys):
    """2 agents x 2 seeds: the Ray tasks' CSV, summary and JSON logs equal the 2-process pool's, but for the
    timings."""
    assert ev.main([*EVAL, "--workers", "2", "-o", str(tmp_path / "pool")]) == 0
    assert ev.main([*EVAL, "--backend", "ray", "--workers", "2", "-o", str(tmp_path / "ray")]) == 0
    assert "4 episodes (2 agents) as Ray tasks (2 CPUs in the cluster, at most 2 at a time)" in (
        capsys.readouterr().out
    )
    pool, on_ray = (read_csv(tmp_path / d / "episodes.csv") for d in ("pool", "ray"))
    assert {(r["agent"], r["seed"]) for r in pool} == {(a, s) for a in ("greedy", "planner") for s in "01"}
    assert len(pool) == 4 and list(on_ray[0]) == list(pool[0])
    assert without_timing(on_ray) == without_timing(pool)
    summary = [without_timing(read_csv(tmp_path / d / "summary.csv")) for d in ("pool", "ray")]
    assert summary[0] == summary[1]
    names = sorted(p.name for p in (tmp_path / "pool" / "episodes").glob("*.json"))
    assert len(names) == 4 and names == sorted(p.name for p in (tmp_path / "ray" / "episodes").glob("*.json"))
    for name in names:
        a, b = (json.loads((tmp_path / d / "episodes" / name).read_text()) for d in ("pool", "ray"))
        for key in ("compute_s", "wall_s"):
            del a[key], b[key]
        assert a == b


def test_a_failed_episode_is_reported_and_the_others_written(ray_local, tmp_path, capsys):
    bad = tmp_path / "broken.zip"
    bad.write_text("not a model")
    out = tmp_path / "out"
    args = ["--agents", "greedy", str(bad), *EVAL[3:5], "--seeds", "0", "--max-steps", "5"]
    assert ev.main([*args, "--backend", "ray", "--no-plots", "--no-progress", "-o", str(out)]) == 1
    assert [r["agent"] for r in read_csv(out / "episodes.csv")] == ["greedy"]
    failures = json.loads((out / "failures.json").read_text())
    assert [(f["job"]["agent"], f["job"]["seed"]) for f in failures] == [(str(bad), 0)]
    assert failures[0]["error"].startswith("ValueError: cannot load")
    assert "in load_model" in failures[0]["detail"]  # the worker's traceback
    err = capsys.readouterr().err
    assert f"FAILED {bad} on CFSR/RandomReach-v0 DT seed 0: ValueError: cannot load {bad}" in err
    assert "1 of 2 episodes failed" in err


def test_a_dead_worker_is_retried_then_reported(ray_local, tmp_path):
    marker = tmp_path / "died"

    def dies_once(x: int) -> int:  # the worker process dies the first time it runs item 1
        if x == 1 and not marker.exists():
            marker.write_text("")
            os._exit(3)
        return 10 * x

    results, failures = ev.run_tasks(dies_once, [0, 1, 2], 2, "ray", progress=False, max_retries=1)
    assert marker.exists() and results == [0, 10, 20] and failures == []
    marker.unlink()
    results, failures = ev.run_tasks(dies_once, [0, 1, 2], 2, "ray", progress=False, max_retries=0)
    assert results == [0, None, 20]
    assert [f.index for f in failures] == [1] and failures[0].error.startswith("WorkerCrashedError")


def test_workers_cap_the_tasks_in_flight(ray_local):
    def interval(_: int) -> tuple[float, float]:
        t0 = time.time()
        time.sleep(0.3)
        return t0, time.time()

    results, failures = ev.run_tasks(interval, [0, 1, 2], 1, "ray", progress=False)
    assert not failures
    spans = sorted(results)
    assert all(a[1] <= b[0] for a, b in zip(spans, spans[1:]))  # one at a time


def test_sweep_trials_are_cfsr_train_runs():
    """--grid multiplies the trials, ALGO.KEY overrides one algorithm, other flags pass through."""
    args, rest = sweep.build_parser().parse_known_args(
        ["--algos", "ppo", "sac", "--seeds", "0", "1", "--grid", "learning_rate:[1e-4, 3e-4]", "--params",
         "ppo.n_steps:64", "gamma:0.98", "-o", "/tmp/sw", "--max-episode-steps", "50"]
    )  # fmt: skip
    trials = sweep.build_trials(args, rest)
    assert [t.name for t in trials][:3] == [
        "ppo_learning_rate-0.0001_seed0",
        "ppo_learning_rate-0.0001_seed1",
        "ppo_learning_rate-0.0003_seed0",
    ]
    assert len(trials) == 8 and trials[-1].name == "sac_learning_rate-0.0003_seed1"
    ppo, sac = trials[0], trials[-1]
    assert ppo.label == "ppo learning_rate=0.0001" and ppo.params == (("learning_rate", "0.0001"),)
    assert list(ppo.argv) == [
        "--algo", "ppo", "--env", "CFSR/RandomReach-v0", "--seed", "0",
        "-f", "/tmp/sw/ppo_learning_rate-0.0001_seed0",
        "-params", "n_steps:64", "gamma:0.98", "learning_rate:0.0001", "--max-episode-steps", "50",
    ]  # fmt: skip
    assert "n_steps:64" not in sac.argv and "gamma:0.98" in sac.argv
    for argv, message in (
        (["--algos", "sac", "--params", "n_epochs:5"], "trial sac_seed0: -params: unknown hyperparameter(s)"),
        (["--algos", "ppo", "--params", "sac.tau:0.1"], "names algorithm 'sac', which is not in --algos ppo"),
        (["--grid", "gamma:0.9"], "--grid gamma: expected a non-empty list of values"),
        (["--seed", "3"], "--seed is set per trial by cfsr-sweep"),
        (["--hyperparams", "gamma:0.9"], "give hyperparameters with --params (every trial) or --grid"),
        (["--address", "auto"], "--address needs --backend ray"),
    ):
        a, r = sweep.build_parser().parse_known_args(argv)
        with pytest.raises(sweep.CLIError, match=message.replace("(", r"\(").replace(")", r"\)")):
            sweep.build_trials(a, r)


def test_sweep_of_two_trials_on_ray(ray_local, tmp_path, capsys):
    """PPO seeds 0 and 1, 256 steps each, as Ray tasks: both runs, their curves, the plot and the table."""
    out = tmp_path / "sweep"
    args = ["--algos", "ppo", "--seeds", "0", "1", "-n", "256", "-o", str(out), "--backend", "ray"]
    assert sweep.main([*args, "--no-progress", *TINY_PPO]) == 0
    rows = read_csv(out / "sweep.csv")
    assert [(r["trial"], r["status"], r["steps"]) for r in rows] == [
        ("ppo_seed0", "ok", "256"),
        ("ppo_seed1", "ok", "256"),
    ]
    for seed, row in enumerate(rows):
        run = out / f"ppo_seed{seed}" / "ppo" / "CFSR-RandomReach-v0_1"
        assert row["run_dir"] == str(run) and float(row["wall_s"]) > 0
        assert (run / "CFSR-RandomReach-v0.zip").is_file() and (run.parents[1] / "train.log").is_file()
        args_yml = yaml.load((run / "CFSR-RandomReach-v0" / "args.yml").read_text(), Loader=yaml.UnsafeLoader)
        assert args_yml["seed"] == seed and args_yml["gym_packages"] == ["cfsr_gym"]
        curve = read_csv(run / "reach_curve.csv")
        assert [int(r["timesteps"]) for r in curve] == [2, 130] and row["last_timesteps"] == "130.0"
    md = (out / "sweep.md").read_text()
    assert "![learning curves](learning_curves.png)" in md and "| steps trained | wall-clock (s) |" in md
    assert "| ppo_seed0 | ppo | 0 | — | 256 |" in md and "| ppo_seed1 | ppo | 1 | — | 256 |" in md
    assert "Failed trials" not in md and md.count("cfsr-train --algo ppo") == 2
    assert_png_drawn(out / "learning_curves.png")
    assert "2 trials on CFSR/RandomReach-v0 as Ray tasks" in capsys.readouterr().out
