"""The spacecraft scenario's default uncertainty model."""

import jax
import jax.numpy as jnp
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


def test_spacecraft_rows_depend_on_key_and_index_alone():
    sc = get_scenario("spacecraft")
    unc = default_uncertainty(sc)

    def leaves(r):
        return [np.asarray(jax.random.key_data(v))
                if jnp.issubdtype(v.dtype, jax.dtypes.prng_key) else np.asarray(v)
                for v in jax.tree.leaves(r)]

    whole = leaves(sample_realizations(unc, jax.random.key(2), 10, sc))
    part = leaves(sample_realizations(unc, jax.random.key(2), 4, sc, start=6))
    for w, p in zip(whole, part, strict=True):
        np.testing.assert_array_equal(w[6:], p)
