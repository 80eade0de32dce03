"""The MRP spacecraft plant against closed forms, quaternions, finite differences and invariants."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vntsmc_jax import PlantState, rk4
from vntsmc_jax.plants.spacecraft import (
    MODEL_PARAMS,
    TRUE_PARAMS,
    inertia_matrix,
    mrp_jacobians,
    mrp_kinematics,
    rigid_spacecraft,
    spacecraft_params,
)

RNG = np.random.default_rng(6)
SIGMAS = [np.zeros(3), *RNG.uniform(-0.6, 0.6, size=(5, 3))]


def _np_skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


@pytest.mark.parametrize("sigma", SIGMAS)
def test_b_matches_the_printed_closed_form(sigma):
    s2 = sigma @ sigma
    want = 0.25 * ((1 - s2) * np.eye(3) + 2 * _np_skew(sigma) + 2 * np.outer(sigma, sigma))
    np.testing.assert_allclose(np.asarray(mrp_kinematics(jnp.asarray(sigma))), want, rtol=0,
                               atol=1e-15)
    # B is a scaled rotation: Bᵀ B = ((1 + σᵀσ)/4)² I, so J2 G_0 is never singular.
    B = np.asarray(mrp_kinematics(jnp.asarray(sigma)))
    np.testing.assert_allclose(B.T @ B, ((1 + s2) / 4) ** 2 * np.eye(3), rtol=0, atol=1e-15)


@pytest.mark.parametrize("sigma", SIGMAS)
def test_mrp_rate_equals_the_quaternion_route(sigma):
    """σ = q_v / (1 + q_0) with quaternion kinematics q' = ½ q ⊗ (0, ω): an independent σ'."""
    omega = RNG.normal(size=3)
    s2 = sigma @ sigma
    q0, qv = (1 - s2) / (1 + s2), 2 * sigma / (1 + s2)
    dq0 = -0.5 * qv @ omega
    dqv = 0.5 * (q0 * omega + np.cross(qv, omega))
    dsigma = dqv / (1 + q0) - qv * dq0 / (1 + q0) ** 2
    got = rigid_spacecraft().f1(TRUE_PARAMS, jnp.asarray(sigma), jnp.asarray(omega))
    np.testing.assert_allclose(np.asarray(got), dsigma, rtol=1e-13, atol=1e-15)


def test_constant_rate_rotation_has_the_closed_form_mrp():
    """Spinning at constant ω from σ = 0 gives σ(t) = tan(|ω| t / 4) ω/|ω| (θ = |ω| t)."""
    omega = jnp.asarray([0.3, -0.5, 0.8])
    step = rk4(lambda s, t: mrp_kinematics(s) @ omega, 1e-3)
    sigma = jax.lax.fori_loop(0, 3000, lambda i, s: step(s, 0.0), jnp.zeros(3))
    w = float(jnp.linalg.norm(omega))
    want = np.tan(w * 3.0 / 4) * np.asarray(omega) / w
    np.testing.assert_allclose(np.asarray(sigma), want, rtol=1e-11, atol=0)


@pytest.mark.parametrize("sigma", SIGMAS[1:4])
def test_jacobians_autodiff_and_closed_form_match_finite_differences(sigma):
    plant = rigid_spacecraft()
    sigma = jnp.asarray(sigma)
    omega = jnp.asarray(RNG.normal(size=3))
    f1 = lambda a, b: np.asarray(plant.f1(TRUE_PARAMS, jnp.asarray(a), jnp.asarray(b)))  # noqa: E731
    h = 1e-6
    eye = np.eye(3)
    fd1 = np.stack([(f1(sigma + h * eye[j], omega) - f1(sigma - h * eye[j], omega)) / (2 * h)
                    for j in range(3)], axis=1)
    fd2 = np.stack([(f1(sigma, omega + h * eye[j]) - f1(sigma, omega - h * eye[j])) / (2 * h)
                    for j in range(3)], axis=1)
    assert np.abs(fd1).max() > 0.05  # J1 = ∂f1/∂x1 really is nonzero here
    for J1, J2 in (plant.jacobians(TRUE_PARAMS, sigma, omega, autodiff=True),
                   mrp_jacobians(TRUE_PARAMS, sigma, omega)):
        np.testing.assert_allclose(np.asarray(J1), fd1, rtol=0, atol=1e-9)
        np.testing.assert_allclose(np.asarray(J2), fd2, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(J2), np.asarray(mrp_kinematics(sigma)), atol=1e-15)


def test_euler_equations_match_numpy():
    plant = rigid_spacecraft()
    sigma, omega, u = (RNG.normal(size=3) * 0.3 for _ in range(3))
    J = np.asarray(inertia_matrix(TRUE_PARAMS))
    np.testing.assert_allclose(J, J.T)
    want = np.linalg.solve(J, -np.cross(omega, J @ omega) + np.asarray(TRUE_PARAMS.bias_torque) + u)
    got = plant.x2_dot(TRUE_PARAMS, jnp.asarray(sigma), jnp.asarray(omega), jnp.asarray(u))
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(np.asarray(plant.G(TRUE_PARAMS, sigma, omega)), np.linalg.inv(J),
                               rtol=1e-13, atol=1e-16)


def test_torque_free_motion_conserves_energy_and_momentum_magnitude():
    plant = rigid_spacecraft()
    params = TRUE_PARAMS._replace(bias_torque=jnp.zeros(3))  # products of inertia kept
    J = inertia_matrix(params)
    x = PlantState(jnp.asarray([0.1, -0.2, 0.05]), jnp.asarray([0.3, 0.1, -0.4]))
    step = rk4(lambda xs, t: plant.dynamics(params, xs, jnp.zeros(3)), 1e-2)
    xT = jax.lax.fori_loop(0, 2000, lambda i, xs: step(xs, 0.0), x)
    energy = lambda w: 0.5 * w @ J @ w  # noqa: E731
    momentum = lambda w: jnp.linalg.norm(J @ w)  # noqa: E731
    assert abs(float(energy(xT.x2) / energy(x.x2)) - 1) < 1e-9
    assert abs(float(momentum(xT.x2) / momentum(x.x2)) - 1) < 1e-9
    assert float(jnp.abs(xT.x2 - x.x2).max()) > 0.05  # it did tumble


def test_params_differ_strongly_per_axis_and_model_is_wrong():
    inertia = np.asarray(TRUE_PARAMS.inertia)
    assert inertia.max() / inertia.min() >= 10
    ratio = np.asarray(MODEL_PARAMS.inertia) / inertia
    assert np.all(np.abs(ratio - 1) >= 0.1)


def test_spacecraft_params_validation():
    with pytest.raises(ValueError, match="inertia must have shape"):
        spacecraft_params([1.0, 2.0])
    with pytest.raises(ValueError, match="not positive definite"):
        spacecraft_params([1.0, 1.0, 1.0], products=[2.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="not finite"):
        spacecraft_params([1.0, np.nan, 1.0])
