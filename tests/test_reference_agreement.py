"""The JAX closed loop against an independent plain-NumPy implementation (docs/equations.md §4-6).

The sampled loops are chaotic at round-off level, so trajectories are compared
only over each loop's deterministic window, measured at run time in the NumPy
implementation (``chaos.reference_window``: the initial angles perturbed by 1e-13,
the first sample at which q moves by 1e-9).
"""

import numpy as np
import pytest
import reference_numpy as ref
from chaos import TOL, reference_window

from vntsmc_jax import paper
from vntsmc_jax.plants import two_link_arm


def _jax_run(name, horizon, coriolis="paper", **ctrl_and_loop):
    ctrl_opts = {k: ctrl_and_loop.pop(k) for k in ("norm", "coriolis_velocity")
                 if k in ctrl_and_loop}
    loop = paper.closed_loop(name, horizon=horizon, coriolis=coriolis, **ctrl_opts, **ctrl_and_loop)
    tr = loop(*paper.arguments(name))
    return {k: np.asarray(v) for k, v in tr._asdict().items()}


def _window(name, horizon, minimum, **kw):
    """The reference run and its deterministic window (samples)."""
    return reference_window(ref.PAPER_CONTROLLER_KIND[name], ref.PAPER_GAINS[name], horizon,
                            minimum=minimum, **kw)


@pytest.mark.parametrize("name", paper.CONTROLLERS)
def test_paper_controllers_match_numpy_reference_over_deterministic_window(name):
    horizon = 1.0 if name != "AVNTSMC" else 0.3
    # The window must be a real stretch of the run: 0.3 s (NTSMC), 30 ms (AVNTSMC).
    a, window = _window(name, horizon, minimum=600 if name != "AVNTSMC" else 60)
    j = _jax_run(name, horizon)
    m = np.arange(a["t"].size) < window
    np.testing.assert_array_equal(j["t"], a["t"])
    for key_j, key_r in (("x1", "q"), ("x1d", "qd"), ("e", "e")):
        np.testing.assert_allclose(j[key_j][m], a[key_r][m], rtol=0, atol=TOL, err_msg=key_j)
    # Rates separate a little earlier than angles near the window's end.
    np.testing.assert_allclose(j["x2"][m], a["dq"][m], rtol=0, atol=1e-6)
    # The torque is a high-gain function of the state (slope ~1/ς² in the boundary
    # layer), so it is compared over the first half of the window.
    h = np.arange(a["t"].size) < window // 2
    scale = np.maximum(1.0, np.abs(a["tau"][h]))
    assert np.max(np.abs(j["u"][h] - a["tau"][h]) / scale) < 1e-6
    np.testing.assert_allclose(j["b_hat"][m], a["bhat"][m], rtol=1e-8, atol=1e-9)
    assert np.max(np.abs(j["u"])) <= paper.SATURATION


@pytest.mark.parametrize(
    "options",
    [
        {"coriolis": "christoffel"},
        {"coriolis_velocity": "desired"},
        {"norm": "fro"},
        {"integrator": "euler", "substeps": 3},
        {"substeps": 2},
    ],
    ids=lambda o: "-".join(f"{k}={v}" for k, v in o.items()),
)
@pytest.mark.parametrize("name", ["NTSMC2", "AVNTSMC"])
def test_spec_options_match_numpy_reference(name, options):
    horizon = 0.05  # compared up to its window, at least 50 samples
    a, window = _window(name, horizon, minimum=50, **options)
    j = _jax_run(name, horizon, **dict(options))
    m = slice(0, window)
    np.testing.assert_allclose(j["x1"][m], a["q"][m], rtol=0, atol=TOL)
    np.testing.assert_allclose(j["x2"][m], a["dq"][m], rtol=0, atol=1e-7)


def test_statistics_agree_past_the_window():
    """Past the deterministic window only statistics are comparable (NTSMC2 tracks)."""
    horizon = 3.0
    a = ref.simulate_reference("ntsmc", ref.PAPER_GAINS["NTSMC2"], horizon)
    j = _jax_run("NTSMC2", horizon)
    late = a["t"] >= 1.5
    rms_ref = np.sqrt(np.mean(a["e"][late] ** 2, axis=0))
    rms_jax = np.sqrt(np.mean(j["e"][late] ** 2, axis=0))
    np.testing.assert_allclose(rms_jax, rms_ref, rtol=0.25)
    assert np.all(rms_jax < 0.05)


def test_general_n_order_path_matches_numpy_reference():
    """The autodiff/solve path, not the mechanical shortcut, against the reference."""
    from vntsmc_jax import ClosedLoop, avntsmc

    plant = two_link_arm()
    loop = ClosedLoop(plant, avntsmc(plant, structure="general"), paper.reference, horizon=0.03,
                      saturation=80.0)
    tr = loop(*paper.arguments("AVNTSMC"))
    a, window = _window("AVNTSMC", 0.03, minimum=50)
    np.testing.assert_allclose(np.asarray(tr.x1)[:window], a["q"][:window], rtol=0, atol=TOL)
