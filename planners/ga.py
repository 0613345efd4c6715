"""pymoo's NSGA-II generation on plain arrays: the planner's loop without pymoo's per-individual objects.

:class:`ArrayNSGA2` runs the generation of ``pymoo.algorithms.moo.nsga2.NSGA2`` (binary tournament on
feasibility, dominance and crowding; SBX η 15, p 0.9; polynomial mutation η 20, p 0.9; rank-and-crowding
survival with infeasible candidates ranked by summed violation) on ``(pop, n_var)`` arrays. It calls pymoo's
own array-level pieces (``NonDominatedSorting``, ``randomized_argsort``) and runs SBX, PM, the binary
tournament and the crowding distance as element-for-element transcriptions of pymoo's (``SBX._do``,
``PM._do``, ``binary_tournament``, ``calc_crowding_distance``) without their per-call parameter objects,
bound tiling and per-tournament Python (each checked bit for bit against pymoo's, generator state
included). It draws its random numbers from the same ``numpy.random.Generator`` stream, in the same order,
as ``NSGA2.setup(seed=...)`` + ``next()``, so for the same problem and seed it produces the same
population, bit for bit (``tests/test_planner_ga.py`` checks this against ``NSGA2`` itself, and the
planner's actions against the planner run on ``NSGA2``). What it leaves out is most of what made a planning
step cost 30× an env step: ``Population``/``Individual`` objects, attribute look-ups per candidate and the
``Evaluator``/``Problem`` wrappers (the measurement is in BENCHMARKS.md).

The element arithmetic of SBX, PM, the crowding distance and the tournament's comparisons also runs
compiled (``planners._ga``, planners/_ext/ga.cpp) where it is built: the random draws, the powers and the
sums over objectives stay numpy's, so the compiled and numpy paths give the same populations bit for bit
(both are checked against pymoo's); a planning step on Reach-v0 takes ~20 % less time with it.

It is written for this configuration only (the defaults of pymoo 0.6's ``NSGA2`` with an array sampling,
``eliminate_duplicates=False`` and no repair); :data:`PYMOO_VERSIONS` names the pymoo releases it was
checked against, and the planner falls back to pymoo's own loop on any other (``engine="pymoo"``).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from pymoo.util.nds.non_dominated_sorting import NonDominatedSorting
from pymoo.util.randomized_argsort import randomized_argsort

try:  # the operators' element arithmetic compiled (planners/_ext/ga.cpp); numpy's below otherwise
    import planners._ga as _ga
except ImportError:  # not built (no compiler): the numpy transcriptions, the same numbers
    _ga = None

#: NSGA2's operator settings (pymoo 0.6's defaults: ``SBX(eta=15, prob=0.9)``, ``PM(eta=20)``, applied with
#: probability 0.9 per mating and per offspring in :meth:`ArrayNSGA2._mate`).
SBX_ETA, PM_ETA = 15.0, 20.0
#: pymoo's sorting (stateless; one for every loop).
_NDS = NonDominatedSorting()

#: pymoo releases whose NSGA-II generation :class:`ArrayNSGA2` reproduces (tested).
PYMOO_VERSIONS = ("0.6.2",)


class Candidates:
    """A population as arrays (X, F, G, CV), with pymoo's ``get`` for the keys the planner reads."""

    __slots__ = ("X", "F", "G", "CV")

    def __init__(self, X: np.ndarray, F: np.ndarray, G: np.ndarray, CV: np.ndarray) -> None:
        self.X, self.F, self.G, self.CV = X, F, G, CV

    def __len__(self) -> int:
        return len(self.X)

    def take(self, idx) -> Candidates:
        return Candidates(self.X[idx], self.F[idx], self.G[idx], self.CV[idx])

    def get(self, *keys: str):
        """``X``, ``F``, ``G`` or ``CV`` (an (n, 1) column, as pymoo's)."""
        vals = [self.CV[:, None] if k == "CV" else getattr(self, k) for k in keys]
        return vals[0] if len(vals) == 1 else tuple(vals)


