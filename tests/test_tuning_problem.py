"""The tuning problem's gradient and the batched evaluator over it, on short real loops.

``TuningProblem.value_and_grad`` against central finite differences (also where the torque
saturates, and why the straight-through surrogate is not the default), and
``ProblemEvaluator``: its batched rows equal the problem's own value and gradient, and each
``(K, grad)`` shape is traced once whatever the points.
"""


import jax
import jax.numpy as jnp
import numpy as np
import pytest
from problems import small_arm_problem

from tuning.evaluator import ProblemEvaluator
from tuning.gradcheck import gradient_check
from tuning.objective import Weights
from tuning.parameterization import parameterize, to_raw
from tuning.problem import GradientOptions, TuningProblem
from vntsmc_jax import default_uncertainty, get_scenario, sample_realizations


class CountingProblem(TuningProblem):
    """A :class:`TuningProblem` that counts how often its per-realization loss is traced.

    ``_per_realization`` is the Python body of every jitted gradient program (the problem's
    own ``value_and_grad`` and the evaluator's batched one): it runs once per trace, never
    when a compiled program is called again.
    """

    traces = 0

    def _per_realization(self, raw, real):
        self.traces += 1
        return super()._per_realization(raw, real)


@pytest.fixture(scope="module")
def small_problem():
    """Widened paper gains (ς = 0.05) on 2 realizations and a 0.04 s window, exact gradient."""
    return small_arm_problem(2, GradientOptions(truncate=0, grad_eps=0.0, saturation="exact"),
                             cls=CountingProblem)


def test_gradient_matches_central_differences(small_problem):
    rows = gradient_check(small_problem, to_raw(small_problem.par), h=1e-5)
    assert len(rows) == 10
    big = [r for r in rows if abs(r["finite_difference"]) > 1e-6]
    assert big, "the check must exercise non-trivial derivatives"
    for r in big:
        assert r["rel_error"] < 1e-4, r


def test_value_and_grad_is_traced_once_for_new_points(small_problem):
    pb = small_problem
    raw0 = to_raw(pb.par)
    pb.value_and_grad(raw0)
    before = pb.traces
    assert before >= 1
    for shift in (0.1, -0.2):
        sv = pb.value_and_grad({k: v + shift for k, v in raw0.items()})
        assert np.isfinite(float(sv.loss)) and int(sv.kept) == 2
    assert pb.traces == before  # new θ, same shapes: no retrace, no recompile


def test_evaluator_rows_are_the_problems_value_and_grad(small_problem):
    pb = small_problem
    ev = ProblemEvaluator(pb)
    assert ev.dim == 10
    before = pb.traces
    assert ev.compile(3, True) > 0.0
    assert pb.traces == before + 1  # one trace for the (K = 3, grad) program
    assert ev.compile(3, True) == 0.0  # compiled once per shape
    rng = np.random.default_rng(0)
    for _ in range(2):  # new points, same shape: the compiled program, no new trace
        pts = ev.theta0[None] + 0.1 * rng.standard_normal((3, ev.dim))
        f, g = ev.value_and_grad(pts)
        assert f.shape == (3,) and g.shape == (3, ev.dim)
    assert pb.traces == before + 1
    assert set(ev.compile_times) == {(3, True)} and ev.used == {(3, True)}
    for j in range(3):
        sv = pb.value_and_grad(ev.raw(pts[j]))
        np.testing.assert_allclose(f[j], float(sv.loss), rtol=1e-10)
        np.testing.assert_allclose(g[j], ev.flatten(sv.grad), rtol=1e-8, atol=1e-12)


@pytest.mark.slow  # the default run's time on a fresh machine: the batched rows' test covers the
# same value and gradient
def test_a_one_point_gradient_query_is_the_problems_value_and_grad(small_problem):
    pb = small_problem
    ev = ProblemEvaluator(pb)  # one point: the problem's program, without a candidate vmap
    theta = ev.theta0 + 0.05
    f, g = ev.value_and_grad(theta[None])
    assert f.shape == (1,) and g.shape == (1, ev.dim)
    sv = pb.value_and_grad(ev.raw(theta))
    np.testing.assert_allclose(f[0], float(sv.loss), rtol=1e-13)
    np.testing.assert_allclose(g[0], ev.flatten(sv.grad), rtol=1e-12, atol=1e-15)


@pytest.fixture(scope="module")
def saturated_problem():
    """Widened paper gains (ς × 243) on a 0.05 s window in which joint 1 saturates."""
    sc = get_scenario("arm")
    g = sc.gains["AVNTSMC"]._replace(varsigma=jnp.full(2, 0.243))
    unc = default_uncertainty(sc)
    tr = sample_realizations(unc, jax.random.key(0), 1, sc)

    def make(**gradient):
        return TuningProblem(sc, parameterize(g), tr, tr, weights=Weights(settle_time=0.0),
                             train_horizon=0.05, validate_horizon=0.05,
                             gradient=GradientOptions(**gradient))

    return make


# A saturating loop's value_and_grad and its finite differences (about 45 s of compiling on
# 2 cores): slow; the exact gradient against central differences runs by default above.
@pytest.mark.slow
def test_default_gradient_is_exact_where_the_torque_saturates(saturated_problem):
    pb = saturated_problem()  # the defaults: exact saturation gradient, grad_eps = 0
    raw = to_raw(pb.par)
    sat = pb.metrics(pb.par.template, pb.train, "train").saturated_fraction
    assert float(np.mean(np.max(sat, axis=-1))) > 0.05  # joint 1 saturates
    rows = gradient_check(pb, raw, h=1e-5)
    big = [r for r in rows if abs(r["finite_difference"]) > 1e-4]
    assert len(big) >= 5
    assert max(r["rel_error"] for r in big) < 1e-3
    # The straight-through surrogate is an option, not the default, for this reason:
    st = saturated_problem(saturation="straight_through")
    g_st = st.value_and_grad(raw).grad
    err = [abs(float(np.asarray(g_st[r["name"]])[tuple(r["index"])]) - r["finite_difference"])
           / abs(r["finite_difference"]) for r in big]
    assert max(err) > 0.1


# The evaluation split over two host devices: tests/test_two_host_devices.py.
