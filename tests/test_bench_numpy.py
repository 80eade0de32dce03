"""The NumPy loop behind ``speedup_vs_numpy`` computes the study's closed loop.

``vntsmc_cli.benchmark.numpy_rollout`` (the denominator of the benchmark's speedup) is
checked against the independent implementation of ``tests/reference_numpy.py`` and against
the batched JAX loop it is compared with, on the benchmark's own realization (perturbed
true parameters and initial state), with the same gains, parameters and initial state.

The paper's gains chatter and the loop is chaotic at round-off level: on this realization
the two NumPy loops first differ by more than 1e-9 rad at sample 318 (identical before), the
JAX loop and the NumPy loop first differ at all at sample 128 (XLA rounds differently), so
the comparisons with the paper's gains cover 200 and 100 samples.  With ς = 0.05 the loop is
smooth and they cover 2000 samples (1 s; measured differences 1e-17 and 7e-16 rad).
"""

import jax
import numpy as np
import pytest
import reference_numpy as ref

from vntsmc_cli.benchmark import numpy_rollout
from vntsmc_jax import (
    Uncertainty,
    batch_trajectories,
    default_uncertainty,
    get_scenario,
    sample_realizations,
    study_loop,
)

K = ("k1", "k2", "k3", "k4", "k5")
TOL = 1e-9  # rad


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


@pytest.mark.parametrize("varsigma, steps", [(None, 200), (0.05, 2000)])
def test_numpy_rollout_matches_the_reference_implementation(bench_case, varsigma, steps):
    sc, _, kt, km, q0, dq0 = bench_case
    _, gd = _gains(sc, varsigma)
    e = numpy_rollout(gd, kt, km, q0, dq0, steps)
    out = ref.simulate_reference("avntsmc", {k: v.tolist() for k, v in gd.items()},
                                 steps * 5e-4, q0=q0, dq0=dq0, k_true=kt, k_model=km)
    assert e.shape == out["e"].shape == (steps, 2)
    np.testing.assert_allclose(e, out["e"], rtol=0, atol=TOL)
    assert np.max(np.abs(e)) > 1e-2  # it tracks a moving reference, not zero


@pytest.mark.parametrize("varsigma, steps", [(None, 100), (0.05, 2000)])
def test_numpy_rollout_matches_the_benchmarked_jax_loop(bench_case, varsigma, steps):
    sc, r1, kt, km, q0, dq0 = bench_case
    g, gd = _gains(sc, varsigma)
    loop = study_loop(sc, g, horizon=steps * 5e-4)
    traj = jax.jit(batch_trajectories, static_argnums=0)(loop, g, r1)
    e = numpy_rollout(gd, kt, km, q0, dq0, steps)
    np.testing.assert_allclose(np.asarray(traj.e[0]), e, rtol=0, atol=TOL)
