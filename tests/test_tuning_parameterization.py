"""Parameterization: constraints by construction (SPEC 9), round trips, clear errors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tuning.parameterization import parameterize, raw_from_json, raw_to_json, to_gains, to_raw
from vntsmc_jax import GainsError, paper, validate_gains


@pytest.mark.parametrize("name", ["AVNTSMC", "NTSMC1"])
@pytest.mark.parametrize("mapping", ["log", "softplus"])
def test_any_theta_gives_valid_gains(name, mapping):
    g0 = paper.GAINS[name]
    par = parameterize(g0, map=mapping)
    key = jax.random.PRNGKey(3)
    for scale in (1.0, 10.0, 30.0):
        key, sub = jax.random.split(key)
        raw = {k: scale * jax.random.normal(jax.random.fold_in(sub, i), jnp.shape(v))
               for i, (k, v) in enumerate(to_raw(par).items())}
        g = to_gains(par, raw)
        validate_gains(g, 2)  # raises on any violated constraint
        assert np.all(np.asarray(g.lam) > 0) and np.all(np.asarray(g.varsigma) > 0)
        np.testing.assert_array_equal(np.asarray(g.p), np.asarray(g0.p))
        np.testing.assert_array_equal(np.asarray(g.q), np.asarray(g0.q))


@pytest.mark.parametrize("mapping", ["log", "softplus"])
def test_round_trip(mapping):
    g0 = paper.GAINS["AVNTSMC"]
    par = parameterize(g0, free=["lam", "varsigma", "d1", "d2", "d3", "b1_0"], map=mapping)
    g = to_gains(par, to_raw(par))
    for k in par.free:
        np.testing.assert_allclose(np.asarray(getattr(g, k)), np.asarray(getattr(g0, k)),
                                   rtol=1e-12)
    back = raw_from_json(par, raw_to_json(to_raw(par)))
    for k in par.free:
        np.testing.assert_array_equal(np.asarray(back[k]), np.asarray(to_raw(par)[k]))


def test_log_map_is_exp():
    par = parameterize(paper.GAINS["AVNTSMC"])
    raw = to_raw(par)
    np.testing.assert_allclose(np.asarray(raw["lam"]), np.log([1.0, 1.0]))
    np.testing.assert_allclose(np.asarray(raw["d1"]), np.log([10.0, 1.8]))


def test_errors():
    g0 = paper.GAINS["AVNTSMC"]
    with pytest.raises(GainsError, match="discrete"):
        parameterize(g0, free=["p"])
    with pytest.raises(GainsError, match="not a tunable"):
        parameterize(g0, free=["b1"])
    with pytest.raises(GainsError, match="map"):
        parameterize(g0, map="relu")
    par = parameterize(g0)
    with pytest.raises(ValueError, match="expected"):
        raw_from_json(par, {"lam": [0.0, 0.0]})
