"""`vntsmc reproduce` on every horizon: runs shorter than 1.5 s (no error after 1.5 s to draw
on the ς sweep's log axis) and horizons it must refuse, with the option named."""

import json
import math

import matplotlib
import numpy as np
import pytest

from vntsmc_cli import main
from vntsmc_jax import paper, save_gains

matplotlib.use("Agg")


def _report(horizon, error_after_1_5s):
    """A report with the reproduction's variants, its ς sweep's error ``error_after_1_5s``."""
    from vntsmc_cli.jobs.reproduce import VARIANTS
    from vntsmc_jax import gains_to_dict

    metrics = {name: {"max_error_after_1_5s": [error_after_1_5s] * 2,
                      "torque_tv_per_s": [100.0 * (j + 1), 1.0]}
               for j, name in enumerate(paper.CONTROLLERS)}
    variants = [{"variant": label, "options": options, "varsigma": vs, "metrics": metrics}
                for label, options, vs in VARIANTS[1:]]
    return {"horizon_s": horizon, "metrics": metrics, "variants": variants,
            "gains": {k: gains_to_dict(g) for k, g in paper.GAINS.items()}}


def _texts(ax):
    return [t.get_text() for t in ax.texts]


def test_sweep_of_runs_shorter_than_1_5s_keeps_a_linear_error_axis_with_a_note():
    import matplotlib.pyplot as plt

    from vntsmc_cli.jobs.reproduce_plots import draw_varsigma_sweep

    fig = draw_varsigma_sweep(_report(0.5, math.nan))
    fig.canvas.draw()  # where "Data cannot be log-scaled" used to be raised
    err, tv = fig.axes[:2]
    assert err.get_yscale() == "linear" and tv.get_yscale() == "log"
    assert _texts(err) == ["no error after 1.5 s: the runs last 0.5 s"] and not _texts(tv)
    assert err.get_xscale() == tv.get_xscale() == "log"
    assert err.get_xlim() == tv.get_xlim()
    plt.close(fig)


@pytest.mark.parametrize("value, note", [(0.0, "no positive values: linear axis"),
                                         (math.nan, "no values to draw")])
def test_sweep_panel_with_nothing_positive_says_so(value, note):
    import matplotlib.pyplot as plt

    from vntsmc_cli.jobs.reproduce_plots import draw_varsigma_sweep

    fig = draw_varsigma_sweep(_report(6.0, value))
    fig.canvas.draw()
    assert fig.axes[0].get_yscale() == "linear" and _texts(fig.axes[0]) == [note]
    plt.close(fig)


def test_sweep_with_values_keeps_log_axes():
    import matplotlib.pyplot as plt

    from vntsmc_cli.jobs.reproduce_plots import draw_varsigma_sweep

    fig = draw_varsigma_sweep(_report(6.0, 0.01))
    assert [ax.get_yscale() for ax in fig.axes[:2]] == ["log", "log"]
    assert not _texts(fig.axes[0])
    plt.close(fig)


def _half_a_second(tmp_path, *flags):
    gains = tmp_path / "mine.json"
    save_gains(paper.GAINS["AVNTSMC"]._replace(varsigma=paper.GAINS["AVNTSMC"].varsigma * 50),
               gains)
    out = tmp_path / "rep"
    assert main(["reproduce", "--horizon", "0.5", "--gains", str(gains), "--out", str(out),
                 *flags]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["metrics"]["MINE"]["max_error_after_1_5s"] == [None, None]  # undefined here
    assert "the claims about them cannot hold here" in (out / "report.md").read_text()
    with np.load(out / "MINE.npz") as z:
        assert z["t"].shape == (1000,)
    return out, rep


def test_reproduce_half_a_second_with_gains(tmp_path):
    _, rep = _half_a_second(tmp_path, "--no-variants")
    assert rep["variants"] == []


# The 12 variants are a dozen more loops to compile (~50 s on 2 cores): slow.
@pytest.mark.slow
def test_reproduce_half_a_second_with_variants_and_gains(tmp_path):
    out, rep = _half_a_second(tmp_path)
    assert (out / "varsigma_sweep.png").stat().st_size > 10_000
    assert len(rep["variants"]) == 12


@pytest.mark.parametrize("value, message", [
    ("nan", "--horizon must be a finite number > 0, got nan"),
    ("inf", "--horizon must be a finite number > 0, got inf"),
    ("0", "--horizon must be a finite number > 0, got 0"),
    ("-1", "--horizon must be a finite number > 0, got -1"),
    ("0.0005", "--horizon must be at least 0.001 s (two samples of 0.5 ms)"),
])
def test_reproduce_refuses_horizons_it_cannot_run(tmp_path, capsys, value, message):
    out = tmp_path / "rep"
    assert main(["reproduce", f"--horizon={value}", "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()
