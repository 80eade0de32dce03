"""The NumPy loop behind ``speedup_vs_numpy`` computes the study's closed loop.

``vntsmc_cli.jobs.bench.numpy_rollout`` (the denominator of the benchmark's speedup) is
checked against the independent implementation of ``tests/reference_numpy.py`` and against
the batched JAX loop it is compared with, on the benchmark's own realization (perturbed
true parameters and initial state), with the same gains, parameters and initial state.

The paper's gains chatter and the loop is chaotic at round-off level: the loops agree to
round-off for a while, then a switching event amplifies any difference by many orders of
magnitude.  The comparisons with the paper's gains therefore cover only the samples before
the NumPy loop's deterministic window ends, measured at run time (``chaos``: the same loop
with the initial angles perturbed by 1e-13 rad, until it moves by more than 1e-9 rad); the
window must hold at least 50 samples.  With ς = 0.05 the loop is smooth: the perturbed loop
stays within 1e-9 rad for the whole second (2000 samples) compared.
"""

import jax
import numpy as np
import pytest
import reference_numpy as ref
from chaos import TOL, deterministic_window

from vntsmc_cli.jobs.bench import numpy_rollout
from vntsmc_jax import (
    Uncertainty,
    batch_trajectories,
    default_uncertainty,
    get_scenario,
    sample_realizations,
    study_loop,
)

K = ("k1", "k2", "k3", "k4", "k5")
#: Samples simulated (ς = 0.05: all of them are compared; the paper's ς: up to the window).
STEPS = {None: 400, 0.05: 2000}


@pytest.fixture(scope="module")
def bench_case():
    """What ``run_benchmark`` feeds the NumPy loop: realization 0 of key 0."""
    sc = get_scenario("arm")
    base = default_uncertainty(sc)
    unc = Uncertainty(true_params=base.true_params, x1_spread=base.x1_spread,
                      x2_spread=base.x2_spread)
    r1 = sample_realizations(unc, jax.random.key(0), 1, sc)
    kt = [float(np.asarray(getattr(r1.true_params, f))[0]) for f in K]
    km = [float(np.asarray(getattr(sc.model_params, f))) for f in K]
    assert kt != km  # a perturbed plant, not the nominal one
    return sc, r1, kt, km, np.asarray(r1.x0.x1[0]), np.asarray(r1.x0.x2[0])


def _gains(sc, varsigma):
    g = sc.gains["AVNTSMC"]
    if varsigma is not None:
        g = g._replace(varsigma=np.full(2, varsigma))
    return g, {k: np.asarray(v, float) for k, v in g._asdict().items()}


def _window(bench_case, gd, varsigma):
    """``numpy_rollout``'s errors and deterministic window on the benchmark's realization."""
    _, _, kt, km, q0, dq0 = bench_case
    steps = STEPS[varsigma]
    e, window = deterministic_window(lambda q: numpy_rollout(gd, kt, km, q, dq0, steps), q0)
    if varsigma is not None:
        assert window == steps  # smooth: the perturbation is never amplified past 1e-9
    return e, window


@pytest.mark.parametrize("varsigma", [None, 0.05])
def test_numpy_rollout_matches_the_reference_implementation(bench_case, varsigma):
    sc, _, kt, km, q0, dq0 = bench_case
    _, gd = _gains(sc, varsigma)
    e, window = _window(bench_case, gd, varsigma)
    steps = STEPS[varsigma]
    out = ref.simulate_reference("avntsmc", {k: v.tolist() for k, v in gd.items()},
                                 steps * 5e-4, q0=q0, dq0=dq0, k_true=kt, k_model=km)
    assert e.shape == out["e"].shape == (steps, 2)
    np.testing.assert_allclose(e[:window], out["e"][:window], rtol=0, atol=TOL)
    assert np.max(np.abs(e[:window])) > 1e-2  # it tracks a moving reference, not zero


@pytest.mark.parametrize("varsigma", [None, 0.05])
def test_numpy_rollout_matches_the_benchmarked_jax_loop(bench_case, varsigma):
    sc, r1, kt, km, q0, dq0 = bench_case
    g, gd = _gains(sc, varsigma)
    e, window = _window(bench_case, gd, varsigma)
    loop = study_loop(sc, g, horizon=STEPS[varsigma] * 5e-4)
    traj = jax.jit(batch_trajectories, static_argnums=0)(loop, g, r1)
    np.testing.assert_allclose(np.asarray(traj.e[0])[:window], e[:window], rtol=0, atol=TOL)
