"""A schedule's roughness penalty: its value against NumPy, its gradient against the closed
form and finite differences, and what it adds to the tuning problem's objectives."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tuning.objective import ROUGHNESS_TERM, Weights, roughness, schedule_penalty
from tuning.parameterization import SCHEDULE_KEY, parameterize, to_gains, to_raw
from tuning.problem import TuningProblem
from vntsmc_jax import default_uncertainty, get_scenario, sample_realizations, scheduled_gains


def _numpy_roughness(weights: dict) -> float:
    total = 0.0
    for w in weights.values():
        w = np.asarray(w, dtype=float)
        for k in range(w.shape[0] - 1):
            total += float(np.sum((w[k + 1] - w[k]) ** 2))
    return total


def _random_weights(rng, knots: int, n: int, fields=("lam", "varsigma", "d1")) -> dict:
    return {f: rng.normal(size=(knots, n)) for f in fields}


def test_roughness_matches_numpy_per_dof_and_scalar_bounds():
    rng = np.random.default_rng(3)
    sc = get_scenario("arm")
    w = _random_weights(rng, 5, 2)
    sg = scheduled_gains(sc.gains["AVNTSMC"], np.linspace(0, 0.5, 5), tuple(w), weights=w)
    np.testing.assert_allclose(float(roughness(sg)), _numpy_roughness(w), rtol=1e-12)
    wb = {"b1": rng.normal(size=5), "lam": rng.normal(size=(5, 2))}  # NTSMC: scalar bound
    sn = scheduled_gains(sc.gains["NTSMC1"], np.linspace(0, 0.5, 5), tuple(wb), weights=wb)
    np.testing.assert_allclose(float(roughness(sn)), _numpy_roughness(wb), rtol=1e-12)
    # constant gains and a one-knot schedule have none; the penalty is off at weight 0
    assert float(roughness(sc.gains["AVNTSMC"])) == 0.0
    one = scheduled_gains(sc.gains["AVNTSMC"], [0.0], ("lam",),
                          weights={"lam": np.ones((1, 2))})
    assert float(roughness(one)) == 0.0
    assert schedule_penalty(sg, Weights()) is None
    assert schedule_penalty(sc.gains["AVNTSMC"], Weights(roughness=1.0)) is None
    np.testing.assert_allclose(float(schedule_penalty(sg, Weights(roughness=0.25))),
                               0.25 * _numpy_roughness(w), rtol=1e-12)


def test_roughness_gradient_matches_closed_form_and_finite_differences():
    rng = np.random.default_rng(4)
    sc = get_scenario("arm")
    w0 = _random_weights(rng, 6, 2, ("lam", "d2"))
    knots = np.linspace(0, 1, 6)

    def pen(w):
        return schedule_penalty(scheduled_gains(sc.gains["AVNTSMC"], knots, tuple(w),
                                                weights=w), Weights(roughness=0.7))

    g = jax.grad(pen)({k: jnp.asarray(v) for k, v in w0.items()})
    for k, w in w0.items():
        d = np.diff(w, axis=0)  # dR/dw_j = 2 (w_j - w_{j-1}) - 2 (w_{j+1} - w_j)
        closed = 2 * 0.7 * (np.vstack([np.zeros((1, 2)), d]) - np.vstack([d, np.zeros((1, 2))]))
        np.testing.assert_allclose(np.asarray(g[k]), closed, rtol=1e-12, atol=1e-14)
        h = 1e-6
        for idx in [(0, 0), (2, 1), (5, 0)]:
            up = {a: b.copy() for a, b in w0.items()}
            dn = {a: b.copy() for a, b in w0.items()}
            up[k][idx] += h
            dn[k][idx] -= h
            fd = (float(pen(up)) - float(pen(dn))) / (2 * h)
            np.testing.assert_allclose(float(g[k][idx]), fd, rtol=1e-6, atol=1e-8)


@pytest.fixture(scope="module")
def problems():
    """The same 3-knot scheduled problem (2 realizations, 20 ms) without and with roughness."""
    sc = get_scenario("arm")
    g = sc.gains["AVNTSMC"]._replace(varsigma=jnp.full(2, 0.05))
    par = parameterize(g, schedule={"knots": 3, "fields": ["lam", "d1"]}, horizon=0.02)
    unc = default_uncertainty(sc)
    tr = sample_realizations(unc, jax.random.key(0), 2, sc)
    va = sample_realizations(unc, jax.random.key(1), 2, sc)
    def make(r):
        return TuningProblem(sc, par, tr, va, weights=Weights(settle_time=0.0, roughness=r),
                             train_horizon=0.02, validate_horizon=0.02)

    return par, make(0.0), make(2.0)


def _rough_point(par):
    raw = to_raw(par)
    rng = np.random.default_rng(5)
    raw[SCHEDULE_KEY] = {k: jnp.asarray(0.2 * rng.normal(size=np.shape(v)))
                         for k, v in raw[SCHEDULE_KEY].items()}
    expect = 2.0 * _numpy_roughness(raw[SCHEDULE_KEY])
    assert expect > 0
    return raw, expect


@pytest.mark.slow  # the default run's time on a fresh machine: the penalty itself is checked
# against NumPy and finite differences above
def test_problem_objectives_add_the_penalty(problems):
    par, plain, rough = problems
    raw, expect = _rough_point(par)
    # forward training risk of K candidates
    stack = jax.tree_util.tree_map(lambda v: jnp.stack([v, v]), raw)
    np.testing.assert_allclose(rough.train_losses(stack) - plain.train_losses(stack), expect,
                               rtol=1e-9)
    # the validation objective, with the penalty reported as its own term
    v0, t0, _ = plain.objective(to_gains(par, raw))
    v1, t1, _ = rough.objective(to_gains(par, raw))
    np.testing.assert_allclose(v1 - v0, expect, rtol=1e-9)
    assert ROUGHNESS_TERM not in t0 and t1[ROUGHNESS_TERM] == pytest.approx(expect, rel=1e-9)


@pytest.mark.slow
def test_problem_gradient_adds_the_penalty_gradient(problems):
    """The pathwise gradient: the penalty's closed-form gradient on the weights only."""
    par, plain, rough = problems
    raw, expect = _rough_point(par)
    s0, s1 = plain.value_and_grad(raw), rough.value_and_grad(raw)
    np.testing.assert_allclose(float(s1.loss) - float(s0.loss), expect, rtol=1e-9)
    for k in par.free:
        np.testing.assert_allclose(np.asarray(s1.grad[k]), np.asarray(s0.grad[k]), rtol=1e-12)
    for k, w in raw[SCHEDULE_KEY].items():
        w = np.asarray(w)
        d = np.diff(w, axis=0)
        closed = 2 * 2.0 * (np.vstack([np.zeros((1, 2)), d]) - np.vstack([d, np.zeros((1, 2))]))
        np.testing.assert_allclose(np.asarray(s1.grad[SCHEDULE_KEY][k])
                                   - np.asarray(s0.grad[SCHEDULE_KEY][k]), closed,
                                   rtol=1e-7, atol=1e-9)


def test_roughness_weight_is_checked():
    with pytest.raises(ValueError, match="roughness"):
        Weights(roughness=-1.0).check()
