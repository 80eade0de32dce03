"""The prox-linear method: its subproblem against brute force, its risk against the
objective's definition, and the method in the driver on convex-composite toys."""

import json
import math

import numpy as np
import pytest

from tuning.driver import GRAD_COST, checkpoint_path, run_method
from tuning.methods import METHODS, prox_linear
from tuning.methods.proxlinear import (
    project_capped_simplex,
    risk_count,
    solve_subproblem,
    top_mean,
)


def _rockafellar_uryasev(v, k):
    """CVaR as ``min_c c + Σ (v − c)_+ / k``: the minimum is at one of the ``v_i``."""
    v = np.asarray(v, float)
    return min(c + np.maximum(v - c, 0.0).sum() / k for c in v)


def _bisection_projection(y, cap):
    lo, hi = float(np.min(y) - cap), float(np.max(y))
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if np.clip(y - mid, 0, cap).sum() > 1:
            lo = mid
        else:
            hi = mid
    return np.clip(y - 0.5 * (lo + hi), 0, cap)


def test_capped_simplex_projection_is_the_projection():
    """Feasible, equal to a bisection on the threshold, and the variational inequality
    ``(y − x)·(z − x) ≤ 0`` holds for feasible ``z``."""
    rng = np.random.default_rng(0)
    for _ in range(100):
        b = int(rng.integers(1, 9))
        k = int(rng.integers(1, b + 1))
        y = 3 * rng.standard_normal(b)
        x = project_capped_simplex(y, 1.0 / k)
        assert abs(x.sum() - 1) < 1e-12 and x.min() >= 0 and x.max() <= 1.0 / k + 1e-15
        np.testing.assert_allclose(x, _bisection_projection(y, 1.0 / k), atol=1e-12)
        for _ in range(10):
            z = project_capped_simplex(3 * rng.standard_normal(b), 1.0 / k)
            assert (y - x) @ (z - x) <= 1e-10
    with pytest.raises(ValueError, match="empty"):
        project_capped_simplex(np.zeros(3), 0.2)


def test_the_risk_is_the_objectives_cvar_and_rockafellar_uryasev():
    """``top_mean`` with ``risk_count``'s ``k`` is :func:`tuning.objective.risk` (CVaR_α:
    the mean of the worst ``ceil(α B)``), the Rockafellar-Uryasev minimum, the max for
    ``risk="max"`` and the mean for ``"mean"``; so is the linear model ``ℓ + J δ``."""
    import jax.numpy as jnp

    from tuning.objective import Weights, risk

    rng = np.random.default_rng(1)
    for b, alpha in ((16, 0.25), (5, 0.25), (7, 0.5), (20, 0.1), (3, 1.0)):
        ell, J, d = rng.standard_normal(b), rng.standard_normal((b, 3)), rng.standard_normal(3)
        v = ell + J @ d
        k = risk_count(b, "cvar", alpha)
        want = float(risk(jnp.asarray(v), Weights(risk="cvar", alpha=alpha)))
        assert top_mean(v, k) == pytest.approx(want, abs=1e-6)
        assert top_mean(v, k) == pytest.approx(_rockafellar_uryasev(v, k), abs=1e-12)
        assert top_mean(v, risk_count(b, "max")) == pytest.approx(v.max(), abs=1e-15)
        assert top_mean(v, risk_count(b, "mean")) == pytest.approx(v.mean(), abs=1e-12)
    assert top_mean(np.array([1.0, np.nan, 0.0]), 2) == math.inf


@pytest.mark.parametrize("k", [1, 2, 3])
def test_subproblem_matches_a_fine_grid(k):
    """B = 5, P = 2: the solver's primal value is at most the minimum over a fine grid of
    δ (and within the grid's resolution of it), its step near the grid's minimizer, and
    its duality gap certifies it."""
    rng = np.random.default_rng(10 + k)
    g = np.linspace(-2.5, 2.5, 501)
    D = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    for _ in range(3):
        ell, J, t = rng.standard_normal(5), rng.standard_normal((5, 2)), 0.5
        s = solve_subproblem(ell, J, t, k)
        vals = top_mean(ell[None] + D @ J.T, k) + (D ** 2).sum(1) / (2 * t)
        i = int(np.argmin(vals))
        assert s.primal - s.dual <= 1e-9 * (1 + abs(s.primal))
        assert s.dual <= s.primal + 1e-12
        assert s.primal <= vals[i] + 1e-12
        assert vals[i] - s.primal < 5e-3  # the grid's spacing is 1e-2
        assert np.linalg.norm(s.step - D[i]) < 0.05
        # the primal value recomputed from its step with the other CVaR formula
        v = ell + J @ s.step
        assert s.primal == pytest.approx(
            _rockafellar_uryasev(v, k) + s.step @ s.step / (2 * t), abs=1e-12)


