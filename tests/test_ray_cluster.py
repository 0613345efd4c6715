"""The README's cluster commands, run as written on one node: a token made by ``ray get-auth-token
--generate``, ``ray start --head`` with it, ``cfsr-evaluate --backend ray --address HOST:PORT``, whose CSV
equals the process pool's but for the timings, and ``ray stop``.

Its own module (after test_ray.py): ``ray stop`` ends every Ray process of the machine, so no Ray instance of
another test may be up while it runs.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import read_csv
from test_ray import EVAL, without_timing

from training import evaluate as ev


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _ray_cli() -> str:
    exe = Path(sys.executable).with_name("ray")
    return str(exe) if exe.is_file() else (shutil.which("ray") or "ray")


def test_readme_cluster_commands_with_a_token(tmp_path):
    pytest.importorskip("ray")
    ray = _ray_cli()
    # `ray get-auth-token --generate` writes ~/.ray/auth_token: a HOME of its own keeps the user's untouched
    home = tmp_path / "home"
    home.mkdir()
    gen = subprocess.run(
        [ray, "get-auth-token", "--generate"],
        env={**os.environ, "HOME": str(home)},
        capture_output=True,
        text=True,
        timeout=120,
    )
    token = home / ".ray" / "auth_token"
    assert gen.returncode == 0 and token.is_file() and len(token.read_text().strip()) >= 32, gen.stderr
    # every node (and every driver) reads the same token through RAY_AUTH_TOKEN_PATH
    env = {**os.environ, "RAY_AUTH_TOKEN_PATH": str(token)}
    env.pop("RAY_ADDRESS", None)
    port = _free_port()
    start = [ray, "start", "--head", "--port", str(port), "--node-ip-address", "127.0.0.1"]
    start += ["--num-cpus", "2", "--include-dashboard=false", "--disable-usage-stats"]
    res = subprocess.run(start, env=env, capture_output=True, text=True, timeout=180)
    try:
        assert res.returncode == 0, res.stdout + res.stderr
        cmd = [sys.executable, "-m", "training.evaluate", *EVAL, "--workers", "2", "--backend", "ray"]
        cmd += ["--address", f"127.0.0.1:{port}", "-o", str(tmp_path / "cluster")]
        run = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=400)
        assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
        assert "as Ray tasks (2 CPUs in the cluster" in run.stdout
    finally:
        subprocess.run([ray, "stop", "--force"], env=env, capture_output=True, timeout=120)
    assert ev.main([*EVAL, "--workers", "2", "-o", str(tmp_path / "pool")]) == 0
    on_cluster, pool = (read_csv(tmp_path / d / "episodes.csv") for d in ("cluster", "pool"))
    assert len(pool) == 4 and without_timing(on_cluster) == without_timing(pool)
