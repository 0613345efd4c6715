"""The planner's NSGA-II on arrays (planners/ga.py) against pymoo's own NSGA2: the same populations and the
same planner actions, bit for bit."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from pymoo.algorithms.moo.nsga2 import NSGA2
from pymoo.core.termination import NoTermination

import cfsr_gym  # noqa: F401
from cfsr_gym.episode import run_episode
from planners.ga import ArrayNSGA2
from planners.nsga2 import NSGA2Planner
from planners.problem import StepProblem


def _step_problem(env_id: str, seed: int, steps: int):
    """A real planning step: the planner's problem after ``steps`` steps of its own episode."""
    env = gym.make(env_id)
    planner = NSGA2Planner(env, seed=seed)
    run_episode(env, planner, seed=seed, max_steps=steps)
    state = planner._state
    ctx = planner.context(env.unwrapped.sim.q.copy(), env.unwrapped.goal, state)
    problem = StepProblem(planner.evaluator, ctx)
    x0 = planner.initial_population(problem, state, np.random.default_rng(seed))
    env.close()
    return problem, x0


@pytest.mark.parametrize("env_id", ["CFSR/Reach-v0", "CFSR/RandomReachObstacle-v0"])
def test_array_generations_equal_pymoos(env_id):
    """Twelve generations from the same initial population and seed: every population and every optimum
    equal pymoo's NSGA2, including infeasible candidates (a cramped box makes some)."""
    problem, x0 = _step_problem(env_id, seed=4, steps=20)
    algo = NSGA2(pop_size=len(x0), sampling=x0, eliminate_duplicates=False, output=None)
    algo.setup(problem, termination=NoTermination(), seed=123, verbose=False)
    array = ArrayNSGA2(problem.evaluate_batch, problem.xl, problem.xu, x0, 123)
    for _ in range(12):
        algo.next()
        array.next()
        np.testing.assert_array_equal(array.pop.X, algo.pop.get("X"))
        np.testing.assert_array_equal(array.pop.F, algo.pop.get("F"))
        np.testing.assert_array_equal(array.pop.get("CV"), algo.pop.get("CV"))
        np.testing.assert_array_equal(array.opt.X, algo.opt.get("X"))
    assert len(array.pop) == len(x0)


def test_mostly_infeasible_population_ranks_like_pymoo():
    """A population where most candidates break a row (the box shifted so that x0 sits at a bound): the
    constraint-first tournament and the infeasible tail of the survival follow pymoo's order."""
    problem, x0 = _step_problem("CFSR/Reach-v0", seed=2, steps=5)

    def squeezed(X):
        F, G = problem.evaluate_batch(X)
        return F, np.c_[G, X[:, :1] - np.median(x0[:, 0])]  # about half violate the extra row

    class _P(type(problem)):
        pass

    algo_problem = _P(problem.evaluator, problem.ctx)
    algo_problem._evaluate = lambda X, out, *a, **k: out.update(zip(("F", "G"), squeezed(X)))
    algo_problem.n_ieq_constr += 1
    algo = NSGA2(pop_size=len(x0), sampling=x0, eliminate_duplicates=False, output=None)
    algo.setup(algo_problem, termination=NoTermination(), seed=7, verbose=False)
    array = ArrayNSGA2(squeezed, problem.xl, problem.xu, x0, 7)
    n_infeasible = []
    for _ in range(6):
        algo.next()
        array.next()
        np.testing.assert_array_equal(array.pop.X, algo.pop.get("X"))
        np.testing.assert_array_equal(array.opt.X, algo.opt.get("X"))
        n_infeasible.append(int((array.pop.CV > 0).sum()))
    assert n_infeasible[0] > 0  # the test exercised the infeasible paths


@pytest.mark.parametrize(
    "env_id,tracking", [("CFSR/Reach-v0", "DT"), ("CFSR/Reach-v0", "DCT"), ("CFSR/ReachBlocked-v0", "DT")]
)
def test_planner_actions_equal_with_either_engine(env_id, tracking):
    """The planner on the array loop sends exactly the actions it sends on pymoo's NSGA2."""
    actions = {}
    for engine in ("array", "pymoo"):
        env = gym.make(env_id, tracking=tracking)
        planner = NSGA2Planner(env, seed=1, engine=engine)
        run_episode(env, planner, seed=1, max_steps=25)
        actions[engine] = np.array([h.action for h in planner.history])
        env.close()
    np.testing.assert_array_equal(actions["array"], actions["pymoo"])