class _Bounds:
    """What pymoo's SBX/PM read from a problem: ``xl``, ``xu``, ``n_var``."""

    def __init__(self, xl: np.ndarray, xu: np.ndarray) -> None:
        self.xl, self.xu, self.n_var = xl, xu, len(xl)


def _sbx(X: np.ndarray, xl: np.ndarray, xu: np.ndarray, rs: np.random.Generator, eta: float) -> np.ndarray:
    """pymoo 0.6.2's ``SBX(eta=eta)._do`` (prob_var 0.5, prob_exch 1, prob_bin 0.5; ``cross_sbx``) on
    ``X`` (2, n_matings, n_var): the same draws in the same order and the same arithmetic per element, without
    the per-call parameter objects, bound tiling and repair wrappers (the offspring X, bit for bit)."""
    _, n_matings, n_var = X.shape
    rs.random((n_matings, 1))  # SBX._do's exchange draw; prob_exch = 1 never zeroes prob_bin
    cross = rs.random((n_matings, n_var)) < 0.5
    cross[np.abs(X[0] - X[1]) <= 1.0e-14] = False
    cross[:, xl == xu] = False
    p1, p2 = X[0][cross], X[1][cross]
    sm = p1 < p2
    y1, y2 = np.where(sm, p1, p2), np.where(sm, p2, p1)
    cols = np.nonzero(cross)[1]
    lo, hi = xl[cols], xu[cols]
    rand = rs.random(len(p1))
    e1, inv = eta + 1.0, 1.0 / (eta + 1.0)

    def betaq(beta):
        alpha = 2.0 - np.power(beta, -e1)
        lim = 1.0 / alpha
        # cross_sbx's two masked assignments onto zeros (neither mask holds where lim is NaN); the branch
        # not taken may be NaN (a negative base), as in cross_sbx, which computes both on every element
        with np.errstate(invalid="ignore"):
            return np.where(
                rand <= lim,
                np.power(rand * alpha, inv),
                np.where(rand > lim, np.power(1.0 / (2.0 - rand * alpha), inv), 0.0),
            )

    delta = y2 - y1
    c1 = 0.5 * ((y1 + y2) - betaq(1.0 + (2.0 * (y1 - lo) / delta)) * delta)
    c2 = 0.5 * ((y1 + y2) + betaq(1.0 + (2.0 * (hi - y2) / delta)) * delta)
    child1, child2 = np.where(sm, c1, c2), np.where(sm, c2, c1)
    b = np.bitwise_xor(rs.random(len(p1)) < 0.5, p1 > p2)
    Q = np.copy(X)
    Q[0, cross] = np.where(b, child2, child1)
    Q[1, cross] = np.where(b, child1, child2)
    return np.clip(Q, xl, xu)  # repair_clamp of each offspring row (xl <= xu)


def _sbx_compiled(
    X: np.ndarray, xl: np.ndarray, xu: np.ndarray, rs: np.random.Generator, eta: float
) -> np.ndarray:
    """:func:`_sbx` with its element arithmetic compiled (``planners._ga``): the same draws in the same
    order, the same powers (numpy's), the same offspring bit for bit."""
    n_matings, n_var = X.shape[1:]
    rs.random((n_matings, 1))  # the exchange draw
    cross, B = _ga.sbx_prepare(X, xl, xu, rs.random((n_matings, n_var)))
    rand = rs.random(B.shape[1])
    P = np.power(B, -(eta + 1.0))
    U, V = _ga.sbx_bases(P, rand)
    inv = 1.0 / (eta + 1.0)
    with np.errstate(invalid="ignore"):  # the branch not taken may be NaN, as in _sbx
        PU, PV = np.power(U, inv), np.power(V, inv)
    return _ga.sbx_finish(X, xl, xu, cross, P, rand, PU, PV, rs.random(B.shape[1]))


