"""Planner benchmark (the "## Planner" section of ``cfsr-bench``): planning cost per agent step.

:func:`planner_benchmark_lines` runs :class:`~planners.nsga2.NSGA2Planner` with its defaults on the first
``n_steps`` agent steps of ``CFSR/Reach-v0`` (DT, seed 0) and of ``CFSR/ReachObstacle-v0`` (mesh
distances), once warm-started (default) and once cold (uniform initial population), plus a warm DT row of
each later family (:data:`NEW_IDS`: blocked, client, random client, clutter), and reports

* planning time per step (mean, p95) and generations per step;
* candidate evaluations per second, end to end (``n_evals`` / planning time: NSGA-II, pymoo overhead,
  bookkeeping) and for the vectorised objective/constraint batch alone (one population of ``pop_size``
  evaluated by :meth:`~planners.problem.StepEvaluator.evaluate` at the episode's contexts);
* for the warm and the cold start, the same numbers side by side.

Speed is measured here, never asserted in tests.
"""

from __future__ import annotations

import copy
import time

import numpy as np

from cfsr_gym.episode import Recorder, Step, run_episode


class _Contexts(Recorder):
    """The planner's first ``n`` planning contexts: the configuration it planned from and its state."""

    def __init__(self, n: int) -> None:
        self.n, self.items, self.q = n, [], None

    def on_reset(self, env, obs, info) -> None:
        self.q, self.state = env.unwrapped.sim.q.copy(), None

    def on_step(self, env, step: Step) -> None:
        if len(self.items) < self.n:
            # the planner updates its state in place: keep the state this context was planned from
            self.items.append((self.q, copy.deepcopy(self.state)))
        self.state = copy.deepcopy(step.state)
        self.q = env.unwrapped.sim.q.copy()


def _episode(
    env_id: str, n_steps: int, warm_start: bool, tracking: str = "DT", engine: str = "array"
) -> dict:
    import gymnasium as gym

    import cfsr_gym  # noqa: F401  (registers the ids)
    from planners.nsga2 import NSGA2Planner
    from planners.problem import StepProblem

    env = gym.make(env_id, tracking=tracking)
    planner = NSGA2Planner(env, seed=0, warm_start=warm_start, engine=engine)
    recorder = _Contexts(20)
    run_episode(env, planner, seed=0, max_steps=n_steps, recorders=[recorder])
    hist = planner.history
    times = np.array([h.time_s for h in hist])
    evals = np.array([h.n_evals for h in hist])
    # Objective batch alone: one population at contexts of this episode (copied state, planner unchanged).
    rng = np.random.default_rng(0)
    batch_times = []
    goal = np.asarray(planner.scenario.grasp_point, float)
    for q, st in recorder.items:
        if st is None:  # the first step: the planner's state as its reset left it
            continue
        ctx = planner.context(q, goal, copy.deepcopy(st))
        prob = StepProblem(planner.evaluator, ctx)
        x = prob.xl + rng.random((planner.pop_size, len(prob.xl))) * (prob.xu - prob.xl)
        planner.evaluator.evaluate(ctx, x)  # warm caches
        t = time.perf_counter()
        reps = 20
        for _ in range(reps):
            planner.evaluator.evaluate(ctx, x)
        batch_times.append((time.perf_counter() - t) / reps)
    env.close()
    return {
        "steps": len(hist),
        "mean_ms": 1e3 * times.mean(),
        "p95_ms": 1e3 * np.percentile(times, 95),
        "gens": float(np.mean([h.n_gen for h in hist])),
        "evals_per_s": evals.sum() / times.sum(),
        "batch_us": 1e6 * float(np.median(batch_times)),
        "batch_evals_per_s": planner.pop_size / float(np.median(batch_times)),
        "pop": planner.pop_size,
        "max_gen": planner.n_gen,
    }


#: The task families after the paper's (warm DT rows; their budget is 50 ms per step, the paper's 33 ms).
NEW_IDS = ("CFSR/ReachBlocked-v0", "CFSR/ReachClient-v0", "CFSR/RandomReachClient-v0", "CFSR/ReachClutter-v0")


