"""Prox-linear steps on a risk of the per-realization losses (``prox-linear``, ``prox-hybrid``).

The training objective is a convex function ``h`` of the vector of per-realization losses,
``F(θ) = h(ℓ(θ))`` with ``ℓ = (ℓ_1 … ℓ_B)``: the mean of the ``k`` largest entries,

    h(v) = (1/k) Σ_{k largest} v_i,    k = ceil(α B)   (CVaR_α, :func:`tuning.objective.risk`)

(``k = 1``: the max; ``k = B``: the mean).  A gradient method sums the ``B`` gradients
with the weights of the current worst ``k``; a **prox-linear** step (Drusvyatskiy &
Paquette, "Efficiency of minimizing compositions of convex functions and smooth maps",
Math. Program. 2019; the convex-composite model behind nonsmooth ``systune``) keeps all
``B`` linearizations ``ℓ + J δ`` (``J = ∂ℓ/∂θ``, B × d) and solves

    δ(t) = argmin_δ  h(ℓ + J δ) + |δ|² / (2t),

so the step sees which realizations would become the worst ones after it.

**Subproblem.**  ``h`` is a support function, ``h(v) = max_{λ ∈ Λ} λᵀv`` over the capped
simplex ``Λ = {0 ≤ λ_i ≤ 1/k, Σ λ_i = 1}`` (the dual of ``CVaR(v) = min_c c +
Σ (v_i − c)_+ / k``, Rockafellar & Uryasev).  Exchanging min and max, ``δ = −t Jᵀλ`` with
``λ`` the maximizer of the concave quadratic

    D(λ) = λᵀℓ − (t/2) |Jᵀλ|²  over Λ,

a QP in the ``B`` multipliers with a box and one equality.  :func:`solve_subproblem`
solves it by FISTA (Beck & Teboulle 2009, with O'Donoghue & Candès's adaptive restart)
with the exact Euclidean projection onto ``Λ`` (:func:`project_capped_simplex`, sorting
its breakpoints), and stops on the duality gap: ``P(δ(λ)) − D(λ) ≤ tol (1 + |P|)``, a
certificate, since ``D(λ) ≤ min P ≤ P(δ(λ))`` for every feasible ``λ``.  NumPy only, in
float64: nothing to compile, the same answer on every run.

**Trust region.**  Per iteration: one query of the Jacobian at θ (``K = 1``, ``grad``,
``per``: costs what a gradient candidate costs, ``grad_cost`` units, since it is the
batch gradient's program without the sum over realizations), then one forward query of
the ``L = trials`` steps ``δ(t_j)``, ``t_j = t · 2^j``, ``j = 2-L … 1`` (``L`` units).
The step with the lowest true ``h`` among those that lower it by at least ``eta`` times
the decrease the model predicts (``h(ℓ) − h(ℓ + J δ)``) is taken and ``t`` becomes its
``t_j`` (so it grows after a success at the longest); if none does, θ stays, ``t``
becomes half the shortest and the same linearization is tried again (no new Jacobian):
the Levenberg-Marquardt rule.  The first ``t`` makes the risk's subgradient step
``radius`` long.  Done when no step can be longer than ``min_radius`` (``t · max_b |J_b|``
bounds ``|δ|``).  The method uses all the realizations it is given, so a training set
that holds a few added worst-case plants is simply a longer ``ℓ``.

Losses the linearization cannot change (a realization that lost tracking pays a constant
``w_div``) enter ``h`` as constants: from a start where many runs fail the step stalls,
which is why ``prox-hybrid`` takes prox-linear leaps from CMA-ES's incumbent
(:func:`~tuning.methods.hybrid.hybrid`).  Non-finite losses are taken as constants just
above the largest finite one, non-finite Jacobian rows, and rows whose norm overflows, as
zero (constant realizations).

The method asks ``per`` queries (:class:`~tuning.methods.base.Query`); an evaluator
without per-realization answers is one realization (``B = 1``), and the step is then a
gradient step with the same trust region.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .base import Method, Query, Result
from .cma import cma_es
from .hybrid import hybrid

__all__ = ["Subproblem", "project_capped_simplex", "prox_hybrid", "prox_linear", "risk_count",
           "solve_subproblem", "top_mean"]

RISKS = ("cvar", "max", "mean")


def risk_count(b: int, risk: str = "cvar", alpha: float = 0.25) -> int:
    """``k``: how many of ``b`` losses ``h`` averages (CVaR_α: ``ceil(α b)``, as
    :func:`tuning.objective.risk_weights`; max: 1; mean: ``b``)."""
    if risk == "max":
        return 1
    if risk == "mean":
        return int(b)
    if risk != "cvar":
        raise ValueError(f"risk must be one of {RISKS}, got {risk!r}")
    return max(1, min(int(b), int(math.ceil(alpha * b - 1e-9))))


def top_mean(v: np.ndarray, k: int) -> np.ndarray:
    """``h``: the mean of the ``k`` largest entries along the last axis (``+inf`` if any is
    not finite)."""
    v = np.asarray(v, dtype=float)
    v = np.where(np.isfinite(v), v, np.inf)
    part = -np.partition(-v, k - 1, axis=-1)[..., :k]
    return np.mean(part, axis=-1)


def project_capped_simplex(y: np.ndarray, cap: float) -> np.ndarray:
    """The Euclidean projection of ``y (B,)`` onto ``{0 ≤ x_i ≤ cap, Σ x_i = 1}``.

    ``x = clip(y − τ, 0, cap)`` with ``τ`` the root of the piecewise linear, non-increasing
    ``φ(τ) = Σ clip(y_i − τ, 0, cap) − 1``, found exactly between its sorted breakpoints
    ``y_i − cap`` and ``y_i``.  Needs ``cap · B ≥ 1``.
    """
    y = np.asarray(y, dtype=float)
    if not cap * y.size >= 1 - 1e-12:
        raise ValueError(f"the capped simplex is empty: cap {cap} x {y.size} entries < 1")
    bp = np.sort(np.concatenate([y - cap, y]))
    phi = np.clip(y[None, :] - bp[:, None], 0.0, cap).sum(axis=1) - 1.0  # non-increasing
    j = int(np.searchsorted(-phi, 0.0, side="left"))  # first breakpoint with φ <= 0
    if j == 0:
        tau = bp[0]
    else:
        lo, hi, flo, fhi = bp[j - 1], bp[j], phi[j - 1], phi[j]
        tau = hi if flo == fhi else lo + flo * (hi - lo) / (flo - fhi)
    return np.clip(y - tau, 0.0, cap)


class Subproblem(NamedTuple):
    """A solved prox-linear subproblem (:func:`solve_subproblem`)."""

    step: np.ndarray  # (d,) δ = −t Jᵀλ
    weights: np.ndarray  # (B,) λ, the dual multipliers (the realizations' weights)
    model: float  # h(ℓ + J δ): the model's risk after the step
    primal: float  # h(ℓ + J δ) + |δ|²/(2t)
    dual: float  # D(λ) <= min of the primal <= primal
    iterations: int


def _interior_point(ell, H, cap, max_iterations):
    """The dual QP ``min_λ ½ λᵀHλ − ℓᵀλ`` over ``{0 ≤ λ ≤ cap, Σ λ = 1}`` by a
    primal-dual interior-point method (Mehrotra's predictor-corrector, e.g. Nocedal &
    Wright §16.6): ``(λ, iterations)``; the caller certifies the answer by its duality gap.

    Bound multipliers ``z ≥ 0`` (for ``λ ≥ 0``) and ``w ≥ 0`` (for ``λ ≤ cap``), ``ν`` for
    the equality; each Newton step solves one ``(B+1)``-square system.  ``H`` may be
    singular (it has rank at most ``d``): the barrier terms make the system regular.
    """
    b = ell.size
    lam = np.full(b, 1.0 / b)
    scale = 1.0 + float(np.max(np.abs(ell))) + float(np.max(np.abs(H)))
    z, w, nu = np.full(b, scale), np.full(b, scale), 0.0
    ones = np.ones(b)
    it = 0
    for it in range(1, max_iterations + 1):
        up = cap - lam
        if not (lam.min() > 0 and up.min() > 0):  # on a bound to rounding: stop there
            break
        rd = H @ lam - ell + nu * ones - z + w  # dual residual
        rp = 1.0 - float(lam.sum())
        mu = float(lam @ z + up @ w) / (2 * b)
        if mu < 1e-14 * (1.0 + float(np.max(np.abs(ell)))) / b and (
                np.max(np.abs(rd)) < 1e-12 * scale and abs(rp) < 1e-14):
            break
        K = np.zeros((b + 1, b + 1))
        K[:b, :b] = H + np.diag(z / lam + w / up)
        K[:b, b] = K[b, :b] = 1.0

        def newton(rc_lo, rc_hi):
            """Step for complementarity targets ``λ z = rc_lo``, ``(cap − λ) w = rc_hi``."""
            rhs = np.append(-rd + (rc_lo / lam - z) - (rc_hi / up - w), rp)
            sol = np.linalg.solve(K, rhs)
            dl, dn = sol[:b], sol[b]
            dz = (rc_lo - lam * z - z * dl) / lam
            dw = (rc_hi - up * w + w * dl) / up
            return dl, dn, dz, dw

        def longest(dl, dz, dw):
            a = 1.0
            for v, dv in ((lam, dl), (up, -dl), (z, dz), (w, dw)):
                neg = dv < 0
                if neg.any():
                    a = min(a, float(np.min(-v[neg] / dv[neg])))
            return a

        zero = np.zeros(b)
        dl, dn, dz, dw = newton(zero, zero)  # predictor (affine scaling)
        a = longest(dl, dz, dw)
        mu_aff = float((lam + a * dl) @ (z + a * dz) + (up - a * dl) @ (w + a * dw)) / (2 * b)
        sigma = (mu_aff / mu) ** 3 if mu > 0 else 0.0
        dl, dn, dz, dw = newton(sigma * mu - dl * dz, sigma * mu + dl * dw)  # corrector
        a = min(1.0, 0.99 * longest(dl, dz, dw))
        lam, nu, z, w = lam + a * dl, nu + a * dn, z + a * dz, w + a * dw
        if a < 1e-12:  # stalled at the precision of float64
            break
    return project_capped_simplex(lam, cap), it


def solve_subproblem(losses, jac, t: float, k: int, *, tol: float = 1e-9,
                     max_iterations: int = 5000) -> Subproblem:
    """``argmin_δ h(ℓ + J δ) + |δ|²/(2t)`` with ``h`` the mean of the ``k`` largest (module
    docs), through its dual over the capped simplex.

    An interior-point method (:func:`_interior_point`) solves the dual; its answer is
    certified by the duality gap ``P(δ(λ)) − D(λ) ≤ tol (1 + |P|)``.  Should it not
    certify, FISTA with adaptive restart and the exact projection
    (:func:`project_capped_simplex`) continues from it, stopped on the same gap or after
    ``max_iterations``: the returned ``primal`` and ``dual`` say how close it came.

    Args:
        losses: ``ℓ (B,)``, finite.
        jac: ``J (B, d)``, finite.
        t: the prox parameter, > 0.
        k: ``1 ≤ k ≤ B``.
        tol: the certified relative duality gap.
        max_iterations: cap of each solver's iterations.
    """
    ell = np.asarray(losses, dtype=float).reshape(-1)
    J = np.asarray(jac, dtype=float).reshape(ell.size, -1)
    b = ell.size
    if not (np.all(np.isfinite(ell)) and np.all(np.isfinite(J))):
        raise ValueError("the subproblem needs finite losses and Jacobian")
    if not (t > 0 and math.isfinite(t)) or not 1 <= k <= b:
        raise ValueError(f"need t > 0 and 1 <= k <= B, got t={t}, k={k}, B={b}")
    cap = 1.0 / k
    Q = J @ J.T

    def dual(lam):
        return float(lam @ ell - 0.5 * t * lam @ Q @ lam)

    def primal_of(lam):
        step = -t * (J.T @ lam)
        model = float(top_mean(ell + J @ step, k))
        return step, model, model + float(step @ step) / (2 * t)

    def certified(lam):
        p = primal_of(lam)[2]
        return p - dual(lam) <= tol * (1.0 + abs(p))

    if k == b:  # Λ is one point: the mean's gradient step
        lam = np.full(b, cap)
        step, model, p = primal_of(lam)
        return Subproblem(step, lam, model, p, dual(lam), 0)
    lam, it = _interior_point(ell, t * Q, cap, min(max_iterations, 200))
    if not certified(lam):
        lam, more = _fista(ell, Q, t, cap, lam, max_iterations, certified)
        it += more
    step, model, p = primal_of(lam)
    return Subproblem(step, lam, model, p, dual(lam), it)


def _fista(ell, Q, t, cap, lam, max_iterations, certified):
    """FISTA with adaptive restart on the dual from ``lam``: ``(λ, iterations)``."""
    lipschitz = t * float(np.linalg.eigvalsh(Q)[-1])
    if not lipschitz > 0:
        return lam, 0

    def dual(x):
        return float(x @ ell - 0.5 * t * x @ Q @ x)

    y, theta_m, d_old = lam.copy(), 1.0, dual(lam)
    it = 0
    for it in range(1, max_iterations + 1):
        new = project_capped_simplex(y + (ell - t * (Q @ y)) / lipschitz, cap)
        d_new = dual(new)
        if d_new < d_old:  # adaptive restart: drop the momentum
            theta_m, y = 1.0, lam.copy()
            continue
        theta_n = 0.5 * (1.0 + math.sqrt(1.0 + 4.0 * theta_m ** 2))
        y = new + ((theta_m - 1.0) / theta_n) * (new - lam)
        lam, theta_m, d_old = new, theta_n, d_new
        if it % 10 == 0 and certified(lam):
            break
    return lam, it


class ProxState(NamedTuple):
    theta: np.ndarray  # (d,) the iterate
    h: float  # h(ℓ(θ))
    loss: float  # the evaluator's training objective at θ
    per: np.ndarray | None  # ℓ(θ) (B,), cleaned
    jac: np.ndarray | None  # J(θ) (B, d), cleaned; None: to be asked
    t: float  # the prox parameter (nan until the first Jacobian)
    pending: tuple | None  # (ts (L,), steps (L, d), predicted (L,)) under trial
    best: tuple  # (θ, loss, h) with the lowest h evaluated
    accepted: int
    rejected: int
    finished: bool
    last: dict  # diagnostics of the last step


def _clean(per: np.ndarray, jac: np.ndarray | None):
    """Non-finite losses: constants just above the largest finite one; non-finite Jacobian
    rows, those whose norm overflows (a plant near divergence) and those of non-finite
    losses: zero.  None if no loss is finite."""
    per = np.array(per, dtype=float)
    ok = np.isfinite(per)
    if not ok.any():
        return None
    top = float(np.max(per[ok]))
    per[~ok] = top + 1.0 + abs(top)
    if jac is None:
        return per, None
    jac = np.array(jac, dtype=float)
    with np.errstate(over="ignore", invalid="ignore"):
        bad = ~ok | ~np.isfinite(np.linalg.norm(jac, axis=1))
    jac[bad] = 0.0
    return per, jac


def prox_linear(risk: str = "cvar", alpha: float = 0.25, radius: float = 0.1,
                trials: int = 3, eta: float = 0.1, min_radius: float = 1e-4,
                tol: float = 1e-9, name: str = "prox-linear") -> Method:
    """The prox-linear method with a Levenberg-Marquardt trust region (module docs).

    Args:
        risk: ``h``: ``"cvar"`` (the mean of the worst ``ceil(α B)``, the tuning jobs'
            default risk), ``"max"`` or ``"mean"``.  It should be the training objective's
            risk: the method minimizes ``h`` of the realizations' losses; the incumbent's
            loss it reports is the evaluator's objective there.
        alpha: the CVaR level (0.25, :class:`~tuning.objective.Weights`' default).
        radius: the first step's length in θ (log-gains): the first ``t`` makes the risk's
            subgradient step this long.
        trials: steps ``δ(t · 2^j)``, ``j = 2-L … 1``, scored in one forward query.
        eta: a step is accepted when it lowers ``h`` by at least ``eta`` times the model's
            predicted decrease.
        min_radius: done when no step can be longer.
        tol: the subproblem's relative duality gap.
        name: the method's name.
    """
    if risk not in RISKS:
        raise ValueError(f"risk must be one of {RISKS}, got {risk!r}")
    if not 0 < alpha <= 1:
        raise ValueError(f"alpha must lie in (0, 1], got {alpha!r}")
    if not (radius > 0 and min_radius > 0 and 0 < eta < 1 and tol > 0) or trials < 1:
        raise ValueError("need radius, min_radius, tol > 0, 0 < eta < 1 and trials >= 1")
    factors = 2.0 ** np.arange(2 - trials, 2)

    def init(theta0, seed):
        th = np.array(theta0, dtype=float)
        return ProxState(th, math.inf, math.inf, None, None, math.nan, None,
                         (th.copy(), math.inf, math.inf), 0, 0, False, {})

    def _k(state):
        return risk_count(state.per.size, risk, alpha)

    def ask(state):
        if state.jac is None:
            return state, Query(state.theta[None], True, True)
        k = _k(state)
        ts = state.t * factors
        subs = [solve_subproblem(state.per, state.jac, float(t), k, tol=tol) for t in ts]
        steps = np.stack([s.step for s in subs])
        predicted = np.array([state.h - s.model for s in subs])
        gap = max(s.primal - s.dual for s in subs)
        pending = (ts, steps, predicted)
        last = {**state.last, "gap": float(gap),
                "subproblem_iterations": float(max(s.iterations for s in subs))}
        return (state._replace(pending=pending, last=last),
                Query(state.theta[None] + steps, False, True))

    def _better(best, theta, loss, h):
        return (np.array(theta, dtype=float), float(loss), float(h)) if h < best[2] else best

    def _bound_done(state, t):
        """No step can be longer than min_radius: |δ| <= t · max_b |J_b|."""
        return bool(t * float(np.max(np.linalg.norm(state.jac, axis=1))) < min_radius)

    def tell(state, query: Query, result: Result):
        if query.grad:  # the Jacobian at θ
            cleaned = (None if result.per_losses is None or result.jacobian is None
                       else _clean(result.per_losses[0], result.jacobian[0]))
            if cleaned is None:  # nothing finite to linearize: a deterministic evaluator
                return state._replace(finished=True)  # would answer the same again
            per, jac = cleaned
            k = risk_count(per.size, risk, alpha)
            h = float(top_mean(per, k))
            loss = float(result.losses[0])
            state = state._replace(per=per, jac=jac, h=h, loss=loss, pending=None,
                                   best=_better(state.best, state.theta, loss, h))
            t = state.t
            if not math.isfinite(t):  # the first: the subgradient step is radius long
                order = np.argsort(-per, kind="stable")[:k]
                g = jac[order].mean(axis=0)
                gn = float(np.linalg.norm(g))
                if not (gn > 0 and radius / gn > 0):
                    return state._replace(finished=True)
                t = radius / gn
            return state._replace(t=t, finished=_bound_done(state, t))
        ts, steps, predicted = state.pending
        hs = top_mean(result.per_losses, _k(state))  # +inf where a loss is not finite
        actual = state.h - hs
        ok = (actual > 0) & (actual >= eta * predicted)
        best = state.best
        for j in range(len(ts)):
            best = _better(best, query.points[j], result.losses[j], hs[j])
        if ok.any():
            j = int(np.flatnonzero(ok)[np.argmin(hs[ok])])
            last = {"t": float(ts[j]), "step_norm": float(np.linalg.norm(steps[j])),
                    "predicted": float(predicted[j]), "actual": float(actual[j]),
                    "accepted": 1.0, "gap": state.last.get("gap", math.nan)}
            return state._replace(theta=np.array(query.points[j], dtype=float),
                                  h=float(hs[j]), loss=float(result.losses[j]),
                                  per=None, jac=None, t=float(ts[j]), pending=None, best=best,
                                  accepted=state.accepted + 1, last=last)
        t = float(ts[0]) / 2.0
        last = {"t": t, "step_norm": 0.0, "predicted": float(predicted[0]),
                "actual": float(actual[0]), "accepted": 0.0,
                "gap": state.last.get("gap", math.nan)}
        return state._replace(t=t, pending=None, best=best, rejected=state.rejected + 1,
                              last=last, finished=_bound_done(state, t))

    def incumbent(state):
        return state.best[0], state.best[1]

    def done(state):
        return state.finished

    def diagnostics(state):
        return {"accepted": float(state.accepted), "rejected": float(state.rejected),
                "t": float(state.t), **{k: float(v) for k, v in state.last.items()}}

    return Method(name, True, init, ask, tell, incumbent, done, diagnostics=diagnostics,
                  estimator="pathwise")


def prox_hybrid(risk: str = "cvar", alpha: float = 0.25, radius: float = 0.1,
                trials: int = 3, every: int = 5, stagnation: int = 3,
                max_leap_queries: int = 12, sigma: float = 0.3) -> Method:
    """CMA-ES with prox-linear leaps from its incumbent: :func:`~tuning.methods.hybrid.hybrid`
    with :func:`prox_linear` as the leap, named ``prox-hybrid``.

    Until the first leap it asks exactly CMA-ES's points (same seed); a leap that ends
    below CMA-ES's best recentres it there (:func:`~tuning.methods.hybrid.hybrid`).

    Args:
        risk, alpha, radius, trials: :func:`prox_linear`'s.
        every, stagnation: :func:`~tuning.methods.hybrid.hybrid`'s (generations between
            leaps, or without improvement before one).
        max_leap_queries: queries per leap (12: six prox-linear iterations, about 48
            units with the default ``trials`` and ``grad_cost``).
        sigma: CMA-ES's.
    """
    leap = prox_linear(risk=risk, alpha=alpha, radius=radius, trials=trials)
    return hybrid(cma_es(sigma=sigma), leap=leap, every=every, stagnation=stagnation,
                  max_leap_queries=max_leap_queries, name="prox-hybrid")
