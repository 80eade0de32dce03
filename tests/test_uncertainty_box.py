"""The uncertainty box: the sampler is the box's map at the z it drew; checks and names."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vntsmc_jax import get_scenario
from vntsmc_jax.uncertainty import (
    Noise,
    ParamSpread,
    Payload,
    Sinusoid,
    Step,
    Uncertainty,
    default_uncertainty,
    describe,
    latent_of_key,
    noise_bound,
    physical,
    realization,
    sample_realizations,
    scale_uncertainty,
    uncertainty_box,
)

ARM = get_scenario("arm")
SPACECRAFT = get_scenario("spacecraft")


def _rows(box, z):
    return jax.vmap(lambda zz: realization(box, zz))(jnp.asarray(z))


def _assert_rows_equal(sampled, mapped, *, rtol=1e-14):
    paths = jax.tree_util.tree_leaves_with_path(sampled)
    for (path, a), b in zip(paths, jax.tree.leaves(mapped), strict=True):
        if not jnp.issubdtype(a.dtype, jnp.floating):
            continue  # the measurement key: the box fixes it
        a, b = np.asarray(a), np.asarray(b)
        assert a.shape == b.shape, path
        finite = np.isfinite(a)
        np.testing.assert_array_equal(finite, np.isfinite(b), err_msg=str(path))
        np.testing.assert_allclose(b[finite], a[finite], rtol=rtol, atol=1e-300,
                                   err_msg=str(path))


@pytest.mark.parametrize("scenario", [pytest.param(ARM, id="arm"), pytest.param(
    SPACECRAFT, id="spacecraft", marks=pytest.mark.slow)])  # slow: the default run's time
@pytest.mark.parametrize("scale", [1.0, 1.5])
def test_sampler_is_the_map_at_its_draws(scenario, scale):
    """sample_realizations == realization(box, z) at the z the sampler drew (rtol 1e-14),
    the stress set's scale included."""
    key = jax.random.fold_in(jax.random.key(7), 3)
    box = uncertainty_box(scenario, scale=scale)
    u = scale_uncertainty(default_uncertainty(scenario), scale)
    sampled = sample_realizations(u, key, 6, scenario, start=2)
    z = latent_of_key(box, key, 6, start=2)
    assert z.shape == (6, box.dim) and np.all(np.abs(z) <= 1.0)
    _assert_rows_equal(sampled, _rows(box, z))


def test_every_field_kind_normal_and_step():
    """A model with every field (normal spreads, independent, model params, step): the same
    equality, and the normal spread's z = ±1 is its ±3σ cut."""
    u = Uncertainty(
        true_params=(ParamSpread("k1", 0.05, "normal"), ParamSpread("k4", 0.2)),
        model_params=(ParamSpread("k2", 0.1, independent=True),),
        payload=Payload(0.3), x1_spread=(0.1, 0.0), x2_spread=(0.2, 0.1),
        initial_distribution="normal", sinusoid=Sinusoid((1.0, 0.5), (0.5, 5.0), 2),
        noise=Noise((0.3, 0.1), 10.0, 3), step=Step((2.0, 1.0), (0.5, 1.5)),
        x1_std=(1e-3, 1e-3))
    key = jax.random.key(11)
    box = uncertainty_box(ARM, u, scale=1.5)
    sampled = sample_realizations(scale_uncertainty(u, 1.5), key, 5, ARM)
    _assert_rows_equal(sampled, _rows(box, latent_of_key(box, key, 5)))
    # the ±3σ cut: z = +1 on k1 is k1 (1 + 3 · 0.075) (no payload: z = -1 is 0 kg)
    z = np.zeros(box.dim)
    z[box.index("k1")] = 1.0
    z[box.index("payload")] = -1.0
    k1 = float(realization(box, z).true_params.k1)
    assert k1 == pytest.approx(float(ARM.true_params.k1) * (1 + 3 * 0.075), rel=1e-14)
    assert "step.time" in box.names and "model.k2" in box.names
    # the step at z = -1 switches on at the start of its range, height -h
    z[box.index("step.time")] = -1.0
    z[box.index("step.height[0]")] = -1.0
    d = realization(box, z).disturbance_params
    assert float(d.step_time) == pytest.approx(0.5)
    assert float(d.step_height[0]) == pytest.approx(-3.0)
    assert noise_bound(box) == pytest.approx((0.45 * np.sqrt(6), 0.15 * np.sqrt(6)))


