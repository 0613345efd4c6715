"""Benchmarks of the core: per-call costs and env throughput (``cfsr-bench``, which
:func:`training.bench.main` runs with the planner's and PPO's sections added; ``python -m cfsr_gym.bench``
runs the core sections alone).

Prints a Markdown report; ``--output BENCHMARKS.md`` writes it with the command that made it. Speed is
measured here, never asserted in tests.
"""

from __future__ import annotations

import argparse
import math
import platform
import sys
import time
from collections.abc import Callable
from contextlib import contextmanager
from copy import deepcopy

import numpy as np


def _per_call(fn: Callable[[], object], min_time: float = 0.3, repeat: int = 3) -> float:
    """Best-of-``repeat`` mean seconds per call of ``fn``."""
    n = 1
    while True:
        t = time.perf_counter()
        for _ in range(n):
            fn()
        el = time.perf_counter() - t
        if el > min_time / 5 or n > 1e6:
            break
        n *= 4
    best = el / n
    for _ in range(repeat - 1):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t) / n)
    return best


def _fmt_us(s: float) -> str:
    return f"{s * 1e6:,.1f} µs"


def bench_core(lines: list[str]) -> None:
    import pinocchio as pin

    from cfsr_gym.collision import CollisionScene, SphereObstacle
    from cfsr_gym.dynamics import RobotModel
    from cfsr_gym.kinematics import BatchKinematics
    from cfsr_gym.params import ScenarioParams

    robot = RobotModel()
    q = ScenarioParams().q0 + np.r_[np.zeros(6), 0.1 * np.ones(6)]
    v = np.full(12, 0.05)
    tau = np.zeros(12)
    m, d = robot.model, robot.data

    def fk_jac():
        pin.framesForwardKinematics(m, d, q)
        pin.computeFrameJacobian(m, d, q, robot.ee_frame, pin.LOCAL_WORLD_ALIGNED)

    bk = BatchKinematics(robot)
    qs = np.tile(q, (1000, 1)) + np.random.default_rng(0).normal(0, 0.05, (1000, 12))

    def batched():
        fk = bk.forward(qs)
        bk.ee_jacobian(qs, fk)

    obs, build = [SphereObstacle((0.56, 0.13, 0.6), 0.02, "obstacle0")], CollisionScene.from_robot
    scene = CollisionScene.from_robot(robot, obstacles=obs)
    scene.update(robot.body_placements(q))
    py_scene = deepcopy(scene)
    py_scene._compiled = None  # the Python path of the same queries (coal's bindings, pair by pair)
    rows = [
        ("Pinocchio FK + EE Jacobian (single)", _per_call(fk_jac)),
        ("Batched FK + EE Jacobian, per configuration (N=1000)", _per_call(batched) / 1000),
        ("ABA (`pin.aba`)", _per_call(lambda: pin.aba(m, d, q, v, tau))),
        ("CRBA (`pin.crba`)", _per_call(lambda: pin.crba(m, d, q))),
        ("One RK4 step (4 × ABA + Python)", _per_call(lambda: robot.rk4_step(q, v, tau, 0.01))),
        ("Collision query (`scene.check`, 6 bodies × target + 1 obstacle)", _per_call(scene.check)),
        (
            "Distance query (`scene.distances`, broad phase + exact within d_sphere; compiled, coal)",
            _per_call(scene.distances),
        ),
        ("&nbsp;&nbsp;the same, Python path (coal's bindings pair by pair)", _per_call(py_scene.distances)),
        ("Self distances (`scene.self_distances`; compiled, coal)", _per_call(scene.self_distances)),
        ("&nbsp;&nbsp;the same, Python path", _per_call(py_scene.self_distances)),
        ("Scene update from placements", _per_call(lambda: scene.update(robot.body_placements(q)))),
        ("Scene deep copy (a planning view's; meshes and BVHs shared)", _per_call(lambda: deepcopy(scene))),
        ("Scene built anew (meshes and BVHs)", _per_call(lambda: build(robot, obstacles=obs))),
    ]
    lines += ["## Core per-call cost", "", "| operation | time per call |", "|---|---|"]
    lines += [f"| {name} | {_fmt_us(t)} |" for name, t in rows]
    lines.append("")


@contextmanager
def _timed(obj, attr: str, acc: dict, key: str):
    orig = getattr(obj, attr)

    def wrapper(*a, **k):
        t = time.perf_counter()
        try:
            return orig(*a, **k)
        finally:
            acc[key] = acc.get(key, 0.0) + time.perf_counter() - t

    setattr(obj, attr, wrapper)
    try:
        yield
    finally:
        setattr(obj, attr, orig)