def test_unknown_engine_says_what_is_allowed():
    with pytest.raises(ValueError, match="engine must be one of"):
        NSGA2Planner(gym.make("CFSR/Reach-v0"), engine="fast")


def test_planner_config_is_the_planners_settings():
    """``NSGA2Planner(env, config=PlannerConfig(...))`` plans as the same keyword arguments do, and
    ``PlannerConfig.paper()`` is ``preset="paper"``: the paper's rows (no funnel, tool, limit, target or
    safety-rate rows), the same actions."""
    from planners.config import PAPER_PRESET, PlannerConfig

    paper = PlannerConfig.paper(seed=2)
    for name, value in PAPER_PRESET.items():
        assert getattr(paper, name) == value or getattr(paper, name) is value
    assert PlannerConfig().fuel_weight == 0.1 and PlannerConfig().align_funnel is not None
    runs = {}
    for label, kwargs in (
        ("config", {"config": paper}),
        ("keywords", {"preset": "paper", "seed": 2}),
        ("default", {"config": PlannerConfig(seed=2)}),
    ):
        env = gym.make("CFSR/ReachObstacle-v0")
        planner = NSGA2Planner(env, **kwargs)
        run_episode(env, planner, seed=0, max_steps=12)
        runs[label] = (np.array([h.action for h in planner.history]), planner.evaluator.constraint_names(
            planner._last_ctx))  # fmt: skip
        env.close()
    np.testing.assert_array_equal(runs["config"][0], runs["keywords"][0])
    assert runs["config"][1] == runs["keywords"][1]
    rows = set(runs["config"][1])
    assert not rows & {"funnel_tilt", "funnel_cone", "tool_clearance"}
    assert {"funnel_tilt", "funnel_cone"} <= set(runs["default"][1])
    assert not np.array_equal(runs["config"][0], runs["default"][0])
    with pytest.raises(ValueError, match="preset='paper' has no fuel_weight"):
        PlannerConfig.paper(fuel_weight=0.5)
    with pytest.raises(TypeError, match="unknown settings"):
        NSGA2Planner(gym.make("CFSR/Reach-v0"), popsize=10)
    with pytest.raises(dataclasses.FrozenInstanceError):
        paper.seed = 3  # type: ignore[misc]


def test_lean_operators_equal_pymoos_sbx_and_pm():
    """planners.ga's SBX and PM against pymoo's SBX._do / PM._do: the same offspring bit for bit and the
    generator left in the same state, with a fixed variable (xl == xu), parents outside the box and equal
    parents (no crossover there)."""
    from pymoo.operators.crossover.sbx import SBX
    from pymoo.operators.mutation.pm import PM

    from planners import ga

    class Box:
        def __init__(self, xl, xu):
            self.xl, self.xu, self.n_var = xl, xu, len(xl)

    rng = np.random.default_rng(0)
    for trial in range(30):
        n_var, n_mat = 12, 20
        xl = -rng.uniform(0.1, 2.0, n_var)
        xu = rng.uniform(0.1, 2.0, n_var)
        xl[3] = xu[3] = 0.25
        X = rng.uniform(1.2 * xl, 1.2 * xu, (2, n_mat, n_var))
        X[1, :3] = X[0, :3]
        box = Box(xl, xu)
        pairs = [
            ((ga._sbx, (X, xl, xu), 15), (SBX(eta=15, prob=0.9)._do, (box, X), None)),
            ((ga._pm, (X[0], xl, xu), 20), (PM(eta=20)._do, (box, X[0]), None)),
        ]
        if ga._ga is not None:  # the compiled element arithmetic (planners/_ext/ga.cpp), the same check
            pairs += [
                ((ga._sbx_compiled, (X, xl, xu), 15), pairs[0][1]),
                ((ga._pm_compiled, (X[0], xl, xu), 20), pairs[1][1]),
            ]
        for (mine, args, eta), (theirs, their_args, _) in pairs:
            ra, rb = np.random.default_rng(trial), np.random.default_rng(trial)
            with np.errstate(invalid="ignore"):  # pymoo's SBX powers negative bases it then masks out
                want = theirs(*their_args, random_state=rb)
            np.testing.assert_array_equal(mine(*args, ra, eta), want)
            assert ra.random() == rb.random()