def engine_lines(n_steps: int, rounds: int = 2) -> list[str]:
    """The planner's NSGA-II on arrays against pymoo's own loop (the same actions, bit for bit), and both
    against one unwrapped env step, ``CFSR/Reach-v0`` DT warm, alternated ``rounds`` times in this process
    (best of each)."""
    import gymnasium as gym

    from cfsr_gym.bench import _run_env

    env = gym.make("CFSR/Reach-v0").unwrapped
    best = {"array": np.inf, "pymoo": np.inf, "env": np.inf}
    for _ in range(rounds):
        for engine in ("pymoo", "array"):
            best[engine] = min(
                best[engine], _episode("CFSR/Reach-v0", n_steps, True, engine=engine)["mean_ms"]
            )
        best["env"] = min(best["env"], 1e3 * _run_env(env, 500) / 500)
    env.close()
    ratio = {k: best[k] / best["env"] for k in ("pymoo", "array")}
    return [
        "NSGA-II engines (`CFSR/Reach-v0`, DT, warm, the same steps; best of "
        f"{rounds} alternated rounds, the env step timed in the same rounds):",
        "",
        "| engine | plan time mean | × one unwrapped env step |",
        "|---|---|---|",
        f"| `pymoo` (pymoo's `NSGA2.next`) | {best['pymoo']:.1f} ms | {ratio['pymoo']:.1f}× |",
        f"| `array` (default, `planners/ga.py`) | {best['array']:.1f} ms | {ratio['array']:.1f}× |",
        f"| one env step | {1e3 * best['env']:.0f} µs | 1× |",
        "",
        f"The array loop plans {best['pymoo'] / best['array']:.2f}× as fast as pymoo's, the same actions.",
        "",
    ]


def planner_benchmark_lines(n_steps: int) -> list[str]:
    """Markdown lines of the planner benchmark (see module docstring) over ``n_steps`` agent steps."""
    if n_steps < 1:
        raise ValueError(f"n_steps must be >= 1, got {n_steps}")
    rows = []
    for env_id in ("CFSR/Reach-v0", "CFSR/ReachObstacle-v0"):
        for tracking, warm in (("DT", True), ("DT", False), ("DCT", True)):
            rows.append((env_id, tracking, warm, _episode(env_id, n_steps, warm, tracking)))
    # the avoidance families: obstacles across the approach, the client's wing, clutter; starts up to 1.1 m
    for env_id in NEW_IDS:
        rows.append((env_id, "DT", True, _episode(env_id, n_steps, True)))
    r0 = rows[0][3]
    lines = [
        "## Planner",
        "",
        f"`NSGA2Planner` defaults (population {r0['pop']}, at most {r0['max_gen']} generations per step, "
        f"early stop), seed 0, the first {n_steps} agent steps of each env (fewer if it ends). "
        "End to end = candidate evaluations / planning time (NSGA-II's loop included); "
        "batch = one vectorised `StepEvaluator.evaluate` of a population alone.",
        "",
        "| env | tracking | start | steps | plan time mean | p95 | generations/step | evals/s end to end "
        "| batch of pop | evals/s batch |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for env_id, tracking, warm, r in rows:
        lines.append(
            f"| `{env_id}` | {tracking} | {'warm' if warm else 'cold'} | {r['steps']} "
            f"| {r['mean_ms']:.1f} ms "
            f"| {r['p95_ms']:.1f} ms | {r['gens']:.2f} | {r['evals_per_s']:,.0f} | {r['batch_us']:,.0f} µs "
            f"| {r['batch_evals_per_s']:,.0f} |"
        )
    lines.append("")
    return lines + engine_lines(n_steps)


__all__ = ["planner_benchmark_lines"]


def main(argv: list[str] | None = None) -> int:
    """The core benchmarks of :mod:`cfsr_gym.bench` plus this planner section (the installed ``cfsr-bench`` is
    :func:`training.bench.main`, which adds PPO's section too)."""
    from cfsr_gym.bench import main as core_main

    return core_main(argv, planner_section=planner_benchmark_lines)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
