"""Exact-gradient descent: an optax direction and a batched line search (``gradient``).

Per iteration:

1. query the loss and gradient at θ (``K = 1``, ``grad=True``);
2. a descent step ``p`` from optax (:mod:`tuning.methods.directions`): by default
   ``chain(clip_by_global_norm(clip), adam(1.0))``, only a direction; with
   ``direction="lbfgs"`` ``scale_by_lbfgs``'s quasi-Newton step;
3. query ``θ + l · p/||p||`` at the ``L`` lengths ``l = radius · 2^j``, ``j = 2-L … 1``, in
   one call (``grad=False``); the best is taken if it lowers the loss, and the radius
   follows it (the accepted length, doubled if it was the longest).  With L-BFGS, once its
   memory holds a curvature pair the radius is ``min(||p||, radius)``: the quasi-Newton
   length, never more than the last accepted one allows;
4. if none lowers it, θ stays, the optax state is reset (Adam's moments, L-BFGS's memory)
   and the cached gradient is reused (the next direction is the fresh transformation's:
   the per-coordinate-normalized gradient for Adam, the gradient for L-BFGS; no new
   gradient query), and the radius becomes half the shortest trial;
5. the method is done when the radius falls below ``min_radius``: after a failed search,
   and also after an accepted step shorter than ``min_radius`` (the iterate then moves
   below the resolution that matters; the driver has no step count to run out).

An L-BFGS step that does not descend (``g · p >= 0``: the batched line search does not
enforce the Wolfe curvature condition, so a pair may have ``s · y <= 0``) is replaced by
the fresh transformation's step from the same gradient.

**Why the line search is not optax's.**  ``optax.scale_by_backtracking_linesearch`` and
``scale_by_zoom_linesearch`` call a ``value_fn`` inside ``update``, one trial after another
in a ``while_loop``; here the driver evaluates (a method only answers ``ask`` with points
and reads ``tell``'s losses), and a batched simulator scores the ``L`` trials of a search
in one call for about the price of one.  So optax provides the direction and its state,
and the line search is a query of ``L`` points.

A gradient query whose loss or gradient is not finite is retried ``retries`` times (a
deterministic evaluator answers the same again: the method is then done).  The step
machinery (:class:`Step`, :func:`propose`, :func:`trials`, :func:`conclude`) is shared
with :mod:`tuning.methods.smoothed`.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from .base import Method, Query
from .directions import Direction, adam, lbfgs

__all__ = ["Step", "conclude", "make_direction", "pathwise", "propose", "step_init",
           "trial_lengths", "trials"]


def trial_lengths(radius: float, k: int) -> np.ndarray:
    """The line search's ``k`` step lengths: ``radius · 2^j``, ``j = 2-k … 1``."""
    return radius * 2.0 ** np.arange(2 - k, 2)


class Step(NamedTuple):
    """An iterate with its line-search bookkeeping."""

    theta: np.ndarray  # (d,) the iterate
    loss: float  # its training loss (inf until known)
    opt: Any  # the optax state at θ
    radius: float  # next trial radius
    direction: np.ndarray | None = None  # (d,) unit direction under trial
    pending: Any = None  # the optax state if the trial is accepted


def make_direction(direction: str, clip: float, memory: int) -> Direction:
    """``"adam"`` (:func:`~tuning.methods.directions.adam` with ``clip``) or ``"lbfgs"``."""
    if direction == "adam":
        return adam(clip)
    if direction == "lbfgs":
        return lbfgs(memory)
    raise ValueError(f"direction must be 'adam' or 'lbfgs', got {direction!r}")


def step_init(theta: np.ndarray, radius: float, direction: Direction) -> Step:
    theta = np.array(theta, dtype=float)
    return Step(theta, float("inf"), direction.init(theta), float(radius))


