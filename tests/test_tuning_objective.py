"""The engine's metrics against NumPy on the recorded trajectory; the objective's terms; risk."""

import jax.numpy as jnp
import numpy as np

from tuning.objective import Weights, loss_terms, risk_weights
from tuning.problem import take
from vntsmc_jax import MetricsConfig, get_scenario, run_metrics, study_loop
from vntsmc_jax.uncertainty import DisturbanceParams, nominal_realizations


def _run(sc, loop, g, real, cfg):
    m = run_metrics(loop, g, real.true_params, real.model_params, real.x0,
                    real.disturbance_params, real.measurement_params, cfg, truncate=40)
    tr = loop(g, real.true_params, real.model_params, real.x0, real.disturbance_params)
    return m, tr


def test_metrics_match_recorded_trajectory():
    sc = get_scenario("arm")
    g = sc.gains["AVNTSMC"]._replace(varsigma=jnp.full(2, 0.05))
    loop = study_loop(sc, g, horizon=0.2)
    real = take(nominal_realizations(sc, 1), 0)
    dist = DisturbanceParams(jnp.asarray([[1.0, 2.0]]), jnp.asarray([[3.0, 1.0]]),
                             jnp.asarray([[0.1, 0.2]]), jnp.asarray([0.5, -0.5]),
                             jnp.asarray(0.1))
    real = real._replace(disturbance_params=dist)
    m, tr = _run(sc, loop, g, real, MetricsConfig(settle_time=0.05))
    t, e, u, ur = (np.asarray(a) for a in (tr.t, tr.e, tr.u, tr.u_raw))
    after = t >= 0.05 - 1e-12
    T = len(t) * sc.sampling_period
    np.testing.assert_allclose(m.mse_settled, (e[after] ** 2).mean(0), rtol=1e-10)
    np.testing.assert_allclose(m.max_error_settled, np.abs(e[after]).max(0), rtol=1e-12)
    np.testing.assert_allclose(m.torque_variation, np.abs(np.diff(u, axis=0)).sum(0) / T,
                               rtol=1e-10)
    np.testing.assert_allclose(m.torque_sq_variation,
                               (np.diff(u, axis=0) ** 2).sum(0) / (sc.sampling_period * T),
                               rtol=1e-10)
    rho = np.maximum(np.abs(ur) / 80.0 - 1, 0)
    np.testing.assert_allclose(m.saturation_excess, (rho / (1 + rho)).mean(0), rtol=1e-10,
                               atol=1e-15)
    np.testing.assert_allclose(m.effort, ((u / 80.0) ** 2).mean(0), rtol=1e-10)
    assert not bool(m.diverged)


def test_loop_without_saturation_has_no_saturation_or_normalized_effort_terms():
    """Regression: without a limit every |u| > 1 used to count as saturated (ū = 1)."""
    sc = get_scenario("arm")
    g = sc.gains["AVNTSMC"]._replace(varsigma=jnp.full(2, 0.05))
    loop = study_loop(sc, g, horizon=0.05, saturation=None)
    real = take(nominal_realizations(sc, 1), 0)
    m, tr = _run(sc, loop, g, real, MetricsConfig(settle_time=0.01))
    u = np.asarray(tr.u)
    assert np.abs(u).max() > 1.0  # torques well above 1 N·m
    np.testing.assert_array_equal(np.asarray(m.saturated_fraction), 0.0)
    np.testing.assert_array_equal(np.asarray(m.saturation_excess), 0.0)
    np.testing.assert_allclose(m.effort, (u ** 2).mean(0), rtol=1e-10)
    terms = loss_terms(m, Weights(effort=1.0, settle_time=0.01))
    assert float(terms["saturation"]) == 0.0
    np.testing.assert_allclose(float(terms["effort"]), (u ** 2).mean(), rtol=1e-10)


def test_cvar_weights_pick_worst():
    losses = jnp.asarray([3.0, 9.0, 1.0, 7.0, jnp.nan, 2.0, 5.0, 4.0])
    w = risk_weights(losses, Weights(risk="cvar", alpha=0.25))
    expect = np.zeros(8)
    expect[[1, 4]] = 0.5  # NaN counts as the worst, then 9
    np.testing.assert_allclose(np.asarray(w), expect)
    np.testing.assert_allclose(np.asarray(risk_weights(losses, Weights())), np.full(8, 1 / 8))


def _failure_metrics(worst, diverged):
    from vntsmc_jax import Metrics

    n = len(worst)
    m = Metrics(*(jnp.zeros((n, 2)) for _ in Metrics._fields))
    return m._replace(max_error_settled=jnp.stack([jnp.asarray(worst) * 0.5,
                                                   jnp.asarray(worst)], axis=-1),
                      diverged=jnp.asarray(diverged))


def test_failure_surrogate_keeps_the_value_and_has_the_sigmoids_slope():
    """Value bit for bit; gradient in the worst error the closed form
    ``w_div s (1 − s) / (width · worst)``, ``s = sigmoid(log(worst / L) / width)``; none for
    diverged runs or non-finite errors, and no NaN anywhere."""
    import jax

    from tuning.objective import failure_surrogate
    from vntsmc_jax import failures

    w = Weights(lost_error=0.5)
    width = 0.7
    diverged = np.array([False, False, False, True, False])

    def term(worst):
        m = _failure_metrics(worst, diverged)
        exact = w.divergence * failures(m, w.lost_error).failed.astype(worst.dtype)
        return exact, failure_surrogate(exact, m, w, width)

    worst = jnp.array([0.1, 0.5, 2.0, 3.0, jnp.nan])
    exact, smooth = term(worst)
    np.testing.assert_array_equal(np.asarray(smooth), np.asarray(exact))
    g = np.asarray(jax.grad(lambda x: jnp.sum(term(x)[1]))(worst))
    x = np.array([0.1, 0.5, 2.0])
    s = 1 / (1 + np.exp(-np.log(x / 0.5) / width))
    np.testing.assert_allclose(g[:3], w.divergence * s * (1 - s) / (width * x), rtol=1e-12)
    assert g[3] == 0 and g[4] == 0 and np.all(np.isfinite(g))
    # off: the exact term itself; and without a lost_error nothing is lost to smooth
    m = _failure_metrics(worst, diverged)
    assert failure_surrogate(exact, m, w, 0.0) is exact
    assert failure_surrogate(exact, m, Weights(lost_error=None), width) is exact


def test_failure_width_is_checked():
    import pytest

    from tuning.problem import GradientOptions

    assert GradientOptions(failure_width=0.5).check().failure_width == 0.5
    for bad in (-1.0, float("nan"), float("inf"), "1"):
        with pytest.raises(ValueError, match="failure_width"):
            GradientOptions(failure_width=bad).check()