def test_subproblem_optimality_on_random_instances():
    """Larger random instances (B up to 40, P up to 12, scales over six decades): the gap
    certifies every answer, and ``δ = −t Jᵀλ`` with ``λ`` a subgradient of ``h`` at
    ``ℓ + J δ`` (weight ``1/k`` above the k-th largest value, 0 below it)."""
    rng = np.random.default_rng(3)
    for _ in range(60):
        b, p = int(rng.integers(2, 41)), int(rng.integers(1, 13))
        k = int(rng.integers(1, b + 1))
        ell = rng.standard_normal(b) * rng.choice([0.1, 1, 100])
        J = rng.standard_normal((b, p)) * rng.choice([0.01, 1, 100])
        t = float(10 ** rng.uniform(-4, 2))
        s = solve_subproblem(ell, J, t, k)
        assert s.primal - s.dual <= 1e-9 * (1 + abs(s.primal))
        np.testing.assert_allclose(s.step, -t * J.T @ s.weights, atol=1e-12)
        lam, v = s.weights, ell + J @ s.step
        assert abs(lam.sum() - 1) < 1e-9 and lam.min() >= 0 and lam.max() <= 1 / k + 1e-12
        kth = np.sort(v)[::-1][k - 1]
        tolv = 1e-6 * (1 + np.abs(v).max())
        assert np.all(lam[v < kth - tolv] < 1e-6 / k)


def test_subproblem_special_cases_and_errors():
    ell, J = np.array([3.0, 1.0, 2.0]), np.zeros((3, 2))
    s = solve_subproblem(ell, J, 1.0, 2)  # J = 0: no step, h(ℓ)
    assert np.all(s.step == 0) and s.model == pytest.approx(2.5)
    J = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    s = solve_subproblem(ell, J, 0.5, 3)  # the mean: a gradient step
    np.testing.assert_allclose(s.step, -0.5 * J.mean(0))
    with pytest.raises(ValueError):
        solve_subproblem(ell, J, 0.0, 1)
    with pytest.raises(ValueError):
        solve_subproblem(ell, J, 1.0, 4)
    with pytest.raises(ValueError):
        solve_subproblem(np.array([np.nan, 1.0, 2.0]), J, 1.0, 1)
    for bad in (dict(risk="median"), dict(alpha=0.0), dict(trials=0), dict(eta=1.0)):
        with pytest.raises(ValueError):
            prox_linear(**bad)


class Scenarios:
    """A convex-composite toy: ``B`` smooth losses ``ℓ_b(θ) = |A_b θ − c_b|² + s_b`` of a
    2-D θ; its objective is their CVaR (``k`` worst) as the evaluator's.  With
    ``cliff``, realization 0 jumps by 50 where ``θ_0 > cliff`` (its gradient does not see
    it, like a run that loses tracking)."""

    dim = 2

    def __init__(self, b=5, k=2, seed=0, cliff=None):
        rng = np.random.default_rng(seed)
        self.A = rng.standard_normal((b, 2, 2)) + 2 * np.eye(2)
        self.c = 2 * rng.standard_normal((b, 2))
        self.s = rng.uniform(0, 1, b)
        self.k, self.cliff = k, cliff
        self.calls = []

    def per(self, points):
        r = np.einsum("bij,kj->kbi", self.A, points) - self.c[None]
        v = (r ** 2).sum(-1) + self.s[None]
        if self.cliff is not None:
            v[:, 0] += 50.0 * (points[:, 0] > self.cliff)
        return v, 2 * np.einsum("kbi,bij->kbj", r, self.A)

    def objective(self, points):
        return top_mean(self.per(np.atleast_2d(points))[0], self.k)

    def realizations(self, points, grad):
        self.calls.append(("realizations", len(points), grad))
        v, jac = self.per(points)
        if not grad:
            return self.objective(points), None, v, None
        top = np.argsort(-v, axis=1, kind="stable")[:, :self.k]  # the risk's subgradient
        g = np.stack([jac[i, top[i]].mean(0) for i in range(len(points))])
        return self.objective(points), g, v, jac

    def losses(self, points):
        self.calls.append(("losses", len(points)))
        return self.objective(points)

    def value_and_grad(self, points):
        raise AssertionError("prox-linear asks for the Jacobian, not the batch gradient")

    def validate(self, point):
        return float(self.objective(point)[0])

    def compile(self, k, grad, per=False):
        self.calls.append(("compile", k, grad, per))
        return 0.0