def test_lean_crowding_equals_pymoos():
    """planners.ga's crowding distance against pymoo's "cd": fronts of 1-30 points with repeated values,
    duplicate points and constant objectives."""
    from pymoo.operators.survival.rank_and_crowding.metrics import get_crowding_function

    from planners import ga

    cd = get_crowding_function("cd")
    rng = np.random.default_rng(3)
    for n in list(range(1, 31)) * 3:
        F = rng.integers(0, 4, (n, 5)).astype(float) if n % 2 else rng.normal(size=(n, 5))
        F[:, 2] = 0.7  # a constant objective (pymoo's NaN norm)
        if n > 3:
            F[1] = F[0]  # a duplicate
        np.testing.assert_array_equal(ga._crowding_distance(F), cd.do(F, n_remove=0))
        if ga._ga is not None:
            np.testing.assert_array_equal(ga._crowding_compiled(F), cd.do(F, n_remove=0))
    if ga._ga is not None:  # infinite objectives (an inf gap over an inf range: NaN, then 0)
        F = rng.normal(size=(9, 5))
        F[2, 1], F[5, 3] = np.inf, -np.inf
        with np.errstate(invalid="ignore"):
            np.testing.assert_array_equal(ga._crowding_compiled(F), cd.do(F, n_remove=0))


def test_compiled_operators_are_built_with_the_compiled_loop():
    """planners._ga is built wherever the compiled inner loop is (the same compiler, pybind11 only)."""
    from cfsr_gym.simulation import fast_path_available
    from planners import ga

    if fast_path_available():
        assert ga._ga is not None


@pytest.mark.skipif(__import__("planners.ga").ga._ga is None, reason="planners._ga not built (no compiler)")
def test_compiled_tournament_equals_numpys_and_checks_sizes(monkeypatch):
    """The tournament's compiled comparisons against its numpy transcription: the same winners and the same
    tie draws (generator state) over populations with infeasible candidates, dominance and equal crowding;
    wrong sizes and out-of-range parents are refused with a message."""
    from planners import ga

    rng = np.random.default_rng(5)
    n, m = 40, 5
    for trial in range(20):
        algo = ArrayNSGA2(lambda X: (X[:, :5], X[:, :2]), np.zeros(8), np.ones(8), rng.random((n, 8)), trial)
        F = rng.integers(0, 3, (n, m)).astype(float)
        CV = np.where(rng.random(n) < 0.3, rng.integers(0, 3, n).astype(float), 0.0)
        algo.pop = ga.Candidates(rng.random((n, 8)), F, np.zeros((n, 1)), CV)
        algo._crowding = np.where(CV > 0, np.nan, rng.integers(0, 3, n).astype(float))
        state = algo.rs.bit_generator.state
        got = algo._tournament()
        after = algo.rs.random()
        algo.rs.bit_generator.state = state
        monkeypatch.setattr(ga, "_ga", None)
        np.testing.assert_array_equal(algo._tournament(), got)
        assert algo.rs.random() == after
        monkeypatch.undo()
    a = np.array([0, 1])
    with pytest.raises(ValueError, match="out of range"):
        ga._ga.tournament_picks(a, np.array([0, 9]), np.zeros(3), np.zeros((3, 2)), np.zeros(3))
    with pytest.raises(ValueError, match="sizes"):
        ga._ga.tournament_picks(a, a, np.zeros(3), np.zeros((4, 2)), np.zeros(3))
    with pytest.raises(ValueError, match="sbx_prepare"):
        ga._ga.sbx_prepare(np.zeros((3, 2, 2)), np.zeros(2), np.ones(2), np.zeros((2, 2)))
