"""Tests of vntsmc_cli.jobs.explore, the notebooks' helpers (against independent computations)."""

import jax
import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from vntsmc_cli.jobs import explore  # noqa: E402
from vntsmc_jax import get_scenario  # noqa: E402
from vntsmc_jax.uncertainty import (  # noqa: E402
    Noise,
    ParamSpread,
    Payload,
    Sinusoid,
    Step,
    Uncertainty,
    UncertaintyError,
    default_uncertainty,
    sample_realizations,
)

REPORT = ("# Title\n\nintro\n\n## Claims\n\n| a | b |\n|---|---|\n\n"
          "## Next\nx\n### sub\n## Last\nend\n")


def test_report_section_cuts_at_the_next_level_two_heading():
    assert explore.report_section(REPORT, "Claims") == "## Claims\n\n| a | b |\n|---|---|"
    assert explore.report_section(REPORT, "Next") == "## Next\nx\n### sub"
    assert explore.report_section(REPORT, "Last") == "## Last\nend"
    with pytest.raises(KeyError, match="Missing.*Claims"):
        explore.report_section(REPORT, "Missing")


FULL = Uncertainty(
    true_params=(ParamSpread("k1", 0.1), ParamSpread("k4", 0.2, independent=True)),
    model_params=(ParamSpread("k2", 0.05),),
    payload=Payload(0.3),
    x1_spread=(0.1, 0.05),
    x2_spread=(0.2, 0.1),
    sinusoid=Sinusoid((2.0, 1.0), (0.5, 5.0), 2),
    noise=Noise((0.5, 0.2), 20.0, 4),
    step=Step((1.0, 0.5), (0.5, 1.0)),
    x1_std=(1e-3, 2e-3),
    x2_std=(1e-2, 0.0),
)


def _deviation(r, nominal):
    """Realizations minus the nominal case, as a flat dict of numpy arrays."""
    d = {f"true.{k}": np.asarray(v) - np.asarray(getattr(nominal.true_params, k))
         for k, v in r.true_params._asdict().items()}
    d.update({f"model.{k}": np.asarray(v) - np.asarray(getattr(nominal.model_params, k))
              for k, v in r.model_params._asdict().items()})
    d["x1"] = np.asarray(r.x0.x1) - np.asarray(nominal.x0.x1)
    d["x2"] = np.asarray(r.x0.x2) - np.asarray(nominal.x0.x2)
    d["amplitude"] = np.asarray(r.disturbance_params.amplitude)
    d["step_height"] = np.asarray(r.disturbance_params.step_height)
    d["x1_std"] = np.asarray(r.measurement_params.x1_std)
    d["x2_std"] = np.asarray(r.measurement_params.x2_std)
    return d


def test_scale_uncertainty_scales_every_spread_and_nothing_else():
    u2 = explore.scale_uncertainty(FULL, 2.0)
    assert [p.spread for p in u2.true_params] == [0.2, 0.4]
    assert u2.true_params[1].independent and u2.model_params[0].spread == 0.1
    assert u2.payload.mass == 0.6 and u2.payload.l1 is None
    assert u2.x1_spread == (0.2, 0.1) and u2.x2_spread == (0.4, 0.2)
    assert u2.sinusoid == Sinusoid((4.0, 2.0), (0.5, 5.0), 2)
    assert u2.noise == Noise((1.0, 0.4), 20.0, 4)
    assert u2.step == Step((2.0, 1.0), (0.5, 1.0))
    assert u2.x1_std == (2e-3, 4e-3) and u2.x2_std == (2e-2, 0.0)
    assert explore.scale_uncertainty(FULL, 1.0) == FULL
    assert explore.scale_uncertainty(Uncertainty(), 3.0) == Uncertainty()