def _grid_minimum(ev, lo=-4, hi=4, n=401):
    g = np.linspace(lo, hi, n)
    D = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    return float(np.min(ev.objective(D)))


@pytest.mark.parametrize("risk,k", [("cvar", 2), ("max", 1)])
def test_the_method_minimizes_a_convex_composite_toy(risk, k):
    """CVaR (k = 2 of 5) and max of five smooth losses: from θ = 0 the method ends within
    1e-3 of the minimum over a fine grid, and the driver charged each Jacobian
    ``grad_cost`` units."""
    ev = Scenarios(k=k)
    alpha = 0.4 if risk == "cvar" else 0.25
    r = run_method(prox_linear(risk=risk, alpha=alpha), ev, np.zeros(2), budget_evals=400,
                   patience=0, progress=False)
    best = _grid_minimum(ev)
    start = float(ev.objective(np.zeros(2))[0])
    assert r.train < start and r.train <= best + 1e-3, (r.train, best, start)
    jac = [c for c in ev.calls if c[0] == "realizations" and c[2]]
    fwd = [c for c in ev.calls if c[0] == "realizations" and not c[2]]
    assert r.gradient_evaluations == len(jac) >= 2
    assert r.units == pytest.approx(GRAD_COST * len(jac) + sum(c[1] for c in fwd))
    assert not [c for c in ev.calls if c[0] == "losses"]
    assert ("compile", 1, True, True) in ev.calls


def test_steps_that_raise_the_objective_are_rejected():
    """A cliff the Jacobian does not see: every accepted step lowers the true objective
    (the incumbent's training objective never rises) and the method ends below its start
    without ever standing past the cliff."""
    ev = Scenarios(k=2, cliff=0.3)
    trace = []
    r = run_method(prox_linear(radius=1.0), ev, np.zeros(2), budget_evals=200, patience=0,
                   progress=False, callback=lambda info: trace.append(info["train"]))
    assert all(b <= a for a, b in zip(trace, trace[1:], strict=False))
    assert r.train < float(ev.objective(np.zeros(2))[0])
    assert r.theta[0] <= 0.3
    assert any(c[0] == "realizations" and not c[2] for c in ev.calls)


def test_same_seed_same_run_and_resume_replays_the_jacobians(tmp_path):
    """Identical runs for identical seeds; a run cut at query 5 and resumed from its
    checkpoint (which logs each realization's loss and Jacobian) ends where one run does."""
    kw = dict(budget_evals=150, validate_every=2, progress=False, seed=4)
    a = run_method(prox_linear(), Scenarios(), np.zeros(2), **kw)
    b = run_method(prox_linear(), Scenarios(), np.zeros(2), **kw)
    np.testing.assert_array_equal(a.theta, b.theta)
    assert (a.train, a.validation, a.queries, a.units) == (b.train, b.validation, b.queries,
                                                            b.units)

    def cut(info):
        if info["query"] == 5:
            raise KeyboardInterrupt

    c = run_method(prox_linear(), Scenarios(), np.zeros(2), out=tmp_path, callback=cut, **kw)
    assert c.interrupted
    log = json.loads(checkpoint_path(tmp_path, "prox-linear").read_text())["log"]
    assert log[0]["per"] and np.shape(log[0]["jacobian"]) == (1, 5, 2)
    d = run_method(prox_linear(), Scenarios(), np.zeros(2), out=tmp_path, resume=True, **kw)
    np.testing.assert_array_equal(a.theta, d.theta)
    assert (a.train, a.validation, a.queries, a.units) == (d.train, d.validation, d.queries,
                                                            d.units)


