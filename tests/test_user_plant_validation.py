"""A user plant with wrong shapes or a singular ∂f1/∂x2 · G_0 gets an error naming it."""

import jax.numpy as jnp
import pytest

import vntsmc_jax as vj

N = 2
GAINS = vj.ntsmc_gains(9, 5, 1.0, 1e-3, 1.0, 0.0, 0.0, n=N)
X0 = vj.PlantState(jnp.asarray([0.2, -0.1]), jnp.asarray([0.0, 0.3]))
PARAMS = {"k": jnp.asarray(2.0)}


def _f1(params, x1, x2):
    del params, x1
    return x2


def _f2(params, x1, x2):
    del x2
    return -params["k"] * x1


def _G(params, x1, x2):
    del params, x1, x2
    return jnp.eye(N)


def _plant(**override):
    fns = dict(f1=_f1, f2=_f2, G=_G)
    fns.update(override)
    return vj.Plant(n=N, name="toy", **fns)


def _loop(plant):
    return vj.ClosedLoop(plant, vj.ntsmc(plant), lambda t: vj.ReferenceSample(
        jnp.zeros(N), jnp.zeros(N), jnp.zeros(N)), num_steps=5, sampling_period=1e-3)


_RET = r"\(params, x1, x2\) returned shape "
BAD_SHAPES = [
    ("f1", lambda p, x1, x2: x2[:1], "f1" + _RET + r"\(1,\), expected \(2,\)"),
    ("f2", lambda p, x1, x2: jnp.sum(x1), "f2" + _RET + r"\(\), expected \(2,\)"),
    ("G", lambda p, x1, x2: jnp.ones(N), "G" + _RET + r"\(2,\), expected \(2, 2\)"),
    ("G", lambda p, x1, x2: jnp.eye(3), "G" + _RET + r"\(3, 3\), expected \(2, 2\)"),
]


@pytest.mark.parametrize("fname,fn,message", BAD_SHAPES)
def test_wrong_shapes_name_the_function_and_the_shape(fname, fn, message):
    plant = _plant(**{fname: fn})
    with pytest.raises(ValueError, match="toy: " + message):
        vj.check_plant(plant, PARAMS, *X0)
    with pytest.raises(ValueError, match=message):
        _loop(plant)(GAINS, PARAMS, PARAMS, X0)


def test_a_function_that_fails_to_trace_is_named():
    plant = _plant(f2=lambda p, x1, x2: p["missing"] * x1)
    with pytest.raises(ValueError, match=r"toy: f2\(params, x1, x2\) failed"):
        vj.check_plant(plant, PARAMS, *X0)


def test_wrong_jacobian_fn_shapes_are_named():
    plant = _plant()._replace(jacobian_fn=lambda p, x1, x2: (jnp.eye(N), jnp.eye(3)))
    with pytest.raises(ValueError, match=r"jacobian_fn\(params, x1, x2\) returned shapes"):
        vj.check_plant(plant, PARAMS, *X0)


def test_singular_input_channel_at_the_start():
    """f1 = x1 ⊙ x2 has ∂f1/∂x2 = diag(x1): singular where a component of x1 is 0."""
    plant = _plant(f1=lambda p, x1, x2: x1 * x2)
    x0 = vj.PlantState(jnp.asarray([0.0, 1.0]), jnp.asarray([0.1, 0.1]))
    with pytest.raises(ValueError, match=r"∂f1/∂x2 · G \(2x2\) is singular at the initial state"):
        vj.check_plant(plant, PARAMS, *x0)
    with pytest.raises(ValueError, match="singular"):
        _loop(plant)(GAINS, PARAMS, PARAMS, x0)
    # The same plant away from the singular set passes.
    vj.check_plant(plant, PARAMS, jnp.asarray([0.5, 1.0]), jnp.asarray([0.1, 0.1]))


def test_singular_model_input_matrix():
    plant = _plant(G=lambda p, x1, x2: jnp.asarray([[1.0, 2.0], [0.5, 1.0]]) * p["k"])
    with pytest.raises(ValueError, match="singular values"):
        vj.check_plant(plant, PARAMS, *X0)


def test_non_finite_values_are_named():
    plant = _plant(f2=lambda p, x1, x2: x1 / 0.0)
    with pytest.raises(ValueError, match=r"toy: f2\(params, x1, x2\) is not finite"):
        vj.check_plant(plant, PARAMS, *X0)


def test_good_user_plant_passes_and_runs():
    traj = _loop(_plant())(GAINS, PARAMS, PARAMS, X0)
    assert traj.e.shape == (5, N)