def test_scaled_samples_deviate_linearly_with_common_random_numbers():
    sc = get_scenario("arm")
    key = jax.random.key(3)
    nominal = sample_realizations(Uncertainty(), key, 1, sc)
    nominal = jax.tree.map(lambda v: v[0], nominal)
    r1 = sample_realizations(FULL, key, 6, sc)
    r2 = sample_realizations(explore.scale_uncertainty(FULL, 2.0), key, 6, sc)
    r0 = sample_realizations(explore.scale_uncertainty(FULL, 0.0), key, 6, sc)
    d1, d2, d0 = (_deviation(r, nominal) for r in (r1, r2, r0))
    for k in d1:
        np.testing.assert_allclose(d2[k], 2.0 * d1[k], rtol=1e-12, atol=1e-12, err_msg=k)
        np.testing.assert_allclose(d0[k], 0.0, atol=1e-12, err_msg=k)
    assert np.abs(d1["true.k4"]).max() > 0 and np.abs(d1["x1"]).max() > 0
    # frequencies, phases and switch-on times are not spreads: unchanged
    for f in ("omega", "phase", "step_time"):
        np.testing.assert_array_equal(getattr(r2.disturbance_params, f),
                                      getattr(r1.disturbance_params, f))


def test_scale_uncertainty_rejects_bad_factors_and_too_wide_spreads():
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="factor"):
            explore.scale_uncertainty(FULL, bad)
    with pytest.raises(TypeError):
        explore.scale_uncertainty({"x1_spread": 1}, 2.0)
    sc = get_scenario("arm")
    too_wide = explore.scale_uncertainty(default_uncertainty(sc), 5.0)  # k4: 0.2 -> 1.0
    with pytest.raises(UncertaintyError, match="k4"):
        sample_realizations(too_wide, jax.random.key(0), 2, sc)


def test_percentile_band_matches_numpy_percentiles():
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 1.0, 11)
    y = rng.normal(size=(50, 11))
    fig, ax = plt.subplots()
    med, (lo, hi), (ilo, ihi) = explore.percentile_band(ax, t, y, label="run")
    np.testing.assert_allclose(med, np.median(y, axis=0))
    np.testing.assert_allclose(lo, [np.percentile(c, 5) for c in y.T])
    np.testing.assert_allclose(ihi, [np.percentile(c, 75) for c in y.T])
    assert np.all(lo <= ilo) and np.all(ilo <= med) and np.all(med <= ihi) and np.all(ihi <= hi)
    np.testing.assert_allclose(ax.lines[0].get_ydata(), med)
    assert len(ax.collections) == 2
    with pytest.raises(ValueError, match="y must be"):
        explore.percentile_band(ax, t, y[:, :5])
    plt.close(fig)


def test_grouped_bars_heights_and_positions():
    fig, ax = plt.subplots()
    vals = {"a": {"x": 1.0, "y": 2.0}, "b": {"x": 3.0, "y": 4.0}, "c": {"x": 5.0, "y": 6.0}}
    bars = explore.grouped_bars(ax, vals, log=True)
    assert [[r.get_height() for r in b] for b in bars] == [[1.0, 3.0, 5.0], [2.0, 4.0, 6.0]]
    centers = [[r.get_x() + r.get_width() / 2 for r in b] for b in bars]
    np.testing.assert_allclose(centers, [[-0.2, 0.8, 1.8], [0.2, 1.2, 2.2]])
    assert ax.get_yscale() == "log"
    with pytest.raises(ValueError, match="same series"):
        explore.grouped_bars(ax, {"a": {"x": 1}, "b": {"y": 2}})
    plt.close(fig)


def test_plot_trajectory_draws_each_dof_and_clips_large_errors():
    class Traj:
        t = np.linspace(0.0, 1.0, 5)
        e = np.stack([np.zeros(5), np.array([0.0, 0.1, 5.0, 0.1, 0.0])], axis=1)
        u = np.ones((5, 2))

    fig = explore.plot_trajectory(Traj, title="demo")
    ax1, ax2 = fig.axes
    np.testing.assert_array_equal(ax1.lines[1].get_ydata(), Traj.e[:, 1])
    assert len(ax2.lines) == 2
    assert ax1.get_ylim() == (-1.0, 1.0)
    assert any("max |e| = 5" in txt.get_text() for txt in ax1.texts)
    plt.close(fig)