def test_added_realizations_are_used():
    """The method takes any training set: adding a worst-case realization (a sixth loss
    centred far away) moves its end point towards it, as the risk of the larger set asks."""
    small = Scenarios(b=5, k=1)
    big = Scenarios(b=5, k=1)
    big.A = np.concatenate([big.A, 2 * np.eye(2)[None]])
    big.c = np.concatenate([big.c, [[6.0, 6.0]]])
    big.s = np.concatenate([big.s, [0.0]])
    kw = dict(budget_evals=300, patience=0, progress=False)
    a = run_method(prox_linear(risk="max"), small, np.zeros(2), **kw)
    b = run_method(prox_linear(risk="max"), big, np.zeros(2), **kw)
    assert b.train <= _grid_minimum(big) + 1e-3
    assert np.linalg.norm(b.theta - 3.0) < np.linalg.norm(a.theta - 3.0)


class HugeRow(Scenarios):
    """Realization 0 the worst, its Jacobian row finite but with an overflowing norm (as a
    plant near divergence gives)."""

    def per(self, points):
        v, jac = super().per(points)
        v[:, 0] += 100.0
        jac[:, 0] *= 1e300
        return v, jac


def test_a_jacobian_row_whose_norm_overflows_is_a_constant_realization():
    """Such a row would make the first step length 0 (radius / inf); it is taken as
    constant, as a non-finite one is, and the other realizations are still lowered."""
    ev = HugeRow(k=2)
    r = run_method(prox_linear(), ev, np.zeros(2), budget_evals=200, patience=0,
                   progress=False)
    assert r.train < float(ev.objective(np.zeros(2))[0])
    assert np.all(np.isfinite(r.theta))


def test_registered_methods():
    m, h = METHODS["prox-linear"](), METHODS["prox-hybrid"]()
    assert (m.name, m.uses_gradient, m.estimator) == ("prox-linear", True, "pathwise")
    assert (h.name, h.uses_gradient, h.estimator) == ("prox-hybrid", True, "pathwise")


def test_prox_hybrid_runs_cmaes_then_leaps():
    """The hybrid's first queries are CMA-ES's (forward, plain), then a leap asks for the
    Jacobian; it ends at least as low as the first leap's start."""
    ev = Scenarios(k=2)
    r = run_method(METHODS["prox-hybrid"](), ev, np.zeros(2), budget_evals=300, patience=0,
                   progress=False)
    kinds = [c for c in ev.calls if c[0] != "compile"]
    assert kinds[0][0] == "losses"
    assert any(c[0] == "realizations" and c[2] for c in kinds)
    assert r.train <= _grid_minimum(ev) + 1e-2


@pytest.mark.slow
def test_the_evaluators_realizations_agree_with_its_objective_and_finite_differences():
    """The arm's evaluator (4 realizations, a 20 ms window): the risk of the realizations'
    losses is the training objective, the Jacobian query's gradient is ``value_and_grad``'s,
    and two Jacobian columns match central differences of the per-realization losses."""
    from problems import small_arm_problem

    from tuning.evaluator import ProblemEvaluator
    from tuning.problem import GradientOptions

    ev = ProblemEvaluator(small_arm_problem(4, GradientOptions(), horizon=0.02))
    th = ev.theta0
    f, g, per, jac = ev.realizations(th[None], True)
    np.testing.assert_allclose(f, ev.losses(th[None]), rtol=1e-12)
    np.testing.assert_allclose(per.mean(axis=1), f, rtol=1e-12)  # the problem's risk: mean
    np.testing.assert_allclose(g, ev.value_and_grad(th[None])[1], rtol=1e-12, atol=0)
    np.testing.assert_allclose(jac[0].mean(axis=0), g[0], rtol=1e-10, atol=1e-12)
    h = 1e-5
    for i in (0, ev.dim - 1):
        e = np.zeros(ev.dim)
        e[i] = h
        _, _, up, _ = ev.realizations(np.stack([th + e, th - e]), False)
        fd = (up[0] - up[1]) / (2 * h)
        np.testing.assert_allclose(jac[0][:, i], fd, rtol=1e-4, atol=1e-6 * np.abs(fd).max())