def _run_env(env, n: int, seed: int = 0, warmup: int | None = None) -> float:
    """Seconds for ``n`` random-action steps, after ``warmup`` untimed ones (default n/10, at most 200).

    Not an episode loop (those run through :func:`cfsr_gym.episode.run_episode`): a throughput count of bare
    ``env.step`` calls across episode ends (reset where one ends), the actions drawn beforehand, nothing
    recorded, so the number is the env's alone; the MuJoCo anchor runs the same loop."""
    rng = np.random.default_rng(seed)
    dim = env.action_space.shape[0]
    actions = rng.uniform(-1, 1, (n, dim)).astype(np.float32) * 0.3
    env.reset(seed=seed)
    for k in range(min(n // 10, 200) if warmup is None else warmup):
        _, _, term, trunc, _ = env.step(actions[k % n])
        if term or trunc:
            env.reset()
    env.reset(seed=seed)
    t = time.perf_counter()
    for k in range(n):
        _, _, term, trunc, _ = env.step(actions[k])
        if term or trunc:
            env.reset()
    return time.perf_counter() - t


def bench_env(lines: list[str], n_steps: int) -> None:
    import gymnasium as gym

    import cfsr_gym  # noqa: F401

    lines += [
        "## Environment throughput",
        "",
        f"Random actions (scaled by 0.3), {n_steps} steps after {min(n_steps // 10, 200)} untimed ones, "
        "agent step 0.1 s, inner step 0.01 s.",
        "",
        "| env | steps/s | simulated s per wall s |",
        "|---|---|---|",
    ]
    step_us: dict[str, float] = {}
    for env_id in cfsr_gym.ENV_IDS:
        for tracking in ("DT", "DCT"):
            for wrapped in (False, True):
                if wrapped and tracking == "DCT":
                    continue
                env = gym.make(env_id, tracking=tracking)
                target = env if wrapped else env.unwrapped
                el = _run_env(target, n_steps)
                sps = n_steps / el
                label = f"`{env_id}` ({'gym.make' if wrapped else 'unwrapped'}, {tracking})"
                lines.append(f"| {label} | {sps:,.0f} | {sps * env.unwrapped.dt:,.0f} |")
                if env_id == "CFSR/Reach-v0" and not wrapped:
                    step_us[tracking] = 1e6 / sps
    # what the controller-rate keep-out check (the default) costs: the same env with it off, the two
    # alternated three times (best of each), as this host's load drifts within a run
    pair = {k: gym.make("CFSR/RandomReachObstacle-v0", inner_clearance=k).unwrapped for k in (True, False)}
    best = {True: math.inf, False: math.inf}
    for _round in range(3):
        for k, env in pair.items():
            best[k] = min(best[k], _run_env(env, n_steps))
    step_us["inner"], step_us["agent"] = 1e6 * best[True] / n_steps, 1e6 * best[False] / n_steps
    for k in (True, False):
        sps = n_steps / best[k]
        lines.append(
            f"| `CFSR/RandomReachObstacle-v0` (unwrapped, DT, inner_clearance={k}, best of 3 alternated) "
            f"| {sps:,.0f} | {sps * pair[k].dt:,.0f} |"
        )
    lines.append("")
    lines.append(
        f"`CFSR/Reach-v0` unwrapped: a DCT step costs **{step_us['DCT'] / step_us['DT']:.2f}×** a DT step "
        f"({step_us['DCT']:,.0f} vs {step_us['DT']:,.0f} µs). `CFSR/RandomReachObstacle-v0` unwrapped DT: "
        f"the controller-rate keep-out check (the default) costs "
        f"**{step_us['inner'] / step_us['agent']:.2f}×** the agent-step check "
        f"({step_us['inner']:,.0f} vs {step_us['agent']:,.0f} µs)."
    )
    _breakdown(lines, n_steps)
    _anchor(lines, n_steps)
    lines.append("")


class _TimedProxy:
    """Forwards to ``obj``; times the calls of its method ``name`` into ``acc[key]``."""

    def __init__(self, obj, name: str, acc: dict, key: str) -> None:
        self._obj, self._name, self._acc, self._key = obj, name, acc, key

    def __getattr__(self, attr):
        val = getattr(self._obj, attr)
        if attr != self._name:
            return val
        acc, key = self._acc, self._key

        def timed(*a, **k):
            t = time.perf_counter()
            try:
                return val(*a, **k)
            finally:
                acc[key] = acc.get(key, 0.0) + time.perf_counter() - t

        return timed


def _breakdown(lines: list[str], n_steps: int) -> None:
    """Per-step cost of the parts of an env step (``CFSR/Reach-v0``, unwrapped, DT)."""
    import gymnasium as gym

    env = gym.make("CFSR/Reach-v0").unwrapped
    acc: dict[str, float] = {}
    sim = env.sim
    scene_cls = env.scene.__class__
    compiled = sim._fast is not None
    if compiled:
        sim._fast = _TimedProxy(sim._fast, "step", acc, "compiled")
    with (
        _timed(sim, "step", acc, "sim"),
        _timed(env, "_update_geometry", acc, "geometry"),
        _timed(scene_cls, "check", acc, "check"),
        _timed(scene_cls, "distances", acc, "distances"),
        _timed(scene_cls, "self_distances", acc, "self"),
        _timed(env, "_get_obs", acc, "observation"),
    ):
        total = _run_env(env, n_steps, warmup=0)
    if compiled:
        sim._fast = sim._fast._obj
        # the floor of the compiled call: Pinocchio's own calls of one agent step (per inner step 4 ABA on
        # the plant for RK4, CRBA and 2 RNEA on the nominal model for the controller), nothing else
        reps = 2000
        acc["floor"] = sim._fast.time_calls(sim.q, sim.v, reps) / reps * sim.n_inner * n_steps

    def us(key: str) -> str:
        return f"{acc.get(key, 0.0) / n_steps * 1e6:,.0f}"

    path = "compiled inner loop" if compiled else "Python inner loop (the compiled one is not built)"
    rows = [
        (f"closed loop `ClosedLoop.step` ({path})", us("sim")),
        ("&nbsp;&nbsp;of which the compiled call `FastLoop.step`", us("compiled")),
        (
            "&nbsp;&nbsp;&nbsp;&nbsp;of which Pinocchio's calls alone (per inner step 4 ABA + CRBA + 2 RNEA)",
            us("floor") if compiled else "—",
        ),
        ("geometry `_update_geometry` (FK, EE Jacobian, the scene's queries)", us("geometry")),
        ("&nbsp;&nbsp;of which collision check", us("check")),
        ("&nbsp;&nbsp;of which body-object distances", us("distances")),
        ("&nbsp;&nbsp;of which self distances", us("self")),
        ("observation", us("observation")),
    ]
    other = total - acc.get("sim", 0.0) - acc.get("geometry", 0.0) - acc.get("observation", 0.0)
    lines += [
        "",
        "Per-step cost breakdown (`CFSR/Reach-v0`, unwrapped, DT):",
        "",
        "| part | µs per env step |",
    ]
    lines.append("|---|---|")
    lines += [f"| {name} | {val} |" for name, val in rows]
    lines.append(f"| rest (reward, info, action check, bookkeeping) | {other / n_steps * 1e6:,.0f} |")
    lines.append(f"| **total** | {total / n_steps * 1e6:,.0f} |")


def _anchor(lines: list[str], n_steps: int, rounds: int = 3) -> None:
    """Reacher-v5 against CFSR/Reach-v0 (unwrapped, DT), alternating ``rounds`` times in this process.

    On a loaded machine a single run of either is noisy; alternating them exposes both to the same load,
    and each one's best round is compared (the rounds are printed too).
    """
    import gymnasium as gym

    try:
        anchor = gym.make("Reacher-v5").unwrapped
    except Exception as exc:  # mujoco missing
        lines.append(
            f"\nAnchor `Reacher-v5` not run: {type(exc).__name__}: {exc} (pip install 'cfsr-gym[bench]')."
        )
        return
    env = gym.make("CFSR/Reach-v0").unwrapped
    n_anchor = 4 * n_steps
    cfsr, mj = [], []
    for _ in range(rounds):
        cfsr.append(n_steps / _run_env(env, n_steps) * env.dt)
        mj.append(n_anchor / _run_env(anchor, n_anchor) * anchor.dt)
    best_c, best_m = max(cfsr), max(mj)
    per_round = ", ".join(f"{c / m:.2f}" for c, m in zip(cfsr, mj))
    lines.append("")
    lines.append(
        f"Anchor: Gymnasium MuJoCo `Reacher-v5` unwrapped, same loop, alternated {rounds} times with "
        f"`CFSR/Reach-v0` unwrapped DT ({n_anchor} and {n_steps} steps a round): best "
        f"**{best_m / anchor.dt:,.0f} steps/s** ({best_m:,.0f} simulated s per wall s, dt = {anchor.dt} s) "
        "against "
        f"{best_c / env.dt:,.0f} steps/s ({best_c:,.0f} simulated s per wall s); `CFSR/Reach-v0` runs "
        f"**{best_c / best_m:.2f}×** Reacher's simulated seconds per wall second (per round: {per_round})."
    )


def _run_vec(venv, n: int, seed: int = 0) -> float:
    """Seconds for ``n`` steps of a vector env (either API: Gymnasium's or SB3's VecEnv)."""
    rng = np.random.default_rng(seed)
    num = venv.num_envs
    actions = rng.uniform(-0.3, 0.3, (n, num, 12)).astype(np.float32)
    venv.reset()
    t = time.perf_counter()
    for k in range(n):
        venv.step(actions[k])  # both APIs auto-reset finished envs
    return time.perf_counter() - t


def _reacher_rate(n: int, rounds: int = 2) -> tuple[float, float] | None:
    """(simulated seconds per wall second, dt) of one unwrapped Gymnasium MuJoCo ``Reacher-v5`` (best of
    ``rounds``), or None where MuJoCo's envs are not installed."""
    import gymnasium as gym

    try:
        anchor = gym.make("Reacher-v5").unwrapped
    except Exception:  # mujoco missing
        return None
    return max(n / _run_env(anchor, n) * anchor.dt for _ in range(rounds)), anchor.dt


def bench_vec(lines: list[str], n_steps: int, sizes: tuple[int, ...] = (1, 2, 4, 8, 16)) -> None:
    """Total env steps/s of the native vector env (``vector_entry_point``, threads), ``gym.make_vec(...,
    "async")`` and SB3's ``SubprocVecEnv`` for N copies, against one unwrapped Reacher-v5 measured in the same
    section (PPO's end-to-end training steps/s with each: :mod:`training.bench`)."""
    import os

    import gymnasium as gym
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    import cfsr_gym  # noqa: F401

    env_id = "CFSR/RandomReach-v0"
    dt = gym.spec(env_id).make().unwrapped.dt
    lines += [
        "## Vectorised envs",
        "",
        f"`{env_id}`, {n_steps} vector steps, total env steps/s over all copies; `async` and `SubprocVecEnv` "
        "run one process per copy, the native env (`cfsr_gym.envs.vector`) one process with "
        f"min(N, {os.cpu_count()} cores) threads. Last column: the native env's simulated seconds per wall "
        "second over one unwrapped Reacher-v5's, measured in this section (before and after the table, "
        "best).",
        "",
        '| N | native `vectorization_mode="vector_entry_point"` | `gym.make_vec(..., "async")` '
        "| SB3 `SubprocVecEnv` | native ÷ Reacher-v5 |",
        "|---|---|---|---|---|",
    ]
    reacher = [_reacher_rate(4 * n_steps)]
    rows = []
    for n in sizes:
        rates = []
        for make in (
            lambda n=n: gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point"),
            lambda n=n: gym.make_vec(env_id, num_envs=n, vectorization_mode="async"),
            lambda n=n: make_vec_env(f"cfsr_gym:{env_id}", n_envs=n, vec_env_cls=SubprocVecEnv),
        ):
            venv = make()
            rates.append(n * n_steps / _run_vec(venv, n_steps))
            venv.close()
        rows.append((n, rates))
    reacher.append(_reacher_rate(4 * n_steps))
    best = max((r for r in reacher if r is not None), default=None)
    for n, (native, aio, sub) in rows:
        ratio = f"{native * dt / best[0]:.2f}×" if best else "(no MuJoCo)"
        lines.append(f"| {n} | {native:,.0f} | {aio:,.0f} | {sub:,.0f} | {ratio} |")
    if best:
        rate, anchor_dt = best
        lines += [
            "",
            f"Reacher-v5 (unwrapped, one env): {rate / anchor_dt:,.0f} steps/s, {rate:,.0f} sim. s/wall s.",
        ]
    lines.append("")


def bench_geometry(lines: list[str], n_steps: int) -> None:
    """Collision geometry as the URDF declares it (exact primitives) against meshes everywhere."""
    import gymnasium as gym

    import cfsr_gym  # noqa: F401
    from cfsr_gym.collision import CollisionScene, SphereObstacle
    from cfsr_gym.dynamics import RobotModel
    from cfsr_gym.params import ScenarioParams

    q = ScenarioParams().q0 + np.r_[np.zeros(6), 0.1 * np.ones(6)]
    obstacle = SphereObstacle((0.56, 0.13, 0.6), 0.02, "obstacle0")
    cols = {}
    for mode in ("urdf", "mesh"):
        robot = RobotModel(collision_geometry=mode)
        scene = CollisionScene.from_robot(robot, obstacles=[obstacle])
        scene.update(robot.body_placements(q))
        env = gym.make("CFSR/ReachObstacle-v0", collision_geometry=mode).unwrapped
        sps = n_steps / _run_env(env, n_steps)
        cols[mode] = (
            _fmt_us(_per_call(scene.check)),
            _fmt_us(_per_call(scene.distances)),
            _fmt_us(_per_call(scene.self_distances)),
            f"{sps:,.0f}",
        )
    names = (
        "collision query (`scene.check`)",
        "body-object distances (`scene.distances`)",
        "self distances (`scene.self_distances`)",
        "`CFSR/ReachObstacle-v0` env steps/s (unwrapped, DT)",
    )
    lines += [
        "## Collision geometry: primitives vs meshes",
        "",
        '`collision_geometry="urdf"` (the default: the shipped robot\'s box and cylinders as exact '
        'primitives, coal\'s distances compiled) against `"mesh"` (every body, the target and the obstacle '
        "tessellated, fcl BVHs), "
        "paper obstacle, the same configuration.",
        "",
        '| operation | `"urdf"` (primitives) | `"mesh"` |',
        "|---|---|---|",
    ]
    rows = zip(names, cols["urdf"], cols["mesh"], strict=True)
    lines += [f"| {n} | {a} | {b} |" for n, a, b in rows]
    lines.append("")


def main(
    argv: list[str] | None = None,
    planner_section: Callable[[int], list[str]] | None = None,
    ppo_section: Callable[[], list[str]] | None = None,
) -> int:
    """``cfsr-bench``. The core knows neither the planner nor the trainer: ``planner_section(n_steps)``
    (:mod:`planners.bench`) and ``ppo_section()`` (:mod:`training.bench`; the installed ``cfsr-bench`` is
    :func:`training.bench.main`, which gives both) add their sections; without them there are none."""
    parser = argparse.ArgumentParser(prog="cfsr-bench", description=__doc__.splitlines()[0])
    parser.add_argument("--env-steps", type=int, default=2000, help="env steps per throughput run")
    parser.add_argument("--planner-steps", type=int, default=60, help="planner steps to time")
    parser.add_argument("--skip-planner", action="store_true")
    parser.add_argument("--skip-vec", action="store_true", help="skip the vectorised-env and PPO sections")
    parser.add_argument("--output", "-o", help="write the report (Markdown) to this file")
    parser.add_argument(
        "--only",
        choices=("core", "env", "geometry", "vec", "ppo", "planner"),
        help="run one section only (for a quick look; BENCHMARKS.md is the full run)",
    )
    args = parser.parse_args(argv)
    if args.env_steps < 10 or args.planner_steps < 1:
        parser.error("--env-steps must be >= 10 and --planner-steps >= 1")
    import pinocchio

    cmd = "cfsr-bench " + " ".join(argv if argv is not None else sys.argv[1:])
    lines = [
        "# Benchmarks",
        "",
        f"Command: `{cmd.strip()}`  ",
        f"Machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}, "
        f"Pinocchio {pinocchio.__version__}, numpy {np.__version__}; single process.",
        "",
    ]
    sections = {
        "core": lambda: bench_core(lines),
        "env": lambda: bench_env(lines, args.env_steps),
        "geometry": lambda: bench_geometry(lines, max(args.env_steps // 4, 10)),
        "vec": lambda: bench_vec(lines, max(args.env_steps // 4, 10)),
    }
    if ppo_section is not None:
        sections["ppo"] = lambda: lines.extend(ppo_section())
    if planner_section is not None:
        sections["planner"] = lambda: lines.extend(planner_section(args.planner_steps))
    skip = {"vec", "ppo"} if args.skip_vec else set()
    skip |= {"planner"} if args.skip_planner else set()
    for name, run in sections.items():
        if (args.only is None and name not in skip) or args.only == name:
            run()
    text = "\n".join(lines) + "\n"
    print(text)
    if args.output:
        with open(args.output, "w") as fh:
            fh.write(text)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
