"""Global search with gradient leaps (``hybrid``), after Antonova et al. (CoRL 2022).

A gradient-free global method (CMA-ES by default, or the random search) runs
generation by generation.  A **leap** starts from the best point so far when ``every``
generations have passed since the last one, when the global method has not improved for
``stagnation`` generations, or when it is done; it runs the pathwise method
(:func:`~tuning.methods.pathwise.pathwise`: optax's Adam direction, or with ``lbfgs=True``
its L-BFGS direction, the memory starting empty at each leap) until ``stagnant``
consecutive line searches fail to lower the leap's loss by more than ``tol`` (relative),
the pathwise method is done, or ``max_leap_queries`` queries.  If the leap ends below the
best point of everything evaluated before it, the global method is recentred there
(``recenter``: for CMA-ES the mean is set and σ, the covariance and the evolution paths
are kept; for the random search the best point is replaced) and the global search
continues.  A leap is skipped when the best point is where the last leap ended (its
gradient would repeat it).

The incumbent is the best point of everything evaluated, global and leaps alike.  The
first ``every`` generations are the global method's own (same seed), so the hybrid's
best can only be lower from there on, unless recentring sends the global method somewhere
it then does worse: the tests check it is never worse at the same generation count.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from .base import Method, Query, Result
from .cma import cma_es
from .pathwise import pathwise
from .random_search import random_search

__all__ = ["hybrid", "hybrid_lbfgs", "random_hybrid"]


class HybridState(NamedTuple):
    outer: Any  # the global method's state
    leap: Any | None  # the pathwise state during a leap, else None
    seed: int
    generations: int  # global queries told
    since: int  # generations since the last leap
    stale: int  # generations without improvement of the global best
    best: tuple[np.ndarray, float]  # best of everything
    last_end: np.ndarray | None  # where the last leap ended
    leap_from: float  # best loss when the current leap started
    leap_best: float  # the current leap's best loss
    leap_stagnant: int  # consecutive stagnant line searches of the current leap
    leap_queries: int
    leaps: int  # leaps run
    moves: int  # leaps that recentred the global method


def hybrid(global_method: Method | None = None, leap: Method | None = None, every: int = 5,
           stagnation: int = 3, stagnant: int = 3, tol: float = 1e-3,
           max_leap_queries: int = 40, lbfgs: bool = False, memory: int = 10,
           name: str = "hybrid") -> Method:
    """CMA-ES (or another global method with ``recenter``) with pathwise leaps (module docs).

    Args:
        global_method: default ``cma_es()``; needs ``recenter``.
        leap: the local method of a leap; default ``pathwise()`` (Adam direction), with
            ``lbfgs`` ``pathwise(direction="lbfgs", memory=memory)``.
        every: generations between leaps (5: a leap costs about as many queries as 5
            generations on the tests' quadratic).
        stagnation: also leap after this many generations without global improvement.
        stagnant: a leap ends after this many consecutive stagnant line searches.
        tol: a line search is stagnant when it lowers the leap's loss by less than
            ``tol · |loss|``.
        max_leap_queries: cap on the queries of one leap.
        lbfgs: leaps along optax's L-BFGS direction (``scale_by_lbfgs``, its memory built
            within a leap) instead of Adam's; ignored when ``leap`` is given.
        memory: L-BFGS curvature pairs kept.
        name: the method's name (:func:`random_hybrid` names its own).
    """
    outer_m = cma_es() if global_method is None else global_method
    if leap is None:
        leap_m = pathwise(direction="lbfgs", memory=memory) if lbfgs else pathwise()
    else:
        leap_m = leap
    if outer_m.recenter is None:
        raise ValueError(f"the global method {outer_m.name!r} cannot be recentred")
    if every < 1 or stagnation < 1 or stagnant < 1 or max_leap_queries < 2:
        raise ValueError("every, stagnation, stagnant >= 1 and max_leap_queries >= 2 needed")

    def init(theta0, seed):
        outer = outer_m.init(theta0, seed)
        leap_m.init(theta0, seed)  # compiles the leap's optax step before the search clock
        return HybridState(outer, None, int(seed), 0, 0, 0,
                           (np.array(theta0, dtype=float), math.inf), None, math.inf,
                           math.inf, 0, 0, 0, 0)

    def ask(state):
        if state.leap is not None:
            leap_state, q = leap_m.ask(state.leap)
            return state._replace(leap=leap_state), q
        outer, q = outer_m.ask(state.outer)
        return state._replace(outer=outer), q

    def _better(best, theta, loss):
        return (np.array(theta, dtype=float), float(loss)) if loss < best[1] else best

    def _start_leap(state):
        theta = state.best[0]
        if not np.isfinite(state.best[1]) or (
                state.last_end is not None and np.array_equal(theta, state.last_end)):
            return state
        lp = leap_m.init(theta, state.seed + state.leaps + 1)
        return state._replace(leap=lp, leap_from=state.best[1], leap_best=math.inf,
                              leap_stagnant=0, leap_queries=0, leaps=state.leaps + 1)

    def _end_leap(state):
        theta, loss = leap_m.incumbent(state.leap)
        outer, moves = state.outer, state.moves
        if loss < state.leap_from:
            outer, moves = outer_m.recenter(outer, theta, loss), moves + 1
        return state._replace(outer=outer, leap=None, since=0, stale=0, moves=moves,
                              last_end=np.array(theta, dtype=float))

    def tell(state, query: Query, result: Result):
        if state.leap is not None:
            lp = leap_m.tell(state.leap, query, result)
            theta, loss = leap_m.incumbent(lp)
            stag = state.leap_stagnant
            if not query.grad:
                gain = state.leap_best - loss
                stag = stag + 1 if not gain > tol * abs(loss) else 0
            state = state._replace(leap=lp, best=_better(state.best, theta, loss),
                                   leap_best=min(state.leap_best, loss), leap_stagnant=stag,
                                   leap_queries=state.leap_queries + 1)
            if stag >= stagnant or leap_m.done(lp) or state.leap_queries >= max_leap_queries:
                state = _end_leap(state)
            return state
        outer = outer_m.tell(state.outer, query, result)
        theta, loss = outer_m.incumbent(outer)
        improved = loss < state.best[1]
        state = state._replace(outer=outer, generations=state.generations + 1,
                               since=state.since + 1, stale=0 if improved else state.stale + 1,
                               best=_better(state.best, theta, loss))
        if state.since >= every or state.stale >= stagnation or outer_m.done(outer):
            state = _start_leap(state)
        return state

    def incumbent(state):
        return state.best

    def done(state):
        return state.leap is None and outer_m.done(state.outer)

    def diagnostics(state):
        return {"generations": float(state.generations), "leaps": float(state.leaps),
                "moves": float(state.moves)}

    return Method(name, True, init, ask, tell, incumbent, done, diagnostics=diagnostics,
                  estimator="pathwise")


def random_hybrid(sigma: float = 0.3, population: int = 8, **settings) -> Method:
    """The random search (:func:`~tuning.methods.random_search.random_search`) with
    pathwise leaps: :func:`hybrid` over it, named ``random-hybrid``.

    Where random search is the strongest gradient-free method (the arm's 10 constant gains,
    docs/measurements.md), this is the hybrid that can only add to it: until the first leap
    it asks exactly the random search's points, and a leap that ends lower moves the search
    there.

    Args:
        sigma, population: the random search's (its defaults).
        **settings: :func:`hybrid`'s (``every``, ``lbfgs``, ...), except ``global_method``.
    """
    if "global_method" in settings:
        raise ValueError("random_hybrid's global method is the random search")
    return hybrid(random_search(sigma=sigma, population=population), name="random-hybrid",
                  **settings)


def hybrid_lbfgs(**settings) -> Method:
    """:func:`hybrid` with L-BFGS leaps (``lbfgs=True``), named ``hybrid-lbfgs``.

    The leaps step along optax's quasi-Newton direction (``scale_by_lbfgs``, its memory
    built within each leap), sized by the batched line search; the global method is
    CMA-ES as in ``hybrid``.  A name of its own so that ``vntsmc tune-compare`` can run it
    beside the Adam-direction hybrid on the same seeds.

    Args:
        **settings: :func:`hybrid`'s (``every``, ``memory``, ...), except ``lbfgs``/``leap``.
    """
    if "lbfgs" in settings or "leap" in settings:
        raise ValueError("hybrid_lbfgs's leaps are L-BFGS's: do not set lbfgs or leap")
    return hybrid(lbfgs=True, name="hybrid-lbfgs", **settings)