def test_scale_as_an_argument_is_the_box_of_that_scale():
    """realization(box, z, scale=s) equals the realization of the box of the model scaled
    beforehand (scale_uncertainty, the box at scale 1): to the last bit with a concrete s,
    to rounding traced under jit (one trace for two scales; the compiler may fuse a
    multiply and an add); the family of a box leaves its scale out."""
    u = Uncertainty(
        true_params=(ParamSpread("k1", 0.05, "normal"), ParamSpread("k4", 0.2)),
        payload=Payload(0.3), x1_spread=(0.1, 0.0), x2_spread=(0.2, 0.1),
        sinusoid=Sinusoid((1.0, 0.5), (0.5, 5.0), 2), noise=Noise((0.3, 0.1), 10.0, 3),
        step=Step((2.0, 1.0), (0.5, 1.5)), x1_std=(1e-3, 1e-3))
    box = uncertainty_box(ARM, u)
    z = latent_of_key(box, jax.random.key(5), 3)
    traces = []

    @jax.jit
    def mapped(s, zz):
        traces.append(1)
        return jax.vmap(lambda row: realization(box, row, scale=s))(zz)

    for s in (1.5, 0.7):
        want = _rows(uncertainty_box(ARM, scale_uncertainty(u, s)), z)  # pre-scaled model
        assert uncertainty_box(ARM, u, scale=s).family == box.family
        _assert_rows_equal(want, mapped(jnp.asarray(s), z))
        got = jax.vmap(lambda row, s=s: realization(box, row, scale=s))(jnp.asarray(z))
        for a, b in zip(jax.tree.leaves(want), jax.tree.leaves(got), strict=True):
            if jnp.issubdtype(a.dtype, jnp.floating):
                np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert len(traces) == 1
    with pytest.raises(ValueError, match="scale"):
        realization(box, z[0], scale=-1.0)
    with pytest.raises(ValueError, match="spread"):
        realization(box, z[0], scale=6.0)  # k4's spread 1.2: refused as for the box


def test_measurement_noise_key_is_fixed_or_off():
    box = uncertainty_box(SPACECRAFT)
    z = np.zeros(box.dim)
    r1, r2 = realization(box, z), realization(box, z)
    np.testing.assert_array_equal(jax.random.key_data(r1.measurement_params.key),
                                  jax.random.key_data(r2.measurement_params.key))
    assert float(r1.measurement_params.x1_std[0]) == pytest.approx(1e-5)
    off = uncertainty_box(SPACECRAFT, measurement_seed=None)
    assert float(jnp.max(realization(off, z).measurement_params.x1_std)) == 0.0


def test_gradient_of_the_map_is_finite_and_exact():
    """d k4 / d z_k4 = k4 · spread (the affine map), through jax.grad."""
    box = uncertainty_box(ARM)
    i = box.index("k4")
    g = jax.grad(lambda z: realization(box, z).true_params.k4)(jnp.zeros(box.dim))
    assert np.all(np.isfinite(np.asarray(g)))
    assert float(g[i]) == pytest.approx(float(ARM.true_params.k4) * 0.2, rel=1e-12)


def test_bad_input_is_a_clear_error():
    box = uncertainty_box(ARM)
    with pytest.raises(ValueError, match="shape"):
        realization(box, np.zeros(box.dim + 1))
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        realization(box, np.full(box.dim, 1.5))
    with pytest.raises(ValueError, match="finite"):
        realization(box, np.full(box.dim, np.nan))
    with pytest.raises(ValueError, match="unknown uncertainty coordinate 'k9'"):
        box.index("k9")
    with pytest.raises(ValueError, match="unknown uncertainty coordinate"):
        describe(box, np.zeros(box.dim), names=["payload", "mass"])
    for bad in (0.0, -1.0, float("nan"), float("inf"), "2"):
        with pytest.raises(ValueError, match="scale"):
            uncertainty_box(ARM, scale=bad)


def test_names_describe_physical_hash():
    box = uncertainty_box(ARM, scale=1.5)
    assert len(set(box.names)) == box.dim == 48
    assert hash(box) == hash(uncertainty_box(ARM, scale=1.5))
    assert box == uncertainty_box(ARM, scale=1.5) and box != uncertainty_box(ARM)
    z = np.zeros(box.dim)
    z[box.index("k4")] = -1.0
    z[box.index("payload")] = 1.0
    text = describe(box, z, names=["k4", "payload", "sin.freq[0,1]"])
    assert text == {"k4": "-30.0 %", "payload": "0.3 kg", "sin.freq[0,1]": "2.75 Hz"}
    p = physical(box, z)
    json.dumps(p, allow_nan=False)
    assert p["payload_kg"] == pytest.approx(0.3)
    r = realization(box, z)
    assert p["true_params"]["k4"] == pytest.approx(float(r.true_params.k4))
    assert p["disturbance"]["sinusoid"]["frequency_hz"][0][1] == pytest.approx(2.75)
    assert len(p["disturbance"]["noise"]["phase_rad"]) == 8