def propose(step: Step, g: np.ndarray, direction: Direction) -> Step | None:
    """Set the trial direction from gradient ``g``; None when it is zero or not finite."""
    g = np.asarray(g, dtype=float)
    p, opt = direction.update(g, step.opt, step.theta)
    sized = direction.sized is not None and direction.sized(step.opt)
    if sized and not float(p @ g) < 0:  # the memory misleads: start it afresh
        p, opt = direction.update(g, direction.init(step.theta), step.theta)
        sized = False
    norm = float(np.linalg.norm(p))
    if not (np.isfinite(norm) and norm > 0):
        return None
    radius = min(norm, step.radius) if sized else step.radius
    return step._replace(direction=p / norm, pending=opt, radius=radius)


def trials(step: Step, k: int) -> np.ndarray:
    """``(k, d)`` trial points along the step's direction."""
    return step.theta[None] + trial_lengths(step.radius, k)[:, None] * step.direction[None]


def conclude(step: Step, points: np.ndarray, losses: np.ndarray,
             direction: Direction) -> tuple[Step, bool]:
    """Accept the best trial if it lowers the loss (``losses (k,)`` at ``points (k, d)``).

    Returns:
        ``(step, accepted)``; on failure θ stays, the optax state is reset and the radius
        is half the shortest trial.
    """
    k = len(losses)
    lengths = trial_lengths(step.radius, k)
    j = int(np.argmin(losses))
    if losses[j] < step.loss:
        radius = float(lengths[j] * (2.0 if j == k - 1 else 1.0))
        return Step(np.array(points[j], dtype=float), float(losses[j]), step.pending,
                    radius), True
    return Step(step.theta, step.loss, direction.init(step.theta),
                float(lengths[0]) / 2), False


class PathwiseState(NamedTuple):
    step: Step
    grad: np.ndarray | None  # cached gradient at step.theta
    failures: int  # consecutive unusable gradient queries
    finished: bool


def pathwise(line_search: int = 6, radius: float = 0.3, min_radius: float = 1e-3,
             clip: float = 1.0, retries: int = 2, direction: str = "adam",
             memory: int = 10) -> Method:
    """Exact gradient + optax direction + batched line search (module docs).

    Args:
        line_search: trial lengths ``L`` per search query (``>= 2``); 6 spans
            ``radius/16 … 2 radius``.
        radius: first trial radius in θ units (0.3: ~30 % on every log-gain).
        min_radius: done below this radius (a local minimum to this resolution).
        clip: global-norm clip of the gradient before Adam (not used by L-BFGS: clipped
            gradients would give it wrong curvature pairs).
        retries: repeated non-finite gradient queries tolerated before giving up.
        direction: ``"adam"`` or ``"lbfgs"`` (module docs).
        memory: L-BFGS curvature pairs kept.
    """
    tx = make_direction(direction, clip, memory)
    if line_search < 2 or not 0 < min_radius <= radius:
        raise ValueError("line_search needs >= 2 trial lengths and 0 < min_radius <= radius, "
                         f"got {line_search}, {min_radius}, {radius}")

    def init(theta0, seed):
        del seed  # deterministic
        return PathwiseState(step_init(theta0, radius, tx), None, 0, False)

    def ask(state):
        s = state.step
        if s.direction is None:
            return state, Query(s.theta[None].copy(), True)
        return state, Query(trials(s, line_search), False)

    def tell(state, query, result):
        s = state.step
        if query.grad:
            loss, g = float(result.losses[0]), result.grads[0]
            if not (np.isfinite(loss) and np.all(np.isfinite(g))):
                fails = state.failures + 1
                return state._replace(failures=fails, finished=fails > retries)
            s = s._replace(loss=loss)
            nxt = propose(s, g, tx)
            if nxt is None:  # zero gradient: a stationary point
                return PathwiseState(s, g, 0, True)
            return PathwiseState(nxt, g, 0, False)
        s, accepted = conclude(s, query.points, result.losses, tx)
        if s.radius < min_radius:
            return PathwiseState(s, None if accepted else state.grad, 0, True)
        if accepted:
            return PathwiseState(s, None, 0, False)
        nxt = propose(s, state.grad, tx)  # the cached gradient, a fresh optax state
        return PathwiseState(s if nxt is None else nxt, state.grad, 0, nxt is None)

    def incumbent(state):
        return state.step.theta, state.step.loss

    def done(state):
        return state.finished

    return Method("gradient", True, init, ask, tell, incumbent, done, estimator="pathwise")
