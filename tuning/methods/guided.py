"""Guided evolutionary strategies (``guided``), after Maheswaranathan et al. (ICML 2019).

The pathwise gradient of the simulator is a *surrogate*: through chattering, cliffs and
saturation it can point the wrong way (the cosines ``vntsmc tune-compare`` reports), so
guided ES does not follow it; it only says where to sample loss differences.  Per
iteration, two queries:

1. the pathwise gradient at θ (``K = 1``, ``grad=True``; with
   ``GradientOptions.surrogate_width > 0`` the surrogate's); a finite one joins the last
   ``k`` such gradients, whose orthonormal basis ``U (n, k')`` (QR, ``k' <= k``) spans the
   guiding subspace.  It is skipped when θ has not moved since the last one (the same
   gradient again);
2. ``P`` antithetic pairs ``θ ± ε_i`` (``K = 2P``, ``grad=False``) with
   ``ε_i ~ N(0, σ² n Σ)``, ``Σ = (α/n) I + ((1 − α)/k') U Uᵀ`` (:func:`perturbations`):
   the paper's covariance (trace 1) scaled by ``σ² n``, so that ``α = 1`` is the
   ``σ N(0, I)`` of the other methods; then the ES estimate
   ``g = 1/(2 σ² P) Σ_i ε_i (f(θ + ε_i) − f(θ − ε_i))`` (:func:`es_gradient`, pairs with a
   non-finite loss dropped; ``E[g] = n Σ ∇f_σ``, a descent direction of the Gaussian-
   smoothed loss for any ``α > 0``), and the step ``θ ← θ + update(g)`` of
   ``optax.chain(optax.clip_by_global_norm(clip), optax.adam(rate))``
   (:func:`~tuning.methods.directions.adam_step`).

When the gradient is informative, a share ``1 − α`` of the perturbations' variance lies
in the ``k'`` directions it spans, where the loss changes most, instead of ``k'/n`` of it
for isotropic ES, so the loss differences measure the slope there with less noise; the
estimate is biased towards the subspace (``E[g] = n Σ ∇f_σ``, not ``∇f_σ``), the
bias-variance trade-off ``α`` sets (Maheswaranathan et al., section 3).  When the gradient
is not informative, the isotropic part keeps the estimate a descent direction, only
noisier.  Kurenkov et al.
(arXiv 2110.00438) use the same subspace with the surrogate gradients of a simulator.

A gradient query costs the driver ``GRAD_COST`` evaluation units, a pair 2: with the
defaults an iteration costs ``5 + 8 = 13`` units.  ``alpha=1`` is plain antithetic ES
(:func:`antithetic_es`, ``es``): no gradient queries, all the budget in pairs.

The incumbent is the best point evaluated (centres and perturbed points alike); the
method is never done (the driver's budget, patience and restarts end it).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from ..estimators import cosine
from .base import Method, Query, improve
from .directions import adam_step

__all__ = ["antithetic_es", "es_gradient", "guided", "perturbations", "subspace"]


def subspace(grads, k: int) -> np.ndarray | None:
    """Orthonormal basis ``(n, k')`` of the last ``k`` gradients (reduced QR; None: none).

    Zero columns are left out; ``k' <= min(k, n)``.
    """
    g = [np.asarray(x, dtype=float) for x in list(grads)[-int(k):]
         if np.all(np.isfinite(x)) and np.linalg.norm(x) > 0]
    if not g:
        return None
    a = np.stack(g, axis=1)
    a = a[:, : a.shape[0]]
    q, _ = np.linalg.qr(a / np.linalg.norm(a, axis=0))
    return q


def perturbations(rng: np.random.Generator, basis: np.ndarray | None, alpha: float,
                  sigma: float, pairs: int, n: int) -> np.ndarray:
    """``(pairs, n)`` draws of ``N(0, σ² n Σ)``, ``Σ = (α/n) I + ((1 − α)/k') U Uᵀ``.

    ``ε = σ (√α z + √(n (1 − α)/k') U w)`` with ``z ~ N(0, I_n)``, ``w ~ N(0, I_k')``;
    without a basis (None) ``Σ = I/n``: ``ε = σ z``.  ``z`` is drawn first, then ``w``.
    """
    z = rng.standard_normal((pairs, n))
    if basis is None:
        return sigma * z
    k = basis.shape[1]
    w = rng.standard_normal((pairs, k))
    return sigma * (math.sqrt(alpha) * z + math.sqrt(n * (1.0 - alpha) / k) * w @ basis.T)


def es_gradient(plus: np.ndarray, minus: np.ndarray, eps: np.ndarray,
                sigma: float) -> tuple[np.ndarray | None, int]:
    """Antithetic ES estimate ``1/(2 σ² P) Σ ε_i (f⁺_i − f⁻_i)`` over the finite pairs.

    A pair counts when both losses and their difference are finite; ``g`` itself may
    overflow (the method then takes no step).

    Returns:
        ``(g (n,), P)``; ``(None, 0)`` when no pair counts.
    """
    plus, minus = np.asarray(plus, dtype=float), np.asarray(minus, dtype=float)
    ok = np.isfinite(plus) & np.isfinite(minus)
    with np.errstate(over="ignore", invalid="ignore"):  # a difference may overflow
        d = np.where(ok, plus, 0.0) - np.where(ok, minus, 0.0)
        ok &= np.isfinite(d)
        if not ok.any():
            return None, 0
        used = int(ok.sum())
        g = (eps[ok].T @ d[ok]) / (2.0 * sigma**2 * used)
    return g, used


class GuidedState(NamedTuple):
    theta: np.ndarray  # (n,) the ES iterate
    opt: Any  # the optax state
    rng: np.random.Generator
    grads: tuple  # the last k finite gradients
    grad_at: np.ndarray | None  # where the last gradient was asked for
    eps: np.ndarray | None  # (P, n) perturbations under evaluation
    best: tuple[np.ndarray, float]  # best point evaluated and its loss
    info: dict  # diagnostics of the last step


def guided(pairs: int = 4, sigma: float = 0.1, alpha: float = 0.5, k: int = 1,
           rate: float = 0.1, clip: float = 1.0) -> Method:
    """Guided ES with an optax Adam step (module docs).

    Args:
        pairs: antithetic pairs ``P`` per iteration (``K = 2P`` points a query).
        sigma: perturbation scale in θ units (per coordinate when ``α = 1``; 0.1: 10 % on a
            gain, about two cliff widths).
        alpha: share ``α`` of the isotropic part of the covariance (``0 <= α <= 1``;
            1: plain ES, no gradient queries).
        k: gradients spanning the guiding subspace (the paper's ``k``; 1: the latest only).
        rate: Adam's learning rate (about the step per coordinate, in θ units).
        clip: global-norm clip of the ES estimate before Adam (0: none).
    """
    if pairs < 1 or not sigma > 0 or not 0 <= alpha <= 1 or k < 1:
        raise ValueError(f"need pairs >= 1, sigma > 0, 0 <= alpha <= 1 and k >= 1, got "
                         f"{pairs}, {sigma}, {alpha}, {k}")
    tx = adam_step(rate, clip)
    uses_gradient = alpha < 1

    def init(theta0, seed):
        th = np.array(theta0, dtype=float)
        return GuidedState(th, tx.init(th), np.random.default_rng(seed), (), None, None,
                           (th, math.inf), {})

    def ask(state):
        th = state.theta
        if uses_gradient and (state.grad_at is None or not np.array_equal(state.grad_at, th)):
            return state._replace(grad_at=th.copy()), Query(th[None].copy(), True)
        basis = subspace(state.grads, k) if uses_gradient else None
        eps = perturbations(state.rng, basis, alpha, sigma, pairs, th.size)
        return state._replace(eps=eps), Query(np.concatenate([th + eps, th - eps]), False)

    def tell(state, query, result):
        best = improve(*state.best, query.points, result.losses)
        if query.grad:
            g = result.grads[0]
            grads = state.grads
            if np.all(np.isfinite(g)) and np.linalg.norm(g) > 0:
                grads = (*grads, np.array(g, dtype=float))[-int(k):]
            return state._replace(grads=grads, best=best)
        g, used = es_gradient(result.losses[:pairs], result.losses[pairs:], state.eps, sigma)
        if g is None:  # no usable pair: draw again at the same θ
            return state._replace(eps=None, best=best, info={"pairs_used": 0.0})
        step, opt = tx.update(g, state.opt, state.theta)
        if not np.all(np.isfinite(step)):  # an overflowing estimate: no step, draw again
            return state._replace(eps=None, best=best, info={"pairs_used": float(used)})
        info = {"pairs_used": float(used), "subspace": float(len(state.grads)),
                "step_norm": float(np.linalg.norm(step))}
        if state.grads:
            info["cos_es_gradient"] = float(cosine(g, state.grads[-1]))
        return state._replace(theta=state.theta + step, opt=opt, eps=None, best=best,
                              info=info)

    def incumbent(state):
        return state.best

    def done(state):
        return False

    def diagnostics(state):
        return dict(state.info)

    return Method("guided" if uses_gradient else "es", uses_gradient, init, ask, tell,
                  incumbent, done, diagnostics=diagnostics,
                  estimator="pathwise" if uses_gradient else None)


def antithetic_es(pairs: int = 4, sigma: float = 0.1, rate: float = 0.1,
                  clip: float = 1.0) -> Method:
    """Plain antithetic ES (``es``): :func:`guided` with ``alpha=1``, no gradient queries."""
    return guided(pairs=pairs, sigma=sigma, alpha=1.0, rate=rate, clip=clip)
