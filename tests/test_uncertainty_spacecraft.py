"""The spacecraft scenario's default uncertainty model."""

import jax
import numpy as np

from vntsmc_jax import default_uncertainty, get_scenario, sample_realizations


def test_spacecraft_default_uncertainty_spreads():
    sc = get_scenario("spacecraft")
    unc = default_uncertainty(sc)
    assert unc.has_measurement_noise
    r = sample_realizations(unc, jax.random.key(3), 256, sc)
    ratio = np.asarray(r.true_params.inertia) / np.asarray(sc.true_params.inertia)
    assert ratio.shape == (256, 3)
    assert np.all(np.abs(ratio - 1) <= 0.1 + 1e-12)
    assert np.std(ratio[:, 0] - ratio[:, 1]) > 0.01  # one factor per axis
    dx = np.asarray(r.x0.x1) - np.asarray(sc.x0.x1)
    assert np.all(np.abs(dx) <= 0.02 + 1e-12) and np.max(np.abs(dx)) > 0.015
    # The controller's model stays the scenario's model.
    np.testing.assert_array_equal(np.asarray(r.model_params.inertia)[0],
                                  np.asarray(sc.model_params.inertia))
