"""Checks that follow from the theory (docs/equations.md §8) and from the arm's mechanics."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vntsmc_jax import (
    ClosedLoop,
    PlantState,
    avntsmc,
    avntsmc_gains,
    ntsmc,
    ntsmc_gains,
    paper,
    sinusoid_reference,
)
from vntsmc_jax.plants import PAPER_TRUE_PARAMS, arm_energy, two_link_arm
from vntsmc_jax.plants.arm2dof import mass_matrix

ARM = two_link_arm()
ZERO_REF = sinusoid_reference(jnp.zeros(2), jnp.ones(2))


def test_mass_matrix_symmetric_positive_definite():
    rng = np.random.default_rng(0)
    for q in rng.uniform(-np.pi, np.pi, size=(50, 2)):
        M = np.asarray(mass_matrix(PAPER_TRUE_PARAMS, jnp.asarray(q)))
        np.testing.assert_array_equal(M, M.T)
        assert np.min(np.linalg.eigvalsh(M)) > 0


@pytest.mark.parametrize("form", ["christoffel", "paper"])
def test_mdot_minus_2c_skew_only_for_christoffel(form):
    plant = two_link_arm(form)
    rng = np.random.default_rng(1)
    worst = 0.0
    for q, dq in zip(rng.uniform(-3, 3, (20, 2)), rng.uniform(-3, 3, (20, 2)), strict=True):
        q, dq = jnp.asarray(q), jnp.asarray(dq)
        Mdot = jax.jvp(lambda qq: mass_matrix(PAPER_TRUE_PARAMS, qq), (q,), (dq,))[1]
        N = np.asarray(Mdot - 2 * plant.mechanical.coriolis(PAPER_TRUE_PARAMS, q, dq))
        worst = max(worst, np.max(np.abs(N + N.T)))
    if form == "christoffel":
        assert worst < 1e-12
    else:
        assert worst > 1e-2


@pytest.mark.parametrize("form", ["christoffel", "paper"])
def test_energy_conserved_without_torque_only_for_christoffel(form):
    plant = two_link_arm(form)
    from vntsmc_jax import rk4

    step = rk4(lambda x, t: plant.dynamics(PAPER_TRUE_PARAMS, x, jnp.zeros(2)), 1e-3)
    x = PlantState(jnp.asarray([0.5, 0.5]), jnp.asarray([2.2, 0.0]))

    @jax.jit
    def run(x):
        return jax.lax.fori_loop(0, 2000, lambda i, x: step(x, i * 1e-3), x)

    e0 = float(arm_energy(PAPER_TRUE_PARAMS, *x))
    x2 = run(x)
    drift = abs(float(arm_energy(PAPER_TRUE_PARAMS, *x2)) - e0)
    if form == "christoffel":
        assert drift < 1e-8
    else:
        assert drift > 1e-2


def _random_states(k, seed=0):
    rng = np.random.default_rng(seed)
    return [PlantState(jnp.asarray(rng.uniform(-2, 2, 2)), jnp.asarray(rng.uniform(-3, 3, 2)))
            for _ in range(k)]


@pytest.mark.parametrize("norm", ["2", "fro"])
@pytest.mark.parametrize("cv", ["measured", "desired"])
@pytest.mark.parametrize("law", [ntsmc, avntsmc])
def test_general_n_order_path_equals_manipulator_closed_form(law, cv, norm):
    name = "AVNTSMC" if law is avntsmc else "NTSMC2"
    gains = paper.GAINS[name]._replace(varsigma=jnp.asarray([0.05, 0.2]))
    fast = law(ARM, norm=norm, coriolis_velocity=cv, structure="auto")
    general = law(ARM, norm=norm, coriolis_velocity=cv, structure="general")
    for k, x in enumerate(_random_states(8)):
        ref = paper.reference(jnp.asarray(0.1 * k))
        st = fast.init(gains)
        u1, s1, _ = fast.step(gains, st, x, ref, paper.MODEL_PARAMS, 5e-4)
        u2, s2, _ = general.step(gains, st, x, ref, paper.MODEL_PARAMS, 5e-4)
        np.testing.assert_allclose(np.asarray(u2), np.asarray(u1), rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(np.asarray(s2.b_hat), np.asarray(s1.b_hat), rtol=1e-12)


def test_ntsmc_equals_avntsmc_with_zero_rates():
    b = (2.4, 5.4, 0.27)
    g_n = ntsmc_gains(9, 5, 1.0, 1e-3, *b, n=2)
    g_a = avntsmc_gains(9, 5, 1.0, 1e-3, 0.0, 0.0, 0.0, b[0], b[1], b[2], n=2)
    tn = paper.closed_loop(g_n, horizon=0.3)(g_n, *paper.arguments()[1:])
    ta = paper.closed_loop(g_a, horizon=0.3)(g_a, *paper.arguments()[1:])
    np.testing.assert_allclose(np.asarray(ta.x1), np.asarray(tn.x1), rtol=0, atol=1e-10)
    np.testing.assert_allclose(np.asarray(ta.u), np.asarray(tn.u), rtol=1e-8, atol=1e-8)
    np.testing.assert_array_equal(np.asarray(ta.b_hat[-1]), np.asarray(tn.b_hat[-1]))


def _on_surface_start(e0, lam, r):
    # s = e + λ sig(ε', r) = 0  =>  ε' = -sig(e/λ, 1/r)
    e0 = np.asarray(e0)
    return -np.sign(e0) * np.abs(e0 / lam) ** (1 / r)


def test_finite_time_formula_26_from_the_sliding_surface():
    """On s = 0, ε' = -sig(ε/λ, q/p): ε reaches 0 at t_s = λ^(q/p) p/(p-q) |ε0|^(1-q/p)."""
    p, q, lam = 9.0, 5.0, np.asarray([1.0, 0.6])
    r = p / q
    e0 = np.asarray([0.1, -0.2])
    de0 = _on_surface_start(e0, lam, r)
    g = ntsmc_gains(9, 5, lam, 1e-2, 1.0, 0.0, 0.0, n=2)
    dt = 2e-5
    loop = ClosedLoop(ARM, ntsmc(ARM), ZERO_REF, horizon=1.0, sampling_period=dt, record_every=10)
    tr = loop(g, PAPER_TRUE_PARAMS, PAPER_TRUE_PARAMS, (jnp.asarray(e0), jnp.asarray(de0)))
    t, e = np.asarray(tr.t), np.asarray(tr.e)
    t_s = lam ** (q / p) * p / (p - q) * np.abs(e0) ** (1 - q / p)
    # Closed-form solution on the surface,
    # ε(t) = sign(ε0) (|ε0|^(1-q/p) - (1-q/p) t / λ^(q/p))^(p/(p-q))
    base = np.clip(np.abs(e0) ** (1 - q / p) - (1 - q / p) * t[:, None] / lam ** (q / p), 0, None)
    exact = np.sign(e0) * base ** (p / (p - q))
    np.testing.assert_allclose(e, exact, atol=2e-3)
    for i in range(2):
        # Time the exact solution takes to fall to a small level, against the simulation.
        level = 1e-3
        t_level = lam[i] ** (q / p) * (np.abs(e0[i]) ** (1 - q / p) - level ** (1 - q / p)) / (
            1 - q / p)
        reached = t[np.nonzero(np.abs(e[:, i]) < level)[0][0]]
        assert abs(reached - t_level) < 0.02 * t_s[i], (i, reached, t_level, t_s[i])
        # ... and it then stays at zero (finite time, not asymptotic).
        assert np.all(np.abs(e[t > t_s[i] + 0.02, i]) < 1e-4)


