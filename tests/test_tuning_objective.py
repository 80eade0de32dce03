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
