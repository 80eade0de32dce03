"""Randomized-smoothing descent: ``smoothed`` (first order), ``alpha`` (α-order) and ``ivw``.

Per iteration:

1. one query (``grad=True``) of ``K = 2M + 1`` points: the center θ (its loss is what the
   line search must lower, its gradient is the single-point pathwise gradient of the
   diagnostics) and ``M`` antithetic pairs ``θ ± σ ε_i``;
2. a gradient estimate of the smoothed loss from the pairs:
   ``smoothed``: :func:`~tuning.estimators.first_order_mean` of the ``2M`` pathwise
   gradients (non-finite and exploding rows dropped); ``alpha``:
   :func:`~tuning.estimators.alpha_blend` of the pair-averaged pathwise gradients (raw:
   exploding ones drive α to 0) and the zeroth-order estimate; ``ivw``:
   :func:`~tuning.estimators.ivw_blend`, the same two estimates weighted by their inverse
   variances at every step, without the α-order confidence test (leave-one-out weights);
3. the pathwise method's optax Adam direction (``chain(clip_by_global_norm(clip),
   adam(1.0))``) and batched line search on the *training* loss
   (:mod:`tuning.methods.pathwise`), so a step is only taken where the real loss falls.

**σ annealing on line-search failure**: when no trial lowers the loss, σ ← max(σ_min,
``anneal`` · σ) and a fresh sample is drawn at the same θ, with the same trial radius while
σ was still shrinking (a new, more local estimate deserves the same trial range) and half
the shortest trial once σ = σ_min (the pathwise rule).  The method is done when the radius
falls below ``min_radius`` (after a failure at σ_min, or an accepted step that short).
Failure, not the iteration count, drives the annealing because the run length is the
driver's wall-clock budget, unknown to the method, and because a failure is exactly the
sign that the smoothed direction no longer describes the loss at this scale.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from ..estimators import EXPLODE, Z, alpha_blend, cosine, first_order_mean, ivw_blend, zeroth_order
from .base import Method, Query, improve
from .directions import adam
from .pathwise import Step, conclude, propose, step_init, trials

__all__ = ["alpha_order", "ivw", "smoothed"]


class SmoothedState(NamedTuple):
    step: Step
    sigma: float
    rng: np.random.Generator
    eps: np.ndarray | None  # (M, d) the directions of the sample under evaluation
    best: tuple[np.ndarray, float]  # best point evaluated and its loss
    failures: int  # consecutive unusable samples
    finished: bool
    info: dict  # diagnostics of the last estimate


def _estimate_fo(explode: float) -> Callable:
    def estimate(losses, grads, eps, sigma):
        m = len(eps)
        fo = first_order_mean(grads[1:], explode=explode)
        zo = zeroth_order(losses[1:m + 1], losses[m + 1:], eps, sigma)
        info = {"dropped": float(fo.dropped), "var_fo": fo.variance, "var_zo": zo.variance,
                "cos_fo_zo": cosine(fo.mean, zo.mean), "cos_path_zo": cosine(grads[0], zo.mean)}
        return (fo.mean if fo.n else None), info

    return estimate


def _estimate_alpha(z: float) -> Callable:
    def estimate(losses, grads, eps, sigma):
        m = len(eps)
        b = alpha_blend(losses[1:m + 1], losses[m + 1:], grads[1:m + 1], grads[m + 1:], eps,
                        sigma, z=z)
        info = {"alpha": b.alpha, "gap": b.gap, "threshold": b.threshold,
                "var_fo": b.first.variance, "var_zo": b.zeroth.variance,
                "cos_fo_zo": cosine(b.first.mean, b.zeroth.mean),
                "cos_path_zo": cosine(grads[0], b.zeroth.mean)}
        return b.gradient, info

    return estimate


def _estimate_ivw(leave_one_out: bool, explode: float) -> Callable:
    def estimate(losses, grads, eps, sigma):
        m = len(eps)
        b = ivw_blend(losses[1:m + 1], losses[m + 1:], grads[1:m + 1], grads[m + 1:], eps,
                      sigma, leave_one_out=leave_one_out, explode=explode)
        info = {"weight_fo": b.weight, "var_fo": b.first.variance, "var_zo": b.zeroth.variance,
                "dropped": float(b.first.dropped),
                "cos_fo_zo": cosine(b.first.mean, b.zeroth.mean),
                "cos_path_zo": cosine(grads[0], b.zeroth.mean)}
        return b.gradient, info

    return estimate


def _smoothing_method(name: str, estimate: Callable, pairs: int, sigma: float,
                      sigma_min: float, anneal: float, line_search: int, radius: float,
                      min_radius: float, clip: float, retries: int) -> Method:
    if pairs < 2 or not 0 < sigma_min <= sigma or not 0 < anneal < 1:
        raise ValueError(f"need pairs >= 2, 0 < sigma_min <= sigma, 0 < anneal < 1, got "
                         f"{pairs}, {sigma_min}, {sigma}, {anneal}")
    if line_search < 2 or not 0 < min_radius <= radius:
        raise ValueError("line_search needs >= 2 trial lengths and 0 < min_radius <= radius, "
                         f"got {line_search}, {min_radius}, {radius}")
    tx = adam(clip)

    def init(theta0, seed):
        step = step_init(theta0, radius, tx)
        return SmoothedState(step, float(sigma), np.random.default_rng(seed), None,
                             (step.theta, math.inf), 0, False, {})

    def ask(state):
        s = state.step
        if s.direction is not None:
            return state, Query(trials(s, line_search), False)
        eps = state.rng.standard_normal((pairs, len(s.theta)))
        pts = np.concatenate([s.theta[None], s.theta + state.sigma * eps,
                              s.theta - state.sigma * eps])
        return state._replace(eps=eps), Query(pts, True)

    def tell(state, query, result):
        best = improve(*state.best, query.points, result.losses)
        s = state.step
        if query.grad:
            g, info = estimate(result.losses, result.grads, state.eps, state.sigma)
            info = {"sigma": state.sigma, **info}
            s = s._replace(loss=float(result.losses[0]))
            nxt = None if g is None else propose(s, g, tx)
            if nxt is None:  # no usable sample (or a zero estimate): draw again
                fails = state.failures + 1
                return state._replace(step=s, eps=None, best=best, failures=fails,
                                      finished=fails > retries, info=info)
            return state._replace(step=nxt, eps=None, best=best, failures=0, info=info)
        s, accepted = conclude(s, query.points, result.losses, tx)
        sig = state.sigma
        if not accepted and sig > sigma_min:  # a more local estimate, same trial range
            sig = max(sigma_min, anneal * sig)
            s = s._replace(radius=state.step.radius)
        elif s.radius < min_radius:
            return state._replace(step=s, best=best, finished=True)
        return state._replace(step=s, sigma=sig, best=best)

    def incumbent(state):
        return state.best

    def done(state):
        return state.finished

    def diagnostics(state):
        return dict(state.info)

    return Method(name, True, init, ask, tell, incumbent, done, diagnostics=diagnostics,
                  estimator={"smoothed": "first_order"}.get(name, name))


def smoothed(pairs: int = 8, sigma: float = 0.3, sigma_min: float = 0.02, anneal: float = 0.5,
             explode: float = EXPLODE, line_search: int = 6, radius: float = 0.3,
             min_radius: float = 1e-3, clip: float = 1.0, retries: int = 2) -> Method:
    """First-order randomized smoothing with a line search (module docs).

    Args:
        pairs: antithetic pairs ``M`` per sample (``K = 2M + 1`` points per gradient query).
        sigma: initial smoothing scale σ0 in θ units (0.3: the random search's step).
        sigma_min: floor of σ (0.02: 2 % on a gain, below the cliffs' 0.05 width).
        anneal: σ factor on each line-search failure.
        explode: outlier factor of :func:`~tuning.estimators.first_order_mean`.
        line_search, radius, min_radius, clip: as :func:`~tuning.methods.pathwise.pathwise`.
        retries: consecutive unusable samples tolerated.
    """
    return _smoothing_method("smoothed", _estimate_fo(explode), pairs, sigma, sigma_min, anneal,
                             line_search, radius, min_radius, clip, retries)


def alpha_order(pairs: int = 8, sigma: float = 0.3, sigma_min: float = 0.02,
                anneal: float = 0.5, z: float = Z, line_search: int = 6, radius: float = 0.3,
                min_radius: float = 1e-3, clip: float = 1.0, retries: int = 2) -> Method:
    """α-order gradient (Suh et al., ICML 2022) with a line search (module docs).

    Args:
        z: confidence-test threshold of :func:`~tuning.estimators.alpha_blend`.
        others: as :func:`smoothed`.
    """
    return _smoothing_method("alpha", _estimate_alpha(z), pairs, sigma, sigma_min, anneal,
                             line_search, radius, min_radius, clip, retries)


def ivw(pairs: int = 8, sigma: float = 0.3, sigma_min: float = 0.02, anneal: float = 0.5,
        leave_one_out: bool = True, explode: float = EXPLODE, line_search: int = 6,
        radius: float = 0.3, min_radius: float = 1e-3, clip: float = 1.0,
        retries: int = 2) -> Method:
    """Inverse-variance-weighted first- and zeroth-order gradient with a line search.

    After Onoda et al. (arXiv 2604.18161, 2026): per step, the two estimates of the same
    batch weighted by the inverse of their variances (:func:`~tuning.estimators.ivw_blend`),
    with no discontinuity test to tune.

    Args:
        leave_one_out: leave-one-out weights (an unbiased combination of unbiased
            estimates); ``False``: one weight from all pairs.
        explode: outlier factor on the pathwise pairs (dropped before weighting).
        others: as :func:`smoothed`.
    """
    return _smoothing_method("ivw", _estimate_ivw(bool(leave_one_out), explode), pairs, sigma,
                             sigma_min, anneal, line_search, radius, min_radius, clip, retries)