def test_lyapunov_function_decreases_in_reaching_phase():
    """δ = 0, no saturation, ς → 0: V_i = s_i²/2 is non-increasing while s_i ≠ 0 (21)."""
    g = ntsmc_gains(9, 5, 1.0, 1e-6, 5.0, 0.0, 0.0, n=2)
    loop = ClosedLoop(ARM, ntsmc(ARM), paper.reference, horizon=0.02, sampling_period=1e-6)
    tr = loop(g, PAPER_TRUE_PARAMS, PAPER_TRUE_PARAMS, paper.X0)
    s = np.asarray(tr.s)
    de = np.asarray(tr.x2) - np.asarray(jax.vmap(paper.reference)(tr.t).dx1d)
    sxi = np.abs(s) * np.abs(de) ** (9 / 5 - 1)
    # Reaching phase: while every |s_i ξ_i| stays well outside the boundary layer ς and
    # |s_i| outside the band where Δs per sample (~ Ts/|s_i|) exceeds |s_i|; there the
    # sampled loop leaves the continuous-time argument (and ς → 0 is singular,
    # docs/equations.md §4).
    near = np.nonzero((np.min(sxi, axis=1) < 1e3 * 1e-6) | (np.min(np.abs(s), axis=1) < 0.05))[0]
    end = near[0]
    assert end > 300
    V = 0.5 * s[:end] ** 2
    dV = np.diff(V, axis=0)
    assert np.all(dV <= 1e-12), np.max(dV)
    assert np.all(V[-1] < V[0])


def test_avntsmc_lyapunov_estimates_monotone():
    """(33)-(35): the rates are non-negative, so b̂ never decreases."""
    tr = paper.closed_loop("AVNTSMC", horizon=0.5)(*paper.arguments("AVNTSMC"))
    assert np.all(np.diff(np.asarray(tr.b_hat), axis=0) >= 0)


def _rk4_error(method, dt):
    from vntsmc_jax import make_integrator

    f = lambda x, t: ARM.dynamics(PAPER_TRUE_PARAMS, x, jnp.asarray([3.0 * jnp.sin(t), 1.0]))  # noqa: E731
    step = make_integrator(f, dt, method)
    n = int(round(0.5 / dt))
    x = paper.X0
    x = jax.jit(lambda x: jax.lax.fori_loop(0, n, lambda i, x: step(x, i * dt), x))(x)
    return x


@pytest.mark.parametrize("method,order", [("rk4", 4), ("euler", 1)])
def test_integrator_convergence_order(method, order):
    exact = _rk4_error("rk4", 1e-5).x1
    dts = np.asarray([0.02, 0.01, 0.005, 0.0025]) if method == "rk4" else np.asarray(
        [2e-3, 1e-3, 5e-4, 2.5e-4])
    errs = [float(jnp.max(jnp.abs(_rk4_error(method, dt).x1 - exact))) for dt in dts]
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert abs(slope - order) < 0.25, (slope, errs)
