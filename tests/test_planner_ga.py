"""The planner's NSGA-II on arrays (planners/ga.py) against pymoo's own NSGA2: the same populations and the
same planner actions, bit for bit."""

from __future__ import annotations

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