def _pm_compiled(
    X: np.ndarray, xl: np.ndarray, xu: np.ndarray, rs: np.random.Generator, eta: float
) -> np.ndarray:
    """:func:`_pm` with its element arithmetic compiled (``planners._ga``): the same draws, powers and
    mutated X, bit for bit."""
    n, n_var = X.shape
    mut, A = _ga.pm_prepare(X, xl, xu, rs.random((n, n_var)), min(0.5, 1 / n_var))
    rand = rs.random(A.shape[1])
    with np.errstate(invalid="ignore"):
        PB = np.power(_ga.pm_bases(np.power(A, eta + 1.0), rand), 1.0 / (eta + 1.0))
    return _ga.pm_finish(X, xl, xu, mut, rand, PB)


def _pm(X: np.ndarray, xl: np.ndarray, xu: np.ndarray, rs: np.random.Generator, eta: float) -> np.ndarray:
    """pymoo 0.6.2's ``PM(eta=eta)._do`` (``mut_pm``, prob_var min(0.5, 1 / n_var), not at least once) on
    ``X`` (n, n_var): the same draws, order and element arithmetic (the mutated X, bit for bit)."""
    n, n_var = X.shape
    mut = rs.random((n, n_var)) < min(0.5, 1 / n_var)
    mut[:, xl == xu] = False
    Xp = np.array(X, dtype=float)
    cols = np.nonzero(mut)[1]
    lo, span = xl[cols], xu[cols] - xl[cols]
    hi = xu[cols]
    x = Xp[mut]
    delta1, delta2 = (x - lo) / span, (hi - x) / span
    mut_pow = 1.0 / (eta + 1.0)
    rand = rs.random(x.shape)
    with np.errstate(invalid="ignore"):
        d1 = np.power(2.0 * rand + (1.0 - 2.0 * rand) * np.power(1.0 - delta1, eta + 1.0), mut_pow) - 1.0
        d2 = 1.0 - np.power(
            2.0 * (1.0 - rand) + 2.0 * (rand - 0.5) * np.power(1.0 - delta2, eta + 1.0), mut_pow
        )
    y = x + np.where(rand <= 0.5, d1, d2) * span
    Xp[mut] = np.clip(y, lo, hi)
    return np.clip(Xp, xl, xu, out=Xp)  # set_to_bounds_if_outside


def _crowding_distance(F: np.ndarray) -> np.ndarray:
    """pymoo 0.6.2's ``get_crowding_function("cd").do(F)`` (``calc_crowding_distance`` without duplicate
    filtering; inf for two points or fewer): the same sorts and element arithmetic, the padded differences
    written without stacking copies of the front (the values bit for bit; tested against pymoo's)."""
    n_points, n_obj = F.shape
    if n_points <= 2:
        return np.full(n_points, np.inf)
    I = np.argsort(F, axis=0, kind="mergesort")  # noqa: E741  (pymoo's names)
    Fs = np.take_along_axis(F, I, axis=0)
    norm = Fs[-1] - Fs[0]  # max - min of each sorted column
    norm[norm == 0] = np.nan
    gap = np.empty((n_points + 1, n_obj))
    gap[0] = Fs[0] + np.inf  # pymoo's Fs[0] - (-inf)
    gap[-1] = np.inf - Fs[-1]
    np.subtract(Fs[1:], Fs[:-1], out=gap[1:-1])
    to_last, to_next = gap[:-1] / norm, gap[1:] / norm
    to_last[np.isnan(to_last)] = 0.0
    to_next[np.isnan(to_next)] = 0.0
    J = np.argsort(I, axis=0)
    return (
        np.sum(np.take_along_axis(to_last, J, axis=0) + np.take_along_axis(to_next, J, axis=0), axis=1)
        / n_obj
    )


