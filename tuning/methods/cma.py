"""CMA-ES (``cmaes``) and separable CMA-ES (``sep-cmaes``) from the ``cmaes`` package.

Each query is one generation: the ``λ`` points of ``λ`` calls to ``ask`` scored in one
batched call, then one ``tell``.  ``cmaes`` needs finite values; it only ranks them
within a generation (and watches their range for its stopping test), so a non-finite
loss is told as :data:`INFEASIBLE` = 1e30, above any finite training loss here.  The
incumbent is the best point evaluated; ``done`` is ``cmaes``'s own ``should_stop``.

The ``cmaes`` optimizer object lives in the state and is updated in place by
``ask``/``tell`` (one ``ask`` per ``tell``, as everywhere); it is seeded from the run's
seed, so a replay from ``init`` reproduces it.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from cmaes import CMA, SepCMA

from .base import Method, Query, improve

__all__ = ["INFEASIBLE", "cma_es", "sep_cma_es"]

INFEASIBLE = 1e30


class CMAState(NamedTuple):
    es: Any  # cmaes.CMA or cmaes.SepCMA
    best: tuple[np.ndarray, float]


def cma_es(sigma: float = 0.3, population: int | None = None,
           separable: bool = False) -> Method:
    """CMA-ES in θ (module docs).

    Args:
        sigma: initial step size in θ units (0.3, as the random search's steps).
        population: ``λ`` per generation; None: ``cmaes``'s ``4 + ⌊3 ln d⌋`` (10 in d = 10).
        separable: diagonal covariance (``SepCMA``: cheaper, learns scales but not
            correlations; named ``sep-cmaes``).
    """
    if not sigma > 0 or (population is not None and population < 2):
        raise ValueError(f"need sigma > 0 and population >= 2, got {sigma}, {population}")
    cls = SepCMA if separable else CMA

    def init(theta0, seed):
        th = np.array(theta0, dtype=float)
        es = cls(mean=th.copy(), sigma=float(sigma), population_size=population,
                 seed=int(seed) % 2**32)
        return CMAState(es, (th, math.inf))

    def ask(state):
        pts = np.stack([state.es.ask() for _ in range(state.es.population_size)])
        return state, Query(pts, False)

    def tell(state, query, result):
        vals = np.where(np.isfinite(result.losses), result.losses, INFEASIBLE)
        state.es.tell([(np.array(x), float(v)) for x, v in zip(query.points, vals, strict=True)])
        return CMAState(state.es, improve(*state.best, query.points, result.losses))

    def incumbent(state):
        return state.best

    def done(state):
        return bool(state.es.should_stop())

    def recenter(state, theta, loss):
        """Move the mean to ``theta``; σ, the covariance and the evolution paths are kept.

        ``cmaes`` has no public setter: this writes its ``_mean``.
        """
        state.es._mean = np.array(theta, dtype=float)
        return CMAState(state.es, improve(*state.best, np.asarray(theta)[None],
                                          np.array([loss], dtype=float)))

    return Method("sep-cmaes" if separable else "cmaes", False, init, ask, tell, incumbent, done,
                  recenter)


def sep_cma_es(sigma: float = 0.3, population: int | None = None) -> Method:
    """:func:`cma_es` with ``separable=True``."""
    return cma_es(sigma, population, separable=True)
