"""The tuning figures name the initial gains by what they are: the paper's gains only on the
paper's arm started from its preset."""

from typing import NamedTuple

import matplotlib
import numpy as np
import pytest

from vntsmc_cli.jobs.report import initial_label, write_figures
from vntsmc_jax import get_scenario

matplotlib.use("Agg")


class Run(NamedTuple):
    t: np.ndarray
    e: np.ndarray
    u: np.ndarray


@pytest.mark.parametrize("plant,init,label", [
    ("arm", "paper", "paper gains"), ("spacecraft", "paper", "preset gains"),
    ("arm", "mine.json", "initial gains"), ("spacecraft", "mine.json", "initial gains")])
def test_nominal_figure_labels_the_initial_gains(tmp_path, monkeypatch, plant, init, label):
    import matplotlib.figure

    sc = get_scenario(plant)
    legends = {}

    def record(fig, path, **kw):
        legends[str(path).rsplit("/", 1)[-1]] = {
            t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().texts}

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", record)
    t = np.linspace(0.0, 1.0, 5)
    run = Run(t, np.zeros((5, sc.n)), np.zeros((5, sc.n)))
    bands = {"tuned": (t, np.ones((3, 5, sc.n)))}
    write_figures(tmp_path, nominal_before=run, nominal_after=run, bands=bands, scenario=sc,
                  initial=initial_label(plant, init))
    assert legends["nominal_before_after.png"] == {label, "tuned"}


@pytest.mark.slow  # the default run's time on a fresh machine: every tune test writes the
# figures through this program
def test_the_figures_runs_share_one_program_and_match_separate_runs():
    """The figures' one recorded program (the nominal arm as row 0 of the test arms, the
    constant initial gains as the tuned schedule with zero weights) gives the runs that
    separate loops give: the nominal arm without noise, the bands every 20th sample."""
    from types import SimpleNamespace

    import jax
    import jax.numpy as jnp

    from tuning.problem import take
    from tuning.scores import trajectories
    from vntsmc_cli.jobs.tune import _figure_parts, _figure_run, _record_pair
    from vntsmc_jax import sample_realizations, scheduled_gains, study_loop
    from vntsmc_jax.uncertainty import default_uncertainty, nominal_realizations

    sc = get_scenario("arm")
    unc = default_uncertainty(sc)
    steps, h = 200, 200 * sc.sampling_period
    g0 = sc.gains[sc.preset("avntsmc")]
    g0 = g0._replace(varsigma=g0.varsigma * 50.0)
    tuned = scheduled_gains(g0, np.linspace(0.0, h, 4))
    tuned = type(tuned)(tuned.base, {k: 0.3 * jnp.cos(jnp.arange(w.size).reshape(w.shape))
                                     for k, w in tuned.weights.items()}, tuned.schedule)
    test = sample_realizations(unc, jax.random.key(5), 3, sc)
    job = {"scenario": sc, "g0": g0, "uncertainty": unc,
           "problem": SimpleNamespace(eval_loop=SimpleNamespace(num_steps=steps)),
           "splits": SimpleNamespace(test=test)}
    fn, *args = _figure_run(job, tuned)
    assert fn is _record_pair  # the two gains in one program
    runs = _figure_parts(fn(*args))
    nom = take(nominal_realizations(sc, 1), 0)
    nargs = (nom.true_params, nom.model_params, nom.x0, nom.disturbance_params)
    # the lifted constant gains' nominal run against the constant law's own loop, without
    # noise; the tuned schedule's bands against a loop that records every 20th sample
    alone = study_loop(sc, g0, horizon=h)(g0, *nargs)
    got = runs["nominal_before"]
    assert got.e.shape == alone.e.shape == (steps, sc.n)
    np.testing.assert_allclose(got.e, alone.e, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(got.u, alone.u, rtol=1e-9, atol=1e-9)
    assert not np.allclose(runs["nominal_after"].u, alone.u)  # the other gains' run
    bloop = study_loop(sc, tuned, horizon=h, measurement_noise=True, record_every=20)
    t, e = runs["bands_after"]
    ref = trajectories(bloop, tuned, test)
    np.testing.assert_allclose(t, ref.t[0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(e, ref.e, rtol=1e-9, atol=1e-12)