def _crowding_compiled(F: np.ndarray) -> np.ndarray:
    """:func:`_crowding_distance` with the sorts, gaps and scatters compiled (``planners._ga``); the sum
    over objectives is numpy's (the same reduction order), so the values are the same bit for bit."""
    n_points, n_obj = F.shape
    if n_points <= 2:
        return np.full(n_points, np.inf)
    return np.sum(_ga.crowding_terms(F), axis=1) / n_obj


#: The operators the loop runs: compiled where ``planners._ga`` is built, numpy's otherwise.
_SBX, _PM, _CROWDING = (
    (_sbx_compiled, _pm_compiled, _crowding_compiled) if _ga is not None else (_sbx, _pm, _crowding_distance)
)


class ArrayNSGA2:
    """NSGA-II on arrays (module docstring).

    Args:
        evaluate: ``X (n, n_var) -> (F (n, n_obj), G (n, n_g))``, the batched objectives and constraints.
        xl, xu: the box of the decision variables.
        x0: the initial population (pop_size, n_var), inside the box.
        seed: the seed ``NSGA2.setup`` would get.
    """

    def __init__(
        self,
        evaluate: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
        xl: np.ndarray,
        xu: np.ndarray,
        x0: np.ndarray,
        seed: int,
    ) -> None:
        self.evaluate = evaluate
        self.problem = _Bounds(np.asarray(xl, float), np.asarray(xu, float))
        self.pop_size = len(x0)
        self.rs = np.random.default_rng(seed)
        self.nds = _NDS
        self.pop: Candidates | None = None
        self.opt: Candidates | None = None
        self._x0 = np.asarray(x0, dtype=float)
        # survivors' rank and crowding (NaN for infeasible ones, which pymoo never ranks)
        self._crowding = np.zeros(0)
        self.n_gen = 0

    # ------------------------------------------------------------------------------------- evaluation
    def _candidates(self, X: np.ndarray) -> Candidates:
        F, G = self.evaluate(X)
        F = np.asarray(F, dtype=float)
        G = np.asarray(G, dtype=float)
        return Candidates(X, F, G, np.maximum(0.0, G).sum(axis=1))

    # ---------------------------------------------------------------------------------------- mating
    def _tournament(self) -> np.ndarray:
        """``TournamentSelection(binary_tournament)`` for ``pop_size / 2`` matings of two parents."""
        pop, rs = self.pop, self.rs
        n = len(pop)
        n_matings = math.ceil(self.pop_size / 2)
        n_random = n_matings * 2 * 2
        P = np.concatenate([rs.permutation(n) for _ in range(math.ceil(n_random / n))])[:n_random]
        P = P.reshape(n_matings * 2, 2)
        a, b = P[:, 0], P[:, 1]
        if _ga is not None:
            S, tie = _ga.tournament_picks(a, b, pop.CV, pop.F, self._crowding)
            for i in np.flatnonzero(tie).tolist():  # the ties, drawn in order (below)
                S[i] = (int(a[i]), int(b[i]))[int(rs.integers(0, 2))]
            return S.reshape(n_matings, 2)
        cva, cvb = pop.CV[a], pop.CV[b]
        Fa, Fb = pop.F[a], pop.F[b]
        # pymoo's Dominator.get_relation: a dominates b where a is better somewhere and worse nowhere
        a_better, b_better = np.any(Fa < Fb, axis=1), np.any(Fb < Fa, axis=1)
        ca, cb = self._crowding[a], self._crowding[b]
        # pymoo's binary_tournament, every tournament at once: an infeasible one goes to the smaller summed
        # violation, a feasible one to the dominating candidate, else to the larger crowding (NaN or equal:
        # neither) ...
        infeasible = (cva > 0.0) | (cvb > 0.0)
        dom_a, dom_b = a_better & ~b_better, b_better & ~a_better
        open_ = ~dom_a & ~dom_b
        pick_a = np.where(infeasible, cva < cvb, dom_a | (open_ & (ca > cb)))
        pick_b = np.where(infeasible, cva > cvb, dom_b | (open_ & (ca < cb)))
        S = np.where(pick_a, a, b)
        # ... and the ties are drawn in tournament order, as pymoo draws them: rs.choice([a, b]) is
        # rs.integers(0, 2) indexing the pair (numpy's Generator.choice with replacement; the equality with
        # pymoo's NSGA2 in tests/test_planner_ga.py would catch a numpy that changed it)
        for i in np.flatnonzero(~pick_a & ~pick_b).tolist():
            S[i] = (int(a[i]), int(b[i]))[int(rs.integers(0, 2))]
        return S.reshape(n_matings, 2)

    def _mate(self) -> np.ndarray:
        """One ``Mating.do``: selection, ``Crossover.do`` (SBX) and ``Mutation.do`` (PM); the offspring X."""
        rs, prob = self.rs, self.problem
        parents = self._tournament()
        X = np.swapaxes(self.pop.X[parents], 0, 1)  # (2, n_matings, n_var)
        n_matings = X.shape[1]
        cross = rs.random(n_matings) < 0.9
        Xp = np.copy(X)
        if np.any(cross):
            Q = _SBX(X, prob.xl, prob.xu, rs, SBX_ETA)
            Xp[:, cross] = Q[:, cross]
        Xp = Xp.reshape(-1, X.shape[-1])
        Xm = _PM(Xp, prob.xl, prob.xu, rs, PM_ETA)
        mut = rs.random(size=len(Xp)) <= 0.9
        Xp[mut] = Xm[mut]
        return Xp

    # -------------------------------------------------------------------------------------- survival
    def _survive(self, pop: Candidates, n_survive: int) -> None:
        """``RankAndCrowding`` behind ``Survival.do``'s feasibility split; sets ``pop``, crowding, ``opt``."""
        n_survive = min(n_survive, len(pop))
        ok = pop.CV <= 0.0
        feasible = np.nonzero(ok)[0]
        infeasible = np.nonzero(~ok)[0]
        infeasible = infeasible[np.argsort(pop.CV[infeasible])]
        keep: list[np.ndarray] = []  # the survivors' rows and crowding, front by front
        crowd: list[np.ndarray] = []
        n_keep = n_rank0 = 0
        if len(feasible):
            F = pop.F[feasible]
            n_feas = min(len(feasible), n_survive)
            fronts = self.nds.do(F, n_stop_if_ranked=n_feas)
            for k, front in enumerate(fronts):
                cd = _CROWDING(F[front, :])
                if n_keep + len(front) > n_feas:
                    n_remove = n_keep + len(front) - n_feas
                    idx = randomized_argsort(cd, order="descending", method="numpy", random_state=self.rs)
                    idx = idx[:-n_remove]
                    keep.append(feasible[front[idx]])
                    crowd.append(cd[idx])
                else:
                    keep.append(feasible[front])
                    crowd.append(cd)
                n_keep += len(keep[-1])
                if k == 0:
                    n_rank0 = n_keep
        n_rest = n_survive - n_keep
        rest = infeasible[:n_rest] if n_rest > 0 else infeasible[:0]
        order = np.concatenate([*keep, rest.astype(int)])
        self.pop = pop.take(order)
        self._crowding = np.concatenate([*crowd, np.full(len(rest), np.nan)])
        if n_keep == 0:
            self.opt = self.pop.take([int(np.argmin(self.pop.CV))])
        else:
            self.opt = self.pop.take(np.arange(n_rank0))

    # ------------------------------------------------------------------------------------- the loop
    def next(self) -> None:
        """One generation, as ``NSGA2.next()``: the initial population first, then mating + survival."""
        if self.pop is None:
            self._survive(self._candidates(self._x0), len(self._x0))
        else:
            off = self._candidates(self._mate())
            merged = Candidates(
                *(np.concatenate([getattr(self.pop, k), getattr(off, k)]) for k in Candidates.__slots__)
            )
            self._survive(merged, self.pop_size)
        self.n_gen += 1


__all__ = ["PYMOO_VERSIONS", "ArrayNSGA2", "Candidates"]
