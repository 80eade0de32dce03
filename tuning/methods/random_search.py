"""(1+λ) random search (``random``): Gaussian steps around the best point so far.

Each query scores ``λ = population`` points ``θ_best + σ z`` (``z ~ N(0, I)``) in one
batched call; the best is accepted if it lowers the training loss.  The first query also
scores θ0 (its row 0 is θ0 itself), so the incumbent is never worse than the start.

With ``adapt=True`` σ follows the 1/5th success rule per query: ×``e^(1/3)`` after a success,
×``e^(-1/12)`` after a failure (stationary at a success rate of 1/5), within
``[min_sigma, 10 σ0]``, and the method is done when σ reaches ``min_sigma``.  It is off by
default, the baseline's fixed σ: on the tests' 10-D quadratic (5 seeds, median loss / start)
fixed σ = 0.3 reaches 0.020 / 0.0096 / 0.0070 after 30 / 60 / 200 queries and the rule
0.088 / 0.030 / 0.00002: the rule first grows σ while everything succeeds far from the
minimum and only wins after ~100 queries, more than a simulator budget of seconds per
query usually buys.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .base import Method, Query

__all__ = ["random_search"]

UP, DOWN = math.exp(1 / 3), math.exp(-1 / 12)


class RandomState(NamedTuple):
    theta: np.ndarray  # (d,) best point
    loss: float  # its training loss (inf before the first query)
    sigma: float
    rng: np.random.Generator
    started: bool  # the first query (which scores θ0) has been told


def random_search(sigma: float = 0.3, population: int = 8, adapt: bool = False,
                  min_sigma: float = 1e-3) -> Method:
    """(1+λ) random search (module docs).

    Args:
        sigma: step standard deviation in θ units (log-gain: ~30 % relative).
        population: candidates ``λ`` per query (8: a batch the simulator runs about as
            fast per candidate as larger ones, and more than the line search's 6).
        adapt: 1/5th success rule on σ.
        min_sigma: with ``adapt``, done when σ falls to this.
    """
    if population < 1 or not sigma > 0 or not 0 < min_sigma <= sigma:
        raise ValueError("need population >= 1 and 0 < min_sigma <= sigma, got "
                         f"{population}, {min_sigma}, {sigma}")

    def init(theta0, seed):
        th = np.array(theta0, dtype=float)
        return RandomState(th, math.inf, float(sigma), np.random.default_rng(seed), False)

    def ask(state):
        z = state.rng.standard_normal((population, len(state.theta)))
        pts = state.theta[None] + state.sigma * z
        if not state.started:
            pts[0] = state.theta
        return state, Query(pts, False)

    def tell(state, query, result):
        j = int(np.argmin(result.losses))
        success = bool(result.losses[j] < state.loss)
        th, f = ((np.array(query.points[j]), float(result.losses[j])) if success
                 else (state.theta, state.loss))
        sig = state.sigma
        if adapt and state.started:
            sig = min(10 * sigma, max(min_sigma, sig * (UP if success else DOWN)))
        return RandomState(th, f, sig, state.rng, True)

    def incumbent(state):
        return state.theta, state.loss

    def done(state):
        return adapt and state.sigma <= min_sigma

    def recenter(state, theta, loss):
        if loss < state.loss:
            return state._replace(theta=np.array(theta, dtype=float), loss=float(loss))
        return state

    return Method("random", False, init, ask, tell, incumbent, done, recenter)

