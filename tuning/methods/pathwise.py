"""Exact-gradient descent: an Adam direction and a batched line search (``gradient``).

Per iteration:

1. query the loss and gradient at θ (``K = 1``, ``grad=True``);
2. ``a = adam(clip(g))`` (global-norm clip, Adam with unit rate: only a direction);
3. query ``θ + l · a/||a||`` at the ``L`` lengths ``l = radius · 2^j``, ``j = 2-L … 1``, in
   one call (``grad=False``); the best is taken if it lowers the loss, and the radius
   follows it (the accepted length, doubled if it was the longest);
4. if none lowers it, θ stays, the Adam moments are reset and the cached gradient is
   reused (the next direction is the per-coordinate-normalized gradient, no new gradient
   query), and the radius becomes half the shortest trial;
5. the method is done when the radius falls below ``min_radius``: after a failed search,
   and also after an accepted step shorter than ``min_radius`` (the iterate then moves
   below the resolution that matters; the driver has no step count to run out).

A gradient query whose loss or gradient is not finite is retried ``retries`` times (a
deterministic evaluator answers the same again: the method is then done).  The step
machinery (:class:`Step`, :func:`propose`, :func:`trials`, :func:`conclude`, the NumPy Adam)
is shared with :mod:`tuning.methods.smoothed`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .base import Method, Query

__all__ = ["Adam", "Step", "adam_direction", "adam_init", "conclude", "pathwise", "propose",
           "trial_lengths", "trials"]


class Adam(NamedTuple):
    """Adam moments (optax ``scale_by_adam``: b1 = 0.9, b2 = 0.999, eps = 1e-8)."""

    m: np.ndarray  # (d,)
    v: np.ndarray  # (d,)
    count: int


def adam_init(d: int) -> Adam:
    return Adam(np.zeros(d), np.zeros(d), 0)


def adam_direction(g: np.ndarray, state: Adam, *, clip: float = 1.0, b1: float = 0.9,
                   b2: float = 0.999, eps: float = 1e-8) -> tuple[np.ndarray, Adam]:
    """Descent direction ``-m̂ / (√v̂ + eps)`` of ``g (d,)`` clipped to global norm ``clip``.

    Equals optax ``chain(clip_by_global_norm(clip), adam(1.0))``'s update.
    """
    norm = float(np.linalg.norm(g))
    if clip and norm > clip:
        g = g * (clip / norm)
    t = state.count + 1
    m = b1 * state.m + (1 - b1) * g
    v = b2 * state.v + (1 - b2) * g * g
    a = -(m / (1 - b1**t)) / (np.sqrt(v / (1 - b2**t)) + eps)
    return a, Adam(m, v, t)


def trial_lengths(radius: float, k: int) -> np.ndarray:
    """The line search's ``k`` step lengths: ``radius · 2^j``, ``j = 2-k … 1``."""
    return radius * 2.0 ** np.arange(2 - k, 2)


class Step(NamedTuple):
    """An iterate with its line-search bookkeeping."""

    theta: np.ndarray  # (d,) the iterate
    loss: float  # its training loss (inf until known)
    adam: Adam  # moments at θ
    radius: float  # next trial radius
    direction: np.ndarray | None = None  # (d,) unit direction under trial
    pending: Adam | None = None  # moments if the trial is accepted


def step_init(theta: np.ndarray, radius: float) -> Step:
    return Step(np.array(theta, dtype=float), float("inf"), adam_init(len(theta)), float(radius))


def propose(step: Step, g: np.ndarray, clip: float) -> Step | None:
    """Set the trial direction from gradient ``g``; None when it is zero or not finite."""
    a, moments = adam_direction(g, step.adam, clip=clip)
    norm = float(np.linalg.norm(a))
    if not (np.isfinite(norm) and norm > 0):
        return None
    return step._replace(direction=a / norm, pending=moments)


def trials(step: Step, k: int) -> np.ndarray:
    """``(k, d)`` trial points along the step's direction."""
    return step.theta[None] + trial_lengths(step.radius, k)[:, None] * step.direction[None]


def conclude(step: Step, points: np.ndarray, losses: np.ndarray) -> tuple[Step, bool]:
    """Accept the best trial if it lowers the loss (``losses (k,)`` at ``points (k, d)``).

    Returns:
        ``(step, accepted)``; on failure θ stays, the moments are reset and the radius is
        half the shortest trial.
    """
    k = len(losses)
    lengths = trial_lengths(step.radius, k)
    j = int(np.argmin(losses))
    if losses[j] < step.loss:
        radius = float(lengths[j] * (2.0 if j == k - 1 else 1.0))
        return Step(np.array(points[j], dtype=float), float(losses[j]), step.pending,
                    radius), True
    return Step(step.theta, step.loss, adam_init(len(step.theta)), float(lengths[0]) / 2), False


class PathwiseState(NamedTuple):
    step: Step
    grad: np.ndarray | None  # cached gradient at step.theta
    failures: int  # consecutive unusable gradient queries
    finished: bool


def pathwise(line_search: int = 6, radius: float = 0.3, min_radius: float = 1e-3,
             clip: float = 1.0, retries: int = 2) -> Method:
    """Exact gradient + Adam direction + batched line search (module docs).

    Args:
        line_search: trial lengths ``L`` per search query (``>= 2``); 6 spans
            ``radius/16 … 2 radius``.
        radius: first trial radius in θ units (0.3: ~30 % on every log-gain).
        min_radius: done below this radius (a local minimum to this resolution).
        clip: global-norm clip of the gradient before Adam.
        retries: repeated non-finite gradient queries tolerated before giving up.
    """
    if line_search < 2 or not 0 < min_radius <= radius:
        raise ValueError("line_search needs >= 2 trial lengths and 0 < min_radius <= radius, "
                         f"got {line_search}, {min_radius}, {radius}")

    def init(theta0, seed):
        del seed  # deterministic
        return PathwiseState(step_init(theta0, radius), None, 0, False)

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
            nxt = propose(s, g, clip)
            if nxt is None:  # zero gradient: a stationary point
                return PathwiseState(s, g, 0, True)
            return PathwiseState(nxt, g, 0, False)
        s, accepted = conclude(s, query.points, result.losses)
        if s.radius < min_radius:
            return PathwiseState(s, None if accepted else state.grad, 0, True)
        if accepted:
            return PathwiseState(s, None, 0, False)
        nxt = propose(s, state.grad, clip)  # the cached gradient, fresh moments
        return PathwiseState(s if nxt is None else nxt, state.grad, 0, nxt is None)

    def incumbent(state):
        return state.step.theta, state.step.loss

    def done(state):
        return state.finished

    return Method("gradient", True, init, ask, tell, incumbent, done)
