"""Closed-form derivatives of the sliding surface's fractional powers (``_POWERS_JVP``).

The custom JVP must give the values of the plain powers bit for bit, and derivatives equal
to plain autodiff to round-off, on the primitive and through a short closed loop; the loop
gradient is also checked against central finite differences on a smooth horizon.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vntsmc_jax import (
    MetricsConfig,
    Uncertainty,
    _controllers,
    batch_metrics,
    default_uncertainty,
    get_scenario,
    sample_realizations,
    study_loop,
)


@pytest.fixture
def powers_jvp():
    """Switch the closed-form derivatives on for the programs traced in the test."""
    def use(on: bool):
        _controllers._POWERS_JVP = on
        jax.clear_caches()
    yield use
    _controllers._POWERS_JVP = False
    jax.clear_caches()


def test_primitive_values_and_derivatives():
    rng = np.random.default_rng(0)
    de = jnp.asarray(np.concatenate([rng.normal(size=64) * 10.0 ** rng.integers(-6, 2, 64),
                                     [0.0, -0.0, 1e-30, -1e-12]]))
    r = jnp.asarray(rng.uniform(0.55, 0.95, de.shape))
    plain = _controllers._surface_powers_plain(de, r)
    closed = _controllers._surface_powers_jvp(de, r)
    for a, b in zip(plain, closed, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    t_de = jnp.asarray(rng.normal(size=de.shape))
    t_r = jnp.asarray(rng.normal(size=de.shape))
    _, tp = jax.jvp(_controllers._surface_powers_plain, (de, r), (t_de, t_r))
    _, tc = jax.jvp(_controllers._surface_powers_jvp, (de, r), (t_de, t_r))
    for a, b in zip(tp, tc, strict=True):
        a, b = np.asarray(a), np.asarray(b)
        assert np.all(np.isfinite(b))
        np.testing.assert_allclose(b, a, rtol=1e-13, atol=0.0)
    # reverse mode (the custom JVP transposed) against the plain VJP
    cot = tuple(jnp.asarray(rng.normal(size=de.shape)) for _ in range(3))
    gp = jax.vjp(_controllers._surface_powers_plain, de, r)[1](cot)
    gc = jax.vjp(_controllers._surface_powers_jvp, de, r)[1](cot)
    for a, b in zip(gp, gc, strict=True):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-13, atol=1e-300)


def _loop_loss(horizon: float, batch: int = 2):
    sc = get_scenario("arm")
    base = default_uncertainty(sc)
    unc = Uncertainty(true_params=base.true_params, x1_spread=base.x1_spread,
                      x2_spread=base.x2_spread)
    gains = sc.gains["AVNTSMC"]
    loop = study_loop(sc, gains, horizon=horizon)
    real = sample_realizations(unc, jax.random.key(1), batch, sc)
    config = MetricsConfig(settle_time=0.5 * horizon)

    def loss(g):
        m = batch_metrics(loop, g, real, config)
        return jnp.mean(jnp.sum(m.rms_error_settled, axis=-1))

    return loss, gains


# Two gradient compilations of a loop for a switch that is off by default (~40 s on 2
# cores): slow; the primitive's test above stays in the default run.
@pytest.mark.slow
def test_loop_gradient_matches_plain_autodiff_and_differences(powers_jvp):
    loss, gains = _loop_loss(horizon=0.02)
    powers_jvp(False)
    v0, g0 = jax.jit(jax.value_and_grad(loss))(gains)
    f0 = jax.jit(loss)(gains)
    powers_jvp(True)
    v1, g1 = jax.jit(jax.value_and_grad(loss))(gains)
    f1 = jax.jit(loss)(gains)
    assert float(v1) == float(v0) and float(f1) == float(f0)  # forward bit for bit
    for name, a, b in zip(gains._fields, g0, g1, strict=True):
        a, b = np.asarray(a), np.asarray(b)
        scale = np.max(np.abs(a))
        assert np.max(np.abs(b - a)) <= 1e-12 * scale, name
    # central differences of the (exact, forward) loss on a few gains, against the largest
    # gradient component (the loss is computed to ~1e-16 relative, so a small component's
    # difference quotient is mostly round-off)
    f = jax.jit(loss)
    scale = max(float(np.max(np.abs(np.asarray(a)))) for a in g1)
    for name in ("lam", "p", "b3_0"):
        for i in range(2):
            base = getattr(gains, name)
            h = 1e-5 * abs(float(base[i]))
            up = gains._replace(**{name: base.at[i].add(h)})
            dn = gains._replace(**{name: base.at[i].add(-h)})
            fd = (float(f(up)) - float(f(dn))) / (2 * h)
            ad = float(np.asarray(getattr(g1, name))[i])
            assert abs(ad - fd) <= 1e-5 * abs(fd) + 1e-7 * scale, (name, i, ad, fd)
